"""MAAC: active masks in the recurrent buffer, A2C configuration, save / load / predict."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAAC
from sb3_corridor.algos.registry import load_model
from sb3_corridor.envs.vec import make_vec_env


@pytest.fixture(scope="module")
def vec():
    env = make_vec_env(vehicles=6, cv_rate=0.5, n_agent_slots=6, action_mode="yield")
    yield env
    env.close()


def test_inactive_slots_never_enter_the_update(vec):
    model = MAAC("maac", vec, n_steps=16, seed=0)
    assert model.n_epochs == 1 and model.batch_size == 16 * vec.num_envs
    _, callback = model._setup_learn(16 * vec.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=16)
    buf = model.rollout_buffer
    inactive = buf.observations[..., 0] < 0.5
    assert inactive.any() and (~inactive).any()
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())

    def train_on(buffer):
        model.policy.load_state_dict(state)
        model.policy.optimizer.load_state_dict(opt)
        model.rollout_buffer = copy.deepcopy(buffer)
        np.random.seed(1)
        model.train()
        return {k: v.clone() for k, v in model.policy.state_dict().items()}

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
    # the actor reads the 19-d local observation only, the critic the global state
    assert pol.pi_features_extractor.net[0].in_features == 19
    m = pol.vf_features_extractor.layout.max_vehicles
    assert pol.vf_features_extractor.net[0].in_features == m * 9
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
