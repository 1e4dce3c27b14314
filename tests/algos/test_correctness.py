"""Algorithm correctness on scripted rollouts (no SUMO): per-slot episode ends in GAE,
separate gradient clipping, an agent-aware critic, what ``load`` restores."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from sb3_corridor.algos import MAPPO, TRPO
from tests.algos.scripted import ScriptedVecEnv, corridor_obs, hand_gae

T = 8
# slot 1's CV leaves on step 3 (inactive from frame 4); the episode ends with step 5
ACTIVE = np.array([[1, 1]] * 4 + [[1, 0]] * 2 + [[1, 1]] * 3, dtype=bool)
DONES = np.array([0, 0, 0, 0, 0, 1, 0, 0], dtype=bool)
STEP_REWARD = np.array([-1.0, -2.0, -1.5, -3.0, -0.5, -4.0, -1.0, -2.5])


def _script(seed: int = 0) -> ScriptedVecEnv:
    # the team reward goes to every slot that acted on the step (active before it)
    rewards = STEP_REWARD[:, None] * ACTIVE[:-1]
    return ScriptedVecEnv(ACTIVE, rewards, DONES, seed=seed)


def _collect(model) -> None:
    _, callback = model._setup_learn(T * model.env.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=T)


@pytest.mark.parametrize("algo", [MAPPO, TRPO])
def test_a_slot_that_leaves_ends_its_own_return(algo):
    env = _script()
    model = algo("hier-gat", env, n_steps=T, batch_size=2 * T, seed=0)
    _collect(model)
    buf = model.rollout_buffer
    active = ACTIVE[:-1]
    assert np.all(buf.values[~active] == 0.0)  # an empty slot is worth exactly 0
    assert np.all(buf.values[active] != 0.0)
    with torch.no_grad():
        last = model.policy.predict_values(torch.as_tensor(env.frames[T])).numpy().ravel()
    ends = DONES[:, None] | (ACTIVE[:-1] & ~ACTIVE[1:])
    expected = hand_gae(buf.rewards, buf.values, last, ends, model.gamma, model.gae_lambda)
    np.testing.assert_allclose(buf.advantages[active], expected[active], rtol=1e-5, atol=1e-5)
    # the exit step: paid like the other slot, no bootstrap: A = r - V
    assert buf.advantages[3, 1] == pytest.approx(STEP_REWARD[3] - buf.values[3, 1], abs=1e-5)


def test_an_exited_slot_on_the_team_reward_is_valued_to_the_episode_end(monkeypatch):
    # exited_slots: team: slot 1's CV leaves on step 3, its slot is paid the team reward
    # to the episode's end (step 5) and its frames 4-5 carry the global state for the critic
    exited = ~ACTIVE & (np.arange(T + 1) < 6)[:, None]
    env = ScriptedVecEnv(ACTIVE, np.repeat(STEP_REWARD[:, None], 2, 1), DONES, exited=exited)
    model = MAPPO("hier-gat", env, n_steps=T, batch_size=2 * T, seed=0)
    _collect(model)
    buf = model.rollout_buffer
    assert np.all(buf.values[4:6, 1] != 0.0)  # (6 on: a new episode, slot 1 active again)
    with torch.no_grad():
        last = model.policy.predict_values(torch.as_tensor(env.frames[T])).numpy().ravel()
    ends = DONES[:, None] | (ACTIVE[:-1] & ~ACTIVE[1:] & ~exited[1:])  # the exit is no end
    expected = hand_gae(buf.rewards, buf.values, last, ends, model.gamma, model.gae_lambda)
    np.testing.assert_allclose(buf.advantages[:6], expected[:6], rtol=1e-5, atol=1e-5)
    # the exit step bootstraps from the exited slot's value: A != r - V
    assert buf.advantages[3, 1] != pytest.approx(STEP_REWARD[3] - buf.values[3, 1], abs=1e-3)
    # the critic learns the exited rows' returns, the actor only the active rows'
    seen = {}
    value_loss, actor_rows = model._value_loss, []

    def spy(values, returns, old_values, clip_vf):
        seen["rows"] = seen.get("rows", 0) + len(values)
        return value_loss(values, returns, old_values, clip_vf)

    evaluate = model.policy.evaluate_actions
    monkeypatch.setattr(model, "_value_loss", spy)
    monkeypatch.setattr(model.policy, "evaluate_actions",
                        lambda o, a: actor_rows.append(len(o)) or evaluate(o, a))  # fmt: skip
    model.n_epochs = 1
    model.train()
    assert sum(actor_rows) == ACTIVE[:-1].sum() and seen["rows"] == ACTIVE[:-1].sum() + 2


def _actor_after_train(vf_coef: float, separate: bool, state, opt_state, buffer, model):
    model.vf_coef = vf_coef
    model.separate_grad_clip = separate
    model.policy.load_state_dict(state)
    model.policy.optimizer.load_state_dict(opt_state)
    model.rollout_buffer = copy.deepcopy(buffer)
    np.random.seed(0)
    torch.manual_seed(0)
    model.train()
    actor = model.policy.optimizer.param_groups[0]["params"]
    return [p.detach().clone() for p in actor]


def test_a_huge_critic_loss_does_not_shrink_the_actor_step():
    model = MAPPO("hier-gat", _script(), n_steps=T, batch_size=2 * T, n_epochs=2, seed=0)
    _collect(model)
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())
    before = [p.detach().clone() for p in model.policy.optimizer.param_groups[0]["params"]]
    buf = model.rollout_buffer

    def step(vf_coef, separate):
        after = _actor_after_train(vf_coef, separate, state, opt, buf, model)
        return torch.cat([(a - b).ravel() for a, b in zip(after, before, strict=True)])

    normal = step(0.5, True)
    huge = step(1e6, True)
    assert normal.abs().max() > 0
    torch.testing.assert_close(huge, normal)
    # one joint clip: the critic's gradient takes the whole norm budget
    joint = step(1e6, False)
    assert joint.norm() < 0.1 * normal.norm()


def test_the_critic_tells_the_slots_of_one_step_apart():
    env = _script()
    obs = torch.as_tensor(corridor_obs(env.layout, np.array([1, 1, 0]), np.random.default_rng(1)))
    aware = MAPPO("hier-gat", env, n_steps=T, batch_size=2 * T, seed=0)
    legacy = MAPPO(
        "hier-gat", env, n_steps=T, batch_size=2 * T, seed=0,
        policy_kwargs={"agent_aware_critic": False},
    )  # fmt: skip
    with torch.no_grad():
        v = aware.policy.predict_values(obs).ravel().tolist()
        v_old = legacy.policy.predict_values(obs).ravel().tolist()
    assert v[0] != pytest.approx(v[1], abs=1e-6)
    assert v_old[0] == pytest.approx(v_old[1], abs=1e-6)
    assert v[2] == 0.0 and v_old[2] == 0.0


def test_a_model_saved_with_the_old_critic_loads_and_acts_the_same(tmp_path):
    env = _script()
    model = MAPPO(
        "hier-gat", env, n_steps=T, batch_size=2 * T, seed=0,
        policy_kwargs={"agent_aware_critic": False},
    )  # fmt: skip
    model.save(tmp_path / "old.zip")
    # as saved before the option existed: no agent_aware_critic in policy_kwargs
    kwargs = {k: v for k, v in model.policy_kwargs.items() if k != "agent_aware_critic"}
    loaded = PPO.load(tmp_path / "old.zip", custom_objects={"policy_kwargs": kwargs})
    assert loaded.policy.agent_aware_critic is False
    obs = torch.as_tensor(env.frames[0])
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.policy.predict_values(obs), model.policy.predict_values(obs)
        )
    np.testing.assert_allclose(
        loaded.predict(env.frames[0], deterministic=True)[0],
        model.predict(env.frames[0], deterministic=True)[0],
        atol=1e-6,
    )


@pytest.mark.parametrize("loader", [MAPPO, PPO])
def test_learning_rates_survive_load_and_further_training(loader, tmp_path):
    env = _script()
    model = MAPPO(
        "hier-gat", env, n_steps=T, batch_size=2 * T, n_epochs=1, seed=0,
        learning_rate=3e-4, critic_learning_rate=1e-3, value_loss="mse",
        separate_grad_clip=False,
    )  # fmt: skip
    model.learn(T * env.num_envs)
    model.save(tmp_path / "m.zip")
    loaded = loader.load(tmp_path / "m.zip", env=env)
    loaded.learn(T * env.num_envs, reset_num_timesteps=False)
    lrs = [g["lr"] for g in loaded.policy.optimizer.param_groups]
    assert lrs == pytest.approx([3e-4, 1e-3])
    if loader is MAPPO:
        assert (loaded.value_loss, loaded.separate_grad_clip) == ("mse", False)
        assert float(loaded.policy.value_norm.count) > float(model.policy.value_norm.count)


def test_bad_value_loss_is_refused():
    with pytest.raises(ValueError, match="value_loss"):
        MAPPO("hier-gat", _script(), value_loss="l1")
