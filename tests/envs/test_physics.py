"""Physical sanity on real SUMO: speed caps, the T_EMV floor, collisions, crashes."""

from __future__ import annotations

import os
import signal
import time
import warnings

import numpy as np
import pytest

from sb3_corridor.baselines import HeuristicPolicy
from sb3_corridor.sim.backend import SumoError
from sb3_corridor.sim.simulation import CollisionWarning
from tests.conftest import rollout

pytestmark = pytest.mark.slow  # real SUMO / subprocesses (see tests/conftest.py)


def _full_throttle(env, obs):
    return {a: np.array([4.0, 1.0], np.float32) for a in env.agents}


def test_no_vehicle_exceeds_its_own_max_speed_even_with_checks_off(make_env):
    """Speed mode 0 lets setSpeed bypass every cap; the command clip must still hold."""
    env = make_env(vehicles="6-9", cv_rate=1.0, time_limit=40.0)
    worst = []

    def record(env):
        snap = env.simulation.snapshot
        worst.append(float(np.max(snap.speed - snap.max_speed)))
        assert snap.speed[0] <= env.config.scenario.emv_speed + 1e-6

    for seed in range(3):
        env.reset(seed=seed)
        sim = env.simulation
        for row in sim.cv_rows:  # the dangerous mode: no safe speed, no max speed
            sim.api.vehicle.setSpeedMode(sim._ids[row], 0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CollisionWarning)
            obs = None
            while env.agents:
                obs, *_ = env.step(_full_throttle(env, obs))
                record(env)
    assert max(worst) <= 1e-6
    assert max(worst) > -1.0  # CVs did reach their cap: the test exercised the clip


def test_empty_road_emv_time_is_the_physical_floor(make_env):
    env = make_env(vehicles=0, n_agent_slots=1)
    floor = env.config.scenario.emv_floor_time
    for seed in range(3):
        m = rollout(env, seed)
        assert m["emv_finished"]
        assert abs(m["t_emv"] - 200.0 / 12.0) <= 0.5
        assert m["t_emv"] >= floor - 1e-9
        assert m["t_corridor"] == 0.0 and not m["collided"]


@pytest.mark.parametrize("mode", ["sumo", "controlled"])
def test_t_emv_is_never_below_the_floor(make_env, mode):
    env = make_env(vehicles="6-12", cv_rate=1.0, cv_mode=mode)
    floor = env.config.scenario.emv_floor_time
    heur = HeuristicPolicy()

    def policy(env, obs):
        batch = np.stack([obs[a] for a in env.possible_agents])
        acts = heur.act(batch, env.layout, env.config.scenario)
        return dict(zip(env.possible_agents, acts, strict=False))

    for seed in range(6):
        m = rollout(env, seed, policy if mode == "controlled" else None)
        assert m["t_emv"] >= floor - 1e-9
        assert 0.0 <= m["t_corridor"] <= m["t_emv"] + 1e-9


def test_nocontrol_has_no_collisions_and_is_slower_than_the_floor(make_env):
    env = make_env(vehicles="9-12", cv_mode="sumo")
    times = []
    for seed in range(5):
        with warnings.catch_warnings():
            warnings.simplefilter("error", CollisionWarning)
            m = rollout(env, seed)
        assert not m["collided"]
        times.append(m["t_emv"])
    assert np.mean(times) > env.config.scenario.emv_floor_time + 2.0


def _ram(env) -> dict:
    """Turn SUMO's safety checks of every CV off (speed mode 0); the leading CV brakes,
    every other one accelerates into it."""
    env.reset(seed=0)
    sim = env.simulation
    for row in sim.cv_rows:
        sim.api.vehicle.setSpeedMode(sim._ids[row], 0)
    lead = int(np.argmax(env.episode_spec.front))  # CV slot k = background vehicle k here
    return {
        a: np.array([-4.0 if k == lead else 4.0, 0.0], np.float32)
        for k, a in enumerate(env.possible_agents)
    }


def test_collision_is_reported_warned_and_penalised(make_env):
    """Without the safety layer, ram a CV whose SUMO checks are off into its leader."""
    env = make_env(vehicles=12, cv_rate=1.0, lanes=1, emv_lane=0, time_limit=30.0,
                   cv_safety=False)  # fmt: skip
    ram = _ram(env)
    seen_penalty = False
    with pytest.warns(CollisionWarning):
        while env.agents:
            _, _, _, _, infos = env.step(ram)
            terms = infos[env.possible_agents[0]]["reward_terms"]
            seen_penalty |= terms["collision"] == -10.0
    m = env.last_episode_metrics
    assert m["collided"] and m["n_collisions"] > 0 and seen_penalty
    # collision.action=warn: nobody is teleported away
    assert env.simulation.snapshot.present[1:].sum() >= 1


def test_the_safety_layer_stops_a_ram_even_with_sumos_checks_off(make_env):
    """The same commands with the CVs' safety layer (the default): no contact, and the
    rammers still follow (they are capped, not stopped)."""
    env = make_env(vehicles=12, cv_rate=1.0, lanes=1, emv_lane=0, time_limit=30.0)
    ram = _ram(env)
    moved = 0.0
    while env.agents:
        env.step(ram)
        moved = max(moved, float(env.simulation.snapshot.speed[1:].max()))
    m = env.last_episode_metrics
    assert not m["collided"] and m["n_collisions"] == 0
    assert moved > 1.0


def test_sumo_death_raises_and_reset_recovers(make_env, small_config):
    env = make_env(small_config, backend="traci")
    env.reset(seed=0)
    env.step({})
    proc = env.simulation.connection.process
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    start = time.monotonic()
    with pytest.raises(SumoError, match="SUMO died"):
        for _ in range(5):
            env.step({})
    assert time.monotonic() - start < 10.0
    _obs, _ = env.reset(seed=1)
    assert env.agents and env.simulation.snapshot.present.all()
    env.step({})


def test_cv_max_speed_caps_controlled_cvs(make_env):
    env = make_env(vehicles=6, cv_rate=1.0, cv_max_speed=8.0, time_limit=30.0)
    top = 0.0
    env.reset(seed=0)
    while env.agents:
        env.step(_full_throttle(env, None))
        snap = env.simulation.snapshot
        top = max(top, float(snap.speed[snap.is_cv & snap.present].max(initial=0.0)))
    assert 7.0 < top <= 8.0 + 1e-6
