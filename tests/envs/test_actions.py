"""Discrete action modes: the yield maneuver, the acceleration x lane grid, space round trip."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.envs.actions import (
    ACTION_MODES,
    action_mode_of_space,
    discrete_commands,
    make_action_space,
)


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_action_mode_of_space_inverts_make_action_space(mode):
    want = mode if mode != "committed-yield" else "yield"  # it shares yield's Discrete(2)
    assert action_mode_of_space(make_action_space(mode, lanes=3)) == want


def test_a_policy_names_the_mode_its_space_cannot_tell():
    from types import SimpleNamespace

    from sb3_corridor.envs.actions import model_action_mode

    space = make_action_space("committed-yield", lanes=2)
    bare = SimpleNamespace(action_space=space, policy=SimpleNamespace())
    policy = SimpleNamespace(action_mode="committed-yield")
    named = SimpleNamespace(action_space=space, policy=policy)
    assert (model_action_mode(bare), model_action_mode(named)) == ("yield", "committed-yield")


def test_discrete_grid():
    cmd = discrete_commands(np.array([0, 2, 14, 7]))
    np.testing.assert_allclose(cmd, [[-3.0, -1.0], [0.0, -1.0], [3.0, 1.0], [0.0, 0.0]])


def _speeds(env, seed, action):
    env.reset(seed=seed)
    cv = env.simulation.cv_rows
    speeds = []
    for _ in range(12):
        env.step(dict.fromkeys(env.agents, action))
        speeds.append(env.simulation.snapshot.speed[cv])
    return np.array(speeds)


@pytest.mark.slow
def test_yield_slows_down_and_keep_going_cruises(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, action_mode="yield")
    yielding = _speeds(env, 3, 1)
    cruising = _speeds(env, 3, 0)
    # yielding CVs slow towards the hold speed; cruising ones track the normal speed
    assert yielding[-1].mean() < cruising[-1].mean() - 1.0
    normal = env.config.reward_constants.normal_speed
    assert abs(cruising[-1].mean() - normal) < 1.0


@pytest.mark.slow
def test_yield_moves_cvs_out_of_the_emv_lane(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, action_mode="yield")
    env.reset(seed=5)
    sim = env.simulation
    emv_lane = lambda: sim.snapshot.lane[0]  # noqa: E731
    in_lane = lambda: np.sum(sim.snapshot.lane[sim.cv_rows] == emv_lane())  # noqa: E731
    before = in_lane()
    assert before > 0
    for _ in range(20):
        if not env.agents:
            break
        env.step(dict.fromkeys(env.agents, 1))
    assert in_lane() < before


def _play(env, seed, act):
    obs, _ = env.reset(seed=seed)
    asked = 0
    while env.agents:
        asked += sum(int(obs[a][2] > 0.5) for a in env.agents)
        obs, *_ = env.step(act(env, obs))
    env.close()
    return env.last_episode_metrics, asked


@pytest.mark.slow
def test_committed_yield_always_yes_is_the_rule_heuristic(make_env):
    from sb3_corridor.baselines.heuristic import HeuristicPolicy

    rule = HeuristicPolicy()

    def heuristic(env, obs):
        batch = np.stack([obs[a] for a in env.possible_agents])
        acts = rule.act(batch, env.layout, env.config.scenario)
        return {a: acts[i] for i, a in enumerate(env.possible_agents)}

    kw = {"vehicles": 9, "cv_rate": 1.0, "n_agent_slots": 9}
    for seed in (0, 3):
        ref, _ = _play(make_env(**kw), seed, heuristic)
        yes, asked = _play(
            make_env(action_mode="committed-yield", **kw), seed,
            lambda env, obs: dict.fromkeys(env.agents, 1),
        )  # fmt: skip
        assert yes["t_emv"] == ref["t_emv"] and asked > 0
        no, _ = _play(
            make_env(action_mode="committed-yield", **kw), seed,
            lambda env, obs: dict.fromkeys(env.agents, 0),
        )  # fmt: skip
        assert no["t_emv"] != ref["t_emv"]


@pytest.mark.slow
def test_a_committed_yield_is_held_and_nobody_else_is_asked(make_env):
    env = make_env(action_mode="committed-yield", vehicles=12, cv_rate=1.0, n_agent_slots=12)
    lay = env.layout
    held_steps = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            batch = np.stack([obs[a] for a in env.possible_agents])
            asked = batch[:, lay.decision][:, 0] > 0.5
            held = batch[:, lay.strategy][:, 0] > 0.5
            assert not (asked & held).any()  # a held yield is not asked again
            assert not (asked & (batch[:, 0] < 0.5)).any()  # inactive slots are never asked
            held_steps += int(held.sum())
            # yield when asked, "no" from everyone else: held yields must stay held
            obs, *_ = env.step({a: int(asked[i]) for i, a in enumerate(env.possible_agents)})
    assert held_steps > 0
