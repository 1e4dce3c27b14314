"""QMIX: monotonic mixer, joint replay grouping, inactive agents, save / load / predict."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import QMIX
from sb3_corridor.algos.qmix import QMixer, QMixReplayBuffer
from sb3_corridor.algos.registry import load_model
from sb3_corridor.envs.vec import make_vec_env


@pytest.fixture(scope="module")
def vec():
    env = make_vec_env(vehicles=6, cv_rate=0.5, n_agent_slots=5, action_mode="discrete")
    yield env
    env.close()


def test_mixer_is_monotonic_in_every_agent():
    torch.manual_seed(0)
    mixer = QMixer(state_dim=7, n_agents=4, hidden=16)
    q = torch.randn(64, 4, requires_grad=True)
    mixer(q, torch.randn(64, 7)).sum().backward()
    assert (q.grad >= 0).all() and (q.grad > 0).any()


def _buffer(vec, size=64):
    return QMixReplayBuffer(
        size, vec.observation_space, vec.action_space, "cpu", n_envs=vec.num_envs, group_size=5
    )


@pytest.mark.slow
def test_replay_stores_joint_transitions(vec):
    buf = _buffer(vec)
    obs = vec.reset()
    acts = np.arange(vec.num_envs) % vec.action_space.n
    nxt, rew, done, infos = vec.step(acts)
    buf.add(obs, nxt, acts, rew, done, infos)
    active = obs[:, 0] > 0.5
    assert 0 < active.sum() < 5  # 3 CVs in 5 slots
    s = buf.sample(4)
    assert s.local.shape == (4, 5, 19) and s.actions.shape == (4, 5)
    np.testing.assert_array_equal(s.actions[0].numpy(), acts)
    np.testing.assert_array_equal(s.active[0].numpy(), active.astype(np.float32))
    lay = buf.layout
    row = obs[np.argmax(active)]
    np.testing.assert_allclose(s.state[0].numpy(), np.concatenate([row[lay.nodes], row[lay.mask]]))
    # the team reward (negative with a time penalty) is read from an active slot, never
    # from an inactive slot's 0
    team = rew[nxt[:, 0] > 0.5][0]
    assert float(s.rewards[0]) == pytest.approx(float(team))


@pytest.mark.slow
def test_negative_team_reward_is_kept(vec):
    buf = _buffer(vec)
    obs = vec.reset()
    acts = np.zeros(vec.num_envs, dtype=int)
    nxt, rew, done, infos = vec.step(acts)
    active = nxt[:, 0] > 0.5
    rew = np.where(active, -7.5, 0.0)  # what time_penalty makes of it
    buf.add(obs, nxt, acts, rew, done, infos)
    assert float(buf.sample(1).rewards[0]) == pytest.approx(-7.5)


@pytest.mark.slow
def test_inactive_agents_do_not_change_the_loss(vec):
    model = QMIX("qmix", vec, learning_starts=0, seed=0)
    assert model.policy.n_agents == 5
    model.learn(40 * vec.num_envs)
    batch = model.replay_buffer.sample(32)
    loss = model.td_loss(batch)
    inactive = batch.active < 0.5
    assert inactive.any()
    scrambled = batch._replace(
        actions=torch.where(inactive, (batch.actions + 3) % vec.action_space.n, batch.actions),
        local=torch.where(inactive[..., None], torch.randn_like(batch.local), batch.local),
    )
    assert torch.allclose(model.td_loss(scrambled), loss)
    assert model._n_updates > 0


@pytest.mark.slow
def test_save_load_predict_and_exploration(vec, tmp_path):
    model = QMIX("qmix", vec, learning_starts=0, seed=0)
    model.learn(10 * vec.num_envs)
    model.save(tmp_path / "q.zip")
    loaded = load_model(tmp_path / "q.zip")
    assert isinstance(loaded, QMIX)
    obs = vec.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    # the replay buffer survives a save / load (training resume)
    model.save_replay_buffer(tmp_path / "replay.npz")
    loaded.load_replay_buffer(tmp_path / "replay.npz")
    assert loaded.replay_buffer.pos == model.replay_buffer.pos > 0
    np.testing.assert_array_equal(loaded.replay_buffer.acts, model.replay_buffer.acts)
    loaded.exploration_rate = 1.0
    rows = np.repeat(obs[:1], 200, axis=0)
    assert len(np.unique(loaded.predict(rows)[0])) > 5  # per-agent random actions


def test_buffer_size_counts_agent_steps_like_sb3(vec):
    from stable_baselines3.common.buffers import ReplayBuffer

    ours = _buffer(vec, size=1000)
    sb3 = ReplayBuffer(1000, vec.observation_space, vec.action_space, n_envs=vec.num_envs)
    assert ours.buffer_size == sb3.buffer_size == 1000 // vec.num_envs
