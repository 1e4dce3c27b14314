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
    assert action_mode_of_space(make_action_space(mode, lanes=3)) == mode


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


def test_yield_slows_down_and_keep_going_cruises(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, action_mode="yield")
    yielding = _speeds(env, 3, 1)
    cruising = _speeds(env, 3, 0)
    # yielding CVs slow towards the hold speed; cruising ones track the normal speed
    assert yielding[-1].mean() < cruising[-1].mean() - 1.0
    normal = env.config.reward_constants.normal_speed
    assert abs(cruising[-1].mean() - normal) < 1.0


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
