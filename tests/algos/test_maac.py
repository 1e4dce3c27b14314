"""MAAC: active masks in the recurrent buffer, A2C configuration, save / load / predict."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAAC
from sb3_corridor.algos.registry import load_model
from sb3_corridor.envs.vec import make_vec_env

pytestmark = pytest.mark.slow  # real SUMO / subprocesses (see tests/conftest.py)


@pytest.fixture(scope="module")
def vec():
    env = make_vec_env(vehicles=6, cv_rate=0.5, n_agent_slots=6, action_mode="committed-yield")
    yield env
    env.close()


def _trainer(model):
    """``train_on(buffer)``: the weights after one ``train()`` on ``buffer``, always from
    the model's current weights and optimizer state (and the same sequence split)."""
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())

    def train_on(buffer):
        model.policy.load_state_dict(state)
        model.policy.optimizer.load_state_dict(opt)
        model.rollout_buffer = copy.deepcopy(buffer)
        np.random.seed(1)  # the recurrent buffer's sequence split
        model.train()
        return {k: v.clone() for k, v in model.policy.state_dict().items()}

    return state, train_on


def test_inactive_slots_never_enter_the_update(vec):
    model = MAAC("maac", vec, n_steps=16, seed=0)
    assert model.n_epochs == 1 and model.batch_size == 16 * vec.num_envs
    _, callback = model._setup_learn(16 * vec.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=16)
    buf = model.rollout_buffer
    inactive = buf.observations[..., 0] < 0.5
    assert inactive.any() and (~inactive).any()
    state, train_on = _trainer(model)

    clean = train_on(buf)
    garbage = copy.deepcopy(buf)
    garbage.returns[inactive] = 1e6
    garbage.advantages[inactive] = -1e6
    garbage.log_probs[inactive] = 50.0
    dirty = train_on(garbage)
    for key in clean:
        assert torch.allclose(clean[key], dirty[key], atol=1e-6), key
    assert any(not torch.equal(clean[k], state[k]) for k in state)


def test_centralized_critic_and_recurrent_predict_after_load(vec, tmp_path):
    model = MAAC("maac", vec, n_steps=8, seed=0)
    pol = model.policy
    # the actor reads the 19-d local observation only, the critic the global state and
    # the slot's own fields (local observation, decision flag, held yield)
    assert pol.pi_features_extractor.net[0].in_features == 19
    m = pol.vf_features_extractor.layout.max_vehicles
    assert pol.vf_features_extractor.net[0].in_features == m * 9 + 19 + 2
    assert pol.lstm_actor.hidden_size == 128
    model.learn(8 * vec.num_envs)
    model.save(tmp_path / "maac.zip")
    loaded = load_model(tmp_path / "maac.zip")
    assert isinstance(loaded, MAAC)
    obs = vec.reset()
    start = np.ones(vec.num_envs, dtype=bool)
    a1, _ = model.predict(obs, episode_start=start, deterministic=True)
    a2, s2 = loaded.predict(obs, episode_start=start, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    assert set(np.unique(a1)) <= {0, 1}
    # the LSTM state moves: the second step's state differs from the first
    _, s3 = loaded.predict(obs, state=s2, episode_start=~start, deterministic=True)
    assert not np.allclose(s2[0], s3[0])


def test_minibatches_of_empty_slots_are_skipped(vec):
    # 6 slots x 16 steps per env copy; a 16-row minibatch is one slot's sequence, so the
    # empty slots of a 6-vehicle, 50 % CV scenario give minibatches without active rows
    model = MAAC("maac", vec, n_steps=16, batch_size=16, n_epochs=2, seed=0)
    _, callback = model._setup_learn(16 * vec.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=16)
    buf = model.rollout_buffer
    per_slot = (buf.observations[..., 0] > 0.5).sum(axis=0)
    assert (per_slot == 0).any() and (per_slot >= 2).any()
    batches = list(buf.get(16))
    assert batches and all(int(b.mask.sum()) >= 2 for b in batches)
    model.train()
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())


