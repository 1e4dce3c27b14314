"""PettingZoo contract, determinism, state(), agent slots."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from sb3_corridor.envs import CorridorParallelEnv
from sb3_corridor.sim import backend
from sb3_corridor.sim.backend import BackendBusyError
from tests.conftest import rollout

pytestmark = pytest.mark.slow  # real SUMO / subprocesses (see tests/conftest.py)


def test_parallel_api_test(make_env, small_config):
    parallel_api_test(make_env(small_config), num_cycles=300)


def test_parallel_seed_test_on_the_default_backend(small_config, capfd, monkeypatch):
    monkeypatch.setattr(backend, "_AUTO_WARNED", False)
    # two simulations alive at once: libsumo allows one per process, the default ("auto")
    # runs the second over traci
    parallel_seed_test(lambda: CorridorParallelEnv(small_config), num_cycles=100)
    assert "further ones use traci" in capfd.readouterr().err


def _trajectory(env: CorridorParallelEnv, seed: int) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    rng = np.random.default_rng(123)

    def policy(env, obs):
        return {a: rng.uniform(-1, 1, 2).astype(np.float32) * [4, 1] for a in env.agents}

    rollout(env, seed, policy, record=lambda e: out.append(e.state()))
    return out


def test_same_seed_same_trajectory_and_backends_agree(make_env, small_config):
    env = make_env(small_config)
    first = _trajectory(env, 5)
    again = _trajectory(env, 5)
    assert len(first) == len(again)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    other = _trajectory(env, 6)
    same_len = len(other) == len(first)
    assert not same_len or not all(np.array_equal(a, b) for a, b in zip(first, other, strict=True))
    env.close()
    via_traci = _trajectory(make_env(small_config, backend="traci"), 5)
    assert len(via_traci) == len(first)
    assert all(np.allclose(a, b, atol=1e-4) for a, b in zip(first, via_traci, strict=False))


def test_reset_inserts_every_vehicle_before_the_clock_starts(make_env, small_config):
    env = make_env(small_config)
    env.reset(seed=3)
    spec, snap = env.episode_spec, env.simulation.snapshot
    assert snap.time == 0.0
    assert snap.present.all() and len(snap.x) == spec.n_vehicles + 1
    assert np.allclose(snap.x[1:], spec.front, atol=1e-3)
    assert np.array_equal(snap.lane[1:], spec.lane)
    assert snap.x[0] == pytest.approx(small_config.scenario.emv_depart_pos)
    assert snap.speed[0] == pytest.approx(small_config.scenario.emv_depart_speed)


def test_state_matches_shared_part_of_observations(make_env, small_config):
    env = make_env(small_config)
    obs, _ = env.reset(seed=0)
    state = env.state()
    assert env.state_space.contains(state)
    lay = env.layout
    active = [a for a in env.agents if obs[a][0] == 1.0]
    assert active
    for a in active:
        assert np.array_equal(obs[a][lay.shared], state)


def test_inactive_slots_get_zero_observation_and_reward(make_env):
    env = make_env(vehicles=6, cv_rate=0.5, n_agent_slots=6)
    obs, _ = env.reset(seed=0)
    n_cv = env.episode_spec.n_cvs
    assert n_cv == 3
    for k, a in enumerate(env.possible_agents):
        assert (obs[a][0] == 1.0) == (k < n_cv)
        if k >= n_cv:
            assert not obs[a].any()
    obs, rew, *_, infos = env.step({a: np.array([4.0, 1.0], np.float32) for a in env.agents})
    for k, a in enumerate(env.possible_agents):
        assert infos[a]["active"] == (k < n_cv)
        if k >= n_cv:
            assert rew[a] == 0.0 and not obs[a].any()
        else:
            assert rew[a] != 0.0


def test_reward_terms_and_weights_in_info(make_env):
    env = make_env(vehicles=6, reward_weights=[1, 0, 0, 0, 0])
    env.reset(seed=0)
    _, rew, _, _, infos = env.step({})
    a = env.possible_agents[0]
    terms = infos[a]["reward_terms"]
    assert set(terms) == {
        "emv_progress",
        "corridor_clearance",
        "collision",
        "traffic_efficiency",
        "smoothness",
        "path_shaping",  # per slot, weight 0 by default (envs.reward)
    }
    assert rew[a] == pytest.approx(terms["emv_progress"])


def test_second_libsumo_simulation_in_one_process_is_refused(make_env, small_config):
    make_env(small_config, backend="libsumo").reset(seed=0)
    with pytest.raises(BackendBusyError, match="one simulation per process"):
        make_env(small_config, backend="libsumo").reset(seed=0)


def test_hierarchical_mode_holds_the_plan_between_decisions(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, action_mode="hierarchical", planner_interval=5)
    obs, _ = env.reset(seed=0)
    lay = env.layout
    a = env.possible_agents[0]
    assert env.action_space(a).shape == (4,)
    flags, held = [], []
    for t in range(11):
        flags.append(float(obs[a][lay.decision][0]))
        plan = 3.0 if t == 0 else 1.0  # only decision steps (t = 0, 5, 10) are read
        obs, _, _, _, infos = env.step(
            {x: np.array([plan, 1.0, 0.0, 0.0], np.float32) for x in env.agents}
        )
        held.append((infos[a]["strategy"], float(obs[a][lay.strategy][0])))
    assert flags == [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    assert [h[0] for h in held] == [3, 3, 3, 3, 3, 1, 1, 1, 1, 1, 1]
    assert all(h[0] == h[1] for h in held)  # the observation carries the held strategy


def test_time_penalty_is_subtracted_every_step(make_env):
    env = make_env(vehicles=6, reward_weights=[1, 0, 0, 0, 0], time_penalty=9.0)
    env.reset(seed=0)
    _, rew, _, _, infos = env.step({})
    a = env.possible_agents[0]
    assert rew[a] == pytest.approx(infos[a]["reward_terms"]["emv_progress"] - 9.0)


def test_a_cv_that_leaves_is_paid_for_its_exit_step_then_nothing(make_env):
    # CVs at full throttle outrun the EMV and leave the segment before the episode ends
    env = make_env(vehicles=6, cv_rate=1.0, n_agent_slots=6)
    obs, _ = env.reset(seed=0)
    full = {a: np.array([4.0, 0.0], np.float32) for a in env.possible_agents}
    exits = 0
    was = {a: bool(obs[a][0]) for a in env.possible_agents}
    while env.agents:
        _, rew, term, trunc, infos = env.step(full)
        now = {a: infos[a]["active"] for a in env.possible_agents}
        team = next((rew[a] for a in env.possible_agents if was[a]), 0.0)
        for a in env.possible_agents:
            # every slot that acted gets the team reward, its exit step included
            assert rew[a] == (team if was[a] else 0.0)
            exits += was[a] and not now[a] and not (any(term.values()) or any(trunc.values()))
        was = now
    assert exits >= 1


def test_with_exited_slots_team_a_cv_that_leaves_keeps_the_team_reward_and_the_state(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, n_agent_slots=6, exited_slots="team")
    obs, _ = env.reset(seed=0)
    full = {a: np.array([4.0, 0.0], np.float32) for a in env.possible_agents}
    lay, cvs = env.layout, [a for a in env.possible_agents if obs[a][0]]
    gone: set[str] = set()
    while env.agents:
        obs, rew, _, _, infos = env.step(full)
        team = next((rew[a] for a in cvs if a not in gone), None)  # a slot that acted
        for a in cvs:
            if a in gone:  # left before this step: the team reward, and the state
                assert team is None or rew[a] == pytest.approx(team)
                assert obs[a][lay.ego_index][0] == -1.0 and obs[a][lay.active][0] == 0.0
                np.testing.assert_array_equal(obs[a][lay.shared], env.state())
                assert not obs[a][lay.local].any()
        gone |= {a for a in cvs if not infos[a]["active"]}
    assert gone, "no CV left before the EMV: the test saw nothing"
