"""MAPPO: active masks, value normalisation, critic learning rate, PPO.load."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from sb3_corridor.algos import MAPPO
from sb3_corridor.envs.vec import make_vec_env
from tests.algos.scripted import train_from


@pytest.fixture(scope="module")
def vec():
    env = make_vec_env(vehicles=6, cv_rate=0.5, n_agent_slots=6, action_mode="hierarchical")
    yield env
    env.close()


def _collected(vec, seed=0):
    model = MAPPO("hier-gat", vec, n_steps=16, batch_size=48, n_epochs=2, seed=seed)
    _, callback = model._setup_learn(16 * vec.num_envs, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=16)
    return model


@pytest.mark.slow
def test_inactive_slots_never_enter_the_update(vec):
    model = _collected(vec)
    buf = model.rollout_buffer
    inactive = buf.observations[..., 0] < 0.5
    assert inactive.any() and (~inactive).any()
    state = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())
    clean = train_from(model, state, opt, buf)
    garbage = copy.deepcopy(buf)
    garbage.returns[inactive] = 1e6
    garbage.advantages[inactive] = -1e6
    garbage.log_probs[inactive] = 50.0
    garbage.values[inactive] = -1e6
    dirty = train_from(model, state, opt, garbage)
    for key in clean:
        assert torch.equal(clean[key], dirty[key]), key  # bit-identical
    # and the update did something
    assert any(not torch.equal(clean[k], state[k]) for k in state if "value_norm" not in k)


@pytest.mark.slow
def test_value_norm_critic_lr_and_ppo_load(vec, tmp_path):
    model = MAPPO(
        "hier-gat",
        vec,
        n_steps=16,
        batch_size=48,
        n_epochs=1,
        seed=0,
        learning_rate=3e-4,
        critic_learning_rate=1e-3,
    )
    model.learn(2 * 16 * vec.num_envs)
    lrs = sorted(g["lr"] for g in model.policy.optimizer.param_groups)
    assert lrs == pytest.approx([3e-4, 1e-3])
    norm = model.policy.value_norm
    active = model.rollout_buffer.observations[:, 0] > 0.5
    assert float(norm.mean) != 0.0 and float(norm.count) > active.sum()
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip")
    obs = vec.reset()
    np.testing.assert_allclose(
        model.predict(obs, deterministic=True)[0],
        loaded.predict(obs, deterministic=True)[0],
        atol=1e-6,
    )
    assert torch.equal(loaded.policy.value_norm.mean, norm.mean)


def test_mappo_refuses_a_policy_without_value_norm(vec):
    from stable_baselines3.common.policies import ActorCriticPolicy

    with pytest.raises(TypeError, match="CorridorPolicy"):
        MAPPO(ActorCriticPolicy, vec)