def _collected(model):
    _, callback = model._setup_learn(model.n_steps * model.env.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    return model


def test_only_asked_rows_enter_the_policy_loss_and_the_critic_sees_every_active_row(vec):
    model = _collected(MAAC("maac", vec, n_steps=32, seed=0))
    buf = model.rollout_buffer
    lay = model.policy.vf_features_extractor.layout
    active = buf.observations[..., 0] > 0.5
    asked = buf.observations[..., lay.decision.start] > 0.5
    assert asked.any() and (active & ~asked).any()
    # no inactive slot is asked, and inactive slots are worth exactly 0
    assert not (asked & ~active).any() and np.all(buf.values[~active] == 0.0)
    _, train_on = _trainer(model)

    clean = train_on(buf)
    other = copy.deepcopy(buf)
    other.advantages[active & ~asked] = 1e3  # rows nobody decided on: no policy gradient
    other.log_probs[active & ~asked] = 5.0
    moved = train_on(other)
    actor = [k for k in clean if not k.startswith(("vf_features_extractor", "value_net"))]
    for key in actor:
        assert torch.allclose(clean[key], moved[key], atol=1e-6), key
    # the critic learns from every active row
    other = copy.deepcopy(buf)
    other.returns[active & ~asked] += 50.0
    shifted = train_on(other)
    assert not torch.allclose(clean["value_net.weight"], shifted["value_net.weight"])


def test_a_huge_critic_loss_leaves_the_actor_step_alone(vec):
    model = _collected(MAAC("maac", vec, n_steps=32, seed=0))
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())
    buf = model.rollout_buffer
    before = {k: v.clone() for k, v in state.items() if k.startswith("pi_features")}

    def actor_step(vf_coef, separate):
        model.vf_coef, model.separate_grad_clip = vf_coef, separate
        model.policy.load_state_dict(state)
        model.policy.optimizer.load_state_dict(opt)
        model.rollout_buffer = copy.deepcopy(buf)
        np.random.seed(1)
        model.train()
        after = model.policy.state_dict()
        return torch.cat([(after[k] - v).ravel() for k, v in before.items()])

    normal = actor_step(0.5, True)
    assert normal.abs().max() > 0
    torch.testing.assert_close(actor_step(1e6, True), normal)
    assert actor_step(1e6, False).norm() < 0.1 * normal.norm()


def test_legacy_maac_is_the_old_configuration_and_old_models_load(tmp_path):
    env = make_vec_env(
        vehicles=6, cv_rate=0.5, n_agent_slots=6, action_mode="yield", backend="traci"
    )
    try:
        model = MAAC("maac", env, n_steps=8, seed=0, legacy=True)
        pol = model.policy
        assert (pol.action_mode, pol.agent_aware_critic) == ("yield", False)
        m = pol.vf_features_extractor.layout.max_vehicles
        assert pol.vf_features_extractor.net[0].in_features == m * 9
        model.learn(8 * env.num_envs)
        model.save(tmp_path / "old.zip")
        # a model saved before the options: no value_norm in its weights, no new kwargs
        import io
        import zipfile

        with zipfile.ZipFile(tmp_path / "old.zip") as z:
            files = {n: z.read(n) for n in z.namelist()}
        weights = torch.load(io.BytesIO(files["policy.pth"]), weights_only=True)
        weights = {k: v for k, v in weights.items() if not k.startswith("value_norm")}
        buf = io.BytesIO()
        torch.save(weights, buf)
        files["policy.pth"] = buf.getvalue()
        opt = torch.load(io.BytesIO(files["policy.optimizer.pth"]), weights_only=False)
        opt["param_groups"] = [{**opt["param_groups"][0], "params": sorted(
            p for g in opt["param_groups"] for p in g["params"])}]  # fmt: skip
        buf = io.BytesIO()
        torch.save(opt, buf)
        files["policy.optimizer.pth"] = buf.getvalue()
        with zipfile.ZipFile(tmp_path / "older.zip", "w") as z:
            for name, data in files.items():
                z.writestr(name, data)
        kwargs = {
            k: v
            for k, v in model.policy_kwargs.items()
            if k not in ("action_mode", "agent_aware_critic")
        }
        loaded = MAAC.load(tmp_path / "older.zip", custom_objects={"policy_kwargs": kwargs})
        assert loaded.policy.action_mode == "yield"
        obs = env.reset()
        start = np.ones(env.num_envs, dtype=bool)
        a1, _ = model.predict(obs, episode_start=start, deterministic=True)
        a2, _ = loaded.predict(obs, episode_start=start, deterministic=True)
        np.testing.assert_array_equal(a1, a2)
    finally:
        env.close()
