"""Corridor options (``algos.options``, ``corridor_update: option``): a draw's return is the
team's mean reward to its episode's end, across rollouts; a draw its CVs redraw is
dropped; the option loss moves the corridor head toward the lane that returned more; the
corridor leaves the joint log-probability. No SUMO: hand-made rollouts and the scripted
corridor env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.algos.options import Option, OptionBuffer
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 8, 3
KWARGS = {"action_mode": "maneuver", "local_context": True, "corridor_update": "option"}


def _rollout(steps: int, entries: int) -> dict[str, np.ndarray]:
    z = np.zeros((steps, entries))
    return {
        "observations": np.arange(steps * entries * 2, dtype=np.float32).reshape(steps, entries, 2),
        "rewards": z.copy(),
        "episode_starts": z.copy(),
        "draws": z.astype(bool),
        "lanes": z.astype(int),
        "log_prob": z.copy(),
        "opened": z.astype(bool),
        "active": np.ones((steps, entries), bool),
    }


def test_an_option_returns_the_team_mean_to_its_episode_end_across_rollouts():
    """Two env copies of two slots; copy 0 draws at step 1 (both CVs, lane 1) and its
    episode ends in the next rollout; copy 1 draws at step 0 and again at step 2 (every
    CV redraws: the first is dropped). The return is the mean over active slots."""
    buf = OptionBuffer(group_size=2, gamma=0.5, size=8)
    first = _rollout(4, 4)
    first["rewards"][:, 0:2] = [[9, 9], [2, 4], [1, 1], [4, 0]]  # copy 0
    first["active"][3, 1] = False  # slot 1 left: step 3's mean is slot 0's alone
    first["draws"][1, 0:2] = first["opened"][1, 0:2] = True
    first["lanes"][1, 0:2] = 1
    first["log_prob"][1, 0:2] = -0.7
    first["draws"][0, 2:4] = first["opened"][0, 2:4] = True
    first["opened"][2, 2:4] = True  # copy 1's redraw, counted for none of its rows
    first["draws"][2, 3] = True  # ... but for slot 3
    buf.add_rollout(**first)
    assert len(buf) == 0 and buf.dropped == 1  # copy 1's step-0 draw
    second = _rollout(4, 4)
    second["rewards"][:, 0:2] = [[2, 2], [8, 8], [5, 5], [5, 5]]
    second["episode_starts"][2, :] = 1  # copy 0 and 1 end after step 1
    buf.add_rollout(**second)
    assert len(buf) == 2 and buf.added == 2
    opt = buf.completed[0]
    expected = 3 + 0.5 * 1 + 0.25 * 4 + 0.125 * 2 + 0.0625 * 8
    assert opt.ret == pytest.approx(expected)
    np.testing.assert_array_equal(opt.rows, [0, 1])
    np.testing.assert_array_equal(opt.lanes, [1, 1])
    np.testing.assert_allclose(opt.log_prob, [-0.7, -0.7])
    np.testing.assert_array_equal(opt.obs, first["observations"][1, 0:2])
    np.testing.assert_array_equal(buf.completed[1].rows, [3])  # copy 1's redraw, slot 3
    batch = buf.batch()
    np.testing.assert_array_equal(batch.index, [0, 0, 1])
    assert batch.returns.shape == (2,)


def test_the_buffer_keeps_the_latest_options_and_checks_its_settings():
    buf = OptionBuffer(group_size=1, gamma=1.0, size=2)
    for k in range(3):
        buf.pending[0] = [Option(np.array([0]), np.zeros((1, 2)), np.array([k]), np.zeros(1))]
        buf._complete(0)
    assert [int(o.lanes[0]) for o in buf.completed] == [1, 2] and buf.added == 3
    with pytest.raises(ValueError, match="option buffer size"):
        OptionBuffer(1, 0.9, 0)
    with pytest.raises(ValueError, match="option gamma"):
        OptionBuffer(1, 0.0, 4)


def _env(dones_at: int | None = None) -> ScriptedVecEnv:
    active = np.ones((T + 1, SLOTS), bool)
    rewards = np.random.default_rng(0).normal(size=(T, SLOTS))
    dones = np.zeros(T, bool)
    if dones_at is not None:
        dones[dones_at] = True
    return ScriptedVecEnv(active, rewards, dones, action_mode="maneuver")


def _model(env, **kwargs) -> MAPPO:
    return MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, n_epochs=2, seed=0,
                 policy_kwargs={**KWARGS, **kwargs}, option_min=2)  # fmt: skip


@pytest.mark.parametrize("objective", ["clip", "value"])
def test_the_option_loss_moves_the_corridor_head_toward_the_better_lane(objective):
    env = _env()
    model = _model(env)
    model.option_objective = objective
    policy = model.policy
    obs = torch.as_tensor(env.reset())
    obs[:, policy.layout.decision] = 1.0
    model._options = OptionBuffer(SLOTS, model.gamma, 16)
    with torch.no_grad():
        p0 = policy._actor(obs)[0].corridor.probs[:, 0].mean()
    for k in range(8):  # lane 0 returns more than lane 1
        lanes = torch.full((SLOTS,), k % 2)
        with torch.no_grad():
            logp = policy.option_terms(obs)[0].log_prob(lanes)
        ret = 10.0 - 5.0 * (k % 2) + 0.1 * k
        model._options.completed.append(
            Option(np.arange(SLOTS), obs.numpy(), lanes.numpy(), logp.numpy(), ret)
        )
    losses = []
    for _ in range(5 if objective == "clip" else 60):
        loss, stats = model._option_loss()
        policy.optimizer.zero_grad()
        loss.backward()
        policy.optimizer.step()
        losses.append(loss.item())
    with torch.no_grad():
        p1 = policy._actor(obs)[0].corridor.probs[:, 0].mean()
    assert p1 > p0 + 0.01
    assert set(stats) >= {"option_value_loss", "corridor_entropy", "corridor_p0"}
    assert stats["corridor_p0"] + stats["corridor_p1"] == pytest.approx(1.0)
    if objective == "clip":
        assert "option_policy_loss" in stats
    else:  # a regression: no clip stops it, the lanes' values approach their returns
        assert losses[-1] < 0.5 * losses[0] and "option_policy_loss" not in stats
        with torch.no_grad():
            q = model.option_temperature * policy.option_terms(obs)[2][0]
        assert q[0] - q[1] > 1.0  # lane 0: +1 deviation of the returns, lane 1: -1


def test_the_corridor_leaves_the_joint_log_probability():
    """``option``: evaluate_actions' log-probability and entropy are ``joint``'s without the
    corridor's; sampling and the argmax are the same; the option needs a hierarchical
    variant; the choice is saved with the model."""
    env = _env()
    obs = torch.as_tensor(env.reset())
    obs[:, env.layout.decision] = 1.0
    joint, option = _model(env, corridor_update="joint"), _model(env)
    option.policy.load_state_dict(joint.policy.state_dict(), strict=False)
    actions = torch.tensor([[0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [2.0, 1.0, 0.0, 0.0]])
    with torch.no_grad():
        _, lp_j, ent_j = joint.policy.evaluate_actions(obs, actions)
        _, lp_o, ent_o = option.policy.evaluate_actions(obs, actions)
        dist, _ = joint.policy._actor(obs)
        det = [m.policy._predict(obs, deterministic=True) for m in (joint, option)]
    corridor = dist.corridor.log_prob(actions[:, 1].long())
    torch.testing.assert_close(lp_o, lp_j - corridor)
    torch.testing.assert_close(ent_o, ent_j - dist.corridor.entropy())
    torch.testing.assert_close(det[0], det[1])
    with pytest.raises(ValueError, match="corridor_update: option needs a hierarchical"):
        MAPPO("flat-gat", ScriptedVecEnv(np.ones((T + 1, SLOTS), bool), np.zeros((T, SLOTS)),
              np.zeros(T, bool), action_mode="lateral"), n_steps=T, batch_size=T * SLOTS,
              policy_kwargs={"corridor_update": "option"})  # fmt: skip
    with pytest.raises(ValueError, match="corridor_update must be one of"):
        _model(env, corridor_update="episode")


def test_mappo_follows_the_rollouts_draws_to_the_episode_end(tmp_path):
    """End to end on the scripted env: an open draw at step 0, redrawn at step 2 (dropped),
    the episode ends with step 5; after the second rollout the step-2 draw is complete
    with the hand-computed return, and the option loss has run. A saved model carries no
    option buffer and loads with an empty one."""
    env = _env(dones_at=5)
    for t in (0, 2):
        env.frames[t][:, env.layout.decision] = 1.0
    model = _model(env, corridor_credit="all")
    model.learn(2 * T * SLOTS)
    buf = model._options
    assert buf.dropped >= 1 and buf.added >= 1
    opt = buf.completed[0]
    team = env.rewards.mean(1)
    expected = sum(model.gamma**k * team[2 + k] for k in range(4))
    assert opt.ret == pytest.approx(expected, rel=1e-5)
    assert len(opt.rows) == SLOTS
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = MAPPO.load(path, env=env)
    assert loaded._options is None and loaded.policy.corridor_update == "option"
    assert loaded.option_min == 2


def test_a_flat_policy_has_no_corridor_draws():
    env = ScriptedVecEnv(np.ones((T + 1, SLOTS), bool), np.zeros((T, SLOTS)), np.zeros(T, bool),
                         action_mode="lateral")  # fmt: skip
    policy = MAPPO("flat-gat", env, n_steps=T, batch_size=T * SLOTS).policy
    obs = torch.as_tensor(env.reset())
    drawn, opened = policy.corridor_draws(obs, torch.zeros((SLOTS, 3)))
    assert not drawn.any() and not opened.any() and drawn.shape == (SLOTS,)


def test_the_option_objective_and_its_temperature_are_checked():
    from sb3_corridor.sim.config import ConfigError
    from sb3_corridor.training.algo_kwargs import check_algo_kwargs

    env = _env()
    cases = (
        ({"option_objective": "q"}, "option_objective must be one of"),
        ({"option_temperature": 0.0}, "option_temperature must be > 0"),
    )
    for bad, match in cases:
        with pytest.raises(ValueError, match=match):
            MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, policy_kwargs=KWARGS, **bad)
        with pytest.raises(ConfigError, match=next(iter(bad))):
            check_algo_kwargs("mappo", bad)


def test_the_corridor_head_can_learn_at_its_own_rate(tmp_path):
    """``corridor_lr_scale``: the corridor head in a third param group at that multiple of
    the actor's learning rate (the schedule keeps it), clipped with the actor; 1 keeps
    the two groups of models saved before it."""
    env = _env(dones_at=5)
    model = _model(env, corridor_lr_scale=30.0)
    groups = model.policy.optimizer.param_groups
    head = {id(p) for p in model.policy.planner.corridor_head.parameters()}
    assert len(groups) == 3 and {id(p) for p in groups[2]["params"]} == head
    model.learn(2 * T * SLOTS)
    lrs = [g["lr"] for g in model.policy.optimizer.param_groups]
    assert lrs[2] == pytest.approx(30.0 * lrs[0])
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = MAPPO.load(path, env=env)
    assert len(loaded.policy.optimizer.param_groups) == 3
    assert len(_model(env).policy.optimizer.param_groups) == 2
    with pytest.raises(ValueError, match="corridor_lr_scale must be > 0"):
        _model(env, corridor_lr_scale=0.0)
