"""The speed paths keep behaviour (no SUMO): empty slots cost and change nothing, the
rollout forward of a mixed batch answers as the full batch did for its active rows, the
critic's split first layer is the concatenated one, the rollout's batched values are the
per-step ones and enter GAE, rollouts run on ``rollout_threads``.

What ``predict`` and ``evaluate_actions`` answered before these paths existed is pinned by
the saved-model fixtures (``tests/policies/test_saved_models.py``: deterministic actions,
values, log-probs and entropies of models saved before, to 1e-5)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.policies import HierGATPolicy
from sb3_corridor.policies.components import held_plan, masked_max, masked_mean, plan_onehot
from tests.algos.scripted import ScriptedVecEnv, train_from

T = 12
SLOTS = 4
# a CV in slot 3 only part of the time, slot 2 leaves at step 5: every step has an empty slot
ACTIVE = np.array([[1, 1, 1, 0]] * 5 + [[1, 1, 0, 0]] * 4 + [[1, 0, 0, 1]] * 4, dtype=bool)
DONES = np.zeros(T, dtype=bool)
DONES[7] = True


def _env(seed: int = 0) -> ScriptedVecEnv:
    rewards = -np.linspace(0.5, 3.0, T)[:, None] * ACTIVE[:-1]
    return ScriptedVecEnv(ACTIVE, rewards, DONES, max_vehicles=6, seed=seed)


def _collected(seed: int = 0) -> MAPPO:
    model = MAPPO("hier-gat", _env(seed), n_steps=T, batch_size=2 * SLOTS, n_epochs=3, seed=seed)
    _, callback = model._setup_learn(T * SLOTS, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=T)
    return model


def test_empty_slots_leave_the_update_bit_identical_and_are_never_evaluated():
    model = _collected()
    buf = model.rollout_buffer
    inactive = buf.observations[..., 0] < 0.5
    assert inactive.any() and (~inactive).any()
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())
    seen: list[torch.Tensor] = []
    evaluate = model.policy.evaluate_actions

    def spy(obs, actions):
        seen.append(obs[:, 0].clone())
        return evaluate(obs, actions)

    model.policy.evaluate_actions = spy
    clean = train_from(model, state, opt, buf)
    assert seen and all(bool((rows > 0.5).all()) for rows in seen)  # only active rows
    rng = np.random.default_rng(1)
    garbage = copy.deepcopy(buf)
    n = int(inactive.sum())
    junk = rng.normal(0, 50, (n, buf.observations.shape[-1])).astype(np.float32)
    junk[:, 0] = 0.0  # still inactive
    garbage.observations[inactive] = junk
    garbage.actions[inactive] = rng.normal(0, 9, (n, buf.actions.shape[-1]))
    garbage.returns[inactive] = 1e6
    garbage.advantages[inactive] = -1e6
    garbage.log_probs[inactive] = 50.0
    garbage.values[inactive] = -1e6
    dirty = train_from(model, state, opt, garbage)
    for key in clean:
        assert torch.equal(clean[key], dirty[key]), key
    assert any(not torch.equal(clean[k], state[k]) for k in state if "value_norm" not in k)


def _mixed_batch():
    env = _env(seed=3)
    obs = torch.as_tensor(np.concatenate(env.frames[:6]))  # 6 steps x 4 slots, some empty
    policy = HierGATPolicy(env.observation_space, env.action_space, lambda _: 3e-4)
    return policy, obs


def test_the_rollout_forward_of_a_mixed_batch_is_the_forward_of_its_active_rows():
    policy, obs = _mixed_batch()
    active = obs[:, 0] > 0.5
    assert active.any() and (~active).any()
    seen = []
    encode = policy.critic.encoder.forward_dense

    def spy(h, *args):
        seen.append(h.shape[0])
        return encode(h, *args)

    policy.critic.encoder.forward_dense = spy
    with torch.no_grad():
        full = policy._forward_rows(obs, True)  # every row, as the forward did before
        n_full = len(seen)
        for deterministic in (True, False):
            actions, values, log_prob = policy(obs, deterministic=deterministic)
            assert not actions[~active].any() and not values[~active].any()
            assert not log_prob[~active].any()
            v_eval, lp_eval, _ = policy.evaluate_actions(obs[active], actions[active])
            torch.testing.assert_close(log_prob[active], lp_eval, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(values[active], v_eval, atol=1e-5, rtol=1e-5)
            if deterministic:
                for new, old in zip((actions, values, log_prob), full, strict=True):
                    torch.testing.assert_close(new[active], old[active], atol=1e-5, rtol=1e-5)
    # one graph per step: the all-zero graph of the empty slots was encoded by the full
    # batch only
    assert seen[0] == 7 and seen[n_full] == 6
    assert torch.equal(policy.predict_values(obs)[~active], torch.zeros(int((~active).sum()), 1))


def test_the_critic_s_split_first_layer_is_the_concatenated_head():
    policy, obs = _mixed_batch()
    obs = obs[obs[:, 0] > 0.5]
    lay, critic = policy.layout, policy.critic
    with torch.no_grad():
        graphs = policy._global_graphs(obs)
        g, inverse, _ = graphs
        h = critic.encoder.forward_dense(g.x, g.union, g.edge_attr, g.mask)
        ego = obs[:, lay.ego_index][:, 0].round().long().clamp(0, h.shape[1] - 1)
        plan = plan_onehot(held_plan(obs, lay), critic.n_lanes).to(obs.dtype)
        concatenated = torch.cat(
            [
                masked_mean(h, g.mask)[inverse],
                masked_max(h, g.mask)[inverse],
                h[inverse, ego],
                obs[:, lay.local],
                plan,
                obs[:, lay.decision],
            ],
            dim=1,
        )
        reference = critic.head(concatenated)
        assert torch.allclose(critic(obs, lay, graphs), reference, atol=1e-5)
        # the legacy critic (pooled graph only) too
        critic.rebuild_head(agent_aware=False)
        pooled = concatenated[:, : 2 * critic.out_dim]
        assert torch.allclose(critic(obs, lay, graphs), critic.head(pooled), atol=1e-5)


@pytest.mark.parametrize("rollout_threads", [1, None])
def test_rollouts_run_on_rollout_threads_and_the_update_on_torch_s(rollout_threads, monkeypatch):
    from sb3_corridor import threads as thread_policy

    # a fixed count (the shared default would restore its own decision after the rollout)
    monkeypatch.setitem(thread_policy._STATE, "shared", False)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        model = MAPPO("hier-gat", _env(), n_steps=T, batch_size=2 * SLOTS, n_epochs=1,
                      rollout_threads=rollout_threads, seed=0)  # fmt: skip
        threads = {"rollout": set(), "update": set()}
        forward, evaluate = model.policy.forward, model.policy.evaluate_actions

        def in_rollout(*a, **k):
            threads["rollout"].add(torch.get_num_threads())
            return forward(*a, **k)

        def in_update(*a, **k):
            threads["update"].add(torch.get_num_threads())
            return evaluate(*a, **k)

        batched = model.policy.batched_values

        def in_values(*a, **k):
            threads["values"] = {torch.get_num_threads()}
            return batched(*a, **k)

        model.policy.forward, model.policy.evaluate_actions = in_rollout, in_update
        model.policy.batched_values = in_values
        model.learn(total_timesteps=T * SLOTS)
        assert threads["rollout"] == {rollout_threads or 2} and threads["update"] == {2}
        assert threads["values"] == {2}  # the rollout's batched values: every thread
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    with pytest.raises(ValueError, match="rollout_threads"):
        MAPPO("hier-gat", _env(), rollout_threads=0)


def test_a_thread_share_at_the_rollout_end_holds_for_the_update(monkeypatch, tmp_path):
    """Alone a tool updates on both cores; a second tool starts during a rollout, the
    ``ThreadShare`` callback re-counts at its end, and the update and the next rollout's
    values run on one thread (MAPPO's rollout block once restored the old count; the first
    rollout's values come before the count, on two)."""
    import os

    from sb3_corridor import threads as thread_policy
    from sb3_corridor.callbacks import ThreadShare

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.setenv(var, os.environ.get(var, "1"))  # restored afterwards
    monkeypatch.delenv(thread_policy.ENV_VAR, raising=False)
    monkeypatch.setattr(thread_policy, "registry_dir", lambda: tmp_path)
    monkeypatch.setattr(thread_policy, "usable_cores", lambda: 2)
    monkeypatch.setitem(thread_policy._STATE, "shared", False)
    monkeypatch.setitem(thread_policy._STATE, "count", None)
    before = torch.get_num_threads()
    try:
        assert thread_policy.configure(tool=True) == 2  # alone
        model = MAPPO("hier-gat", _env(), n_steps=T, batch_size=2 * SLOTS, n_epochs=1, seed=0)
        seen = {"update": set(), "values": []}
        evaluate, batched = model.policy.evaluate_actions, model.policy.batched_values

        def in_update(*a, **k):
            seen["update"].add(torch.get_num_threads())
            return evaluate(*a, **k)

        def in_values(*a, **k):
            seen["values"].append(torch.get_num_threads())
            return batched(*a, **k)

        model.policy.evaluate_actions, model.policy.batched_values = in_update, in_values
        (tmp_path / str(os.getppid())).touch()  # a second tool of ours is running
        model.learn(total_timesteps=2 * T * SLOTS, callback=ThreadShare())
        assert seen == {"update": {1}, "values": [2, 1]} and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_the_rollout_s_values_come_in_one_batch_and_equal_the_per_step_values():
    model = MAPPO("hier-gat", _env(), n_steps=T, batch_size=2 * SLOTS, n_epochs=1, seed=0)
    calls = []
    critic = model.policy.critic.forward

    def spy(obs, *args):
        calls.append(obs.shape[0])
        return critic(obs, *args)

    model.policy.critic.forward = spy
    _, callback = model._setup_learn(T * SLOTS, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=T)
    buf = model.rollout_buffer
    active = buf.observations[..., 0] > 0.5
    # SB3's call for the last observation (bootstrap), then one over the rollout's active rows
    assert calls == [SLOTS, int(active.sum())]
    assert not model.policy.defer_values and buf.value_fn is None
    with torch.no_grad():
        per_step = np.stack(
            [
                model.policy.predict_values(torch.as_tensor(o)).numpy()[:, 0]
                for o in buf.observations
            ]
        )
    np.testing.assert_allclose(buf.values, per_step, atol=1e-5)
    assert (buf.values[~active] == 0).all() and (buf.values[active] != 0).any()
    # and GAE ran on them: returns = advantages + values
    np.testing.assert_allclose(buf.returns - buf.advantages, buf.values, atol=1e-5)
