"""The ``congested`` scenario: presets, validation, jam sampling, V2X, EMV driver, siren,
rescue-lane rule (pure, no SUMO) and real-SUMO checks (``slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.baselines import RescueLanePolicy, get_baseline
from sb3_corridor.envs.actions import action_type
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.envs.scenarios import SCENARIOS
from sb3_corridor.envs.v2x import V2XChannel
from sb3_corridor.sim.config import ConfigError, ScenarioConfig
from sb3_corridor.sim.emv_driver import GapSeekingDriver
from sb3_corridor.sim.scenario import sample_drivers, sample_episode
from sb3_corridor.sim.siren import SirenResponse
from tests.conftest import TraciRecorder, make_snapshot, rollout


def congested(**kw) -> EnvConfig:
    return EnvConfig.from_kwargs(scenario="congested", **kw)


# ------------------------------------------------------------------ presets, validation
def test_scenario_name_selects_preset_and_other_options_override_it():
    cfg = congested(lanes=3, hv_compliance=0.2)
    assert cfg.scenario.traffic == "jam" and cfg.scenario.sublane and cfg.scenario.v2x
    assert cfg.scenario.lanes == 3 and cfg.scenario.hv_compliance == 0.2
    # density is per km and lane: 3 lanes carry 1.5x the vehicles of 2 lanes
    lo, hi = cfg.scenario.density
    assert cfg.scenario.vehicles == (round(lo * 0.2 * 3), round(hi * 0.2 * 3))
    assert congested().scenario.vehicles == (round(lo * 0.2 * 2), round(hi * 0.2 * 2))
    assert congested(vehicles="20-22").scenario.vehicles == (20, 22)
    assert EnvConfig.from_kwargs(scenario="paper") == EnvConfig()
    levels = [EnvConfig.from_kwargs(scenario=f"congested-{k}").scenario.vehicles[0]
              for k in ("light", "medium", "heavy")]  # fmt: skip
    assert levels == sorted(levels) and len(set(levels)) == 3
    assert set(SCENARIOS) >= {"paper", "congested"}


def test_env_kwargs_with_a_scenario_name_use_the_preset():
    from sb3_corridor.envs.corridor_env import CorridorParallelEnv

    env = CorridorParallelEnv(scenario="congested", lanes=3)
    assert env.config.scenario.lanes == 3 and env.config.max_vehicles == 72
    assert env.layout.v2x


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"scenario": "jammed"}, "scenario"),
        ({"scenario": "congested", "hv_compliance": 1.5}, "hv_compliance"),
        ({"scenario": "congested", "v2x_loss": -0.1}, "v2x_loss"),
        ({"scenario": "congested", "v2x_latency": "abc"}, "v2x_latency"),
        ({"scenario": "congested", "siren_range": -1}, "siren_range"),
        ({"scenario": "congested", "traffic": "slow"}, "traffic"),
        ({"scenario": "congested", "emv_lateral": "weave"}, "emv_lateral"),
        ({"scenario": "congested", "bottleneck_length": 0}, "bottleneck_length"),
        ({"scenario": "congested", "sublane": "yes"}, "sublane"),
        ({"hv_compliance": 0.5}, "hv_compliance"),  # needs the sublane model
        ({"action_mode": "lateral"}, "lateral"),  # needs the sublane model
        ({"emv_lateral": "gap"}, "emv_lateral"),
    ],
)
def test_bad_values_name_the_field(bad, field):
    with pytest.raises(ConfigError, match=field):
        EnvConfig.from_kwargs(**bad)


# ------------------------------------------------------------------ sampling
def test_jam_fills_segment_evenly_and_downstream_with_filler():
    cfg = congested().scenario
    spec = sample_episode(cfg, np.random.default_rng(3))
    counts = np.bincount(spec.lane, minlength=cfg.lanes)
    assert counts.max() - counts.min() <= 1
    assert cfg.vehicles[0] <= spec.n_vehicles <= cfg.vehicles[1]
    assert (spec.front <= cfg.road_length).all() and (spec.front >= spec.length).all()
    assert len(spec.filler_front) > 0
    assert (spec.filler_front > cfg.road_length).all()
    assert (spec.filler_front <= cfg.road_length + cfg.downstream_length).all()
    for ln in range(cfg.lanes):  # gaps respected in every lane
        f = np.sort(spec.front[spec.lane == ln])
        assert (np.diff(f) >= cfg.min_gap).all()


def test_paper_draws_unchanged_by_driver_draws():
    cfg = ScenarioConfig()
    a = sample_episode(cfg, np.random.default_rng(7))
    b = sample_drivers(a, np.random.default_rng(1))
    assert np.array_equal(a.front, b.front) and len(a.filler_front) == 0
    assert b.compliance_draw.shape == (a.n_vehicles,)


# ------------------------------------------------------------------ action types
def test_action_types_know_their_spaces():  # the round trip: tests/envs/test_actions.py
    assert action_type("lateral").space(2).shape == (3,)
    with pytest.raises(ValueError, match="action_mode"):
        action_type("teleport")


def test_layout_from_size_recognises_the_v2x_field():
    for m in (12, 32, 72):
        for v2x in (False, True):
            lay = ObservationLayout(m, v2x=v2x)
            assert ObservationLayout.from_size(lay.size) == lay
    with pytest.raises(ValueError):
        ObservationLayout.from_size(7)


# ------------------------------------------------------------------ V2X
def _v2x_cfg(**kw) -> ScenarioConfig:
    return congested(**kw).scenario


def test_v2x_latency_delays_by_whole_steps_and_range_limits():
    cfg = _v2x_cfg(v2x_latency=0.6, v2x_range=50.0)  # 0.6 s at 0.5 s steps: 2 steps late
    ch = V2XChannel(cfg, 2, np.random.default_rng(0))
    rows = np.array([1, 2])
    for step in range(4):
        snap = make_snapshot([10.0 * step, 20.0, 200.0], [0, 0, 1])
        snap.time = 0.5 * step
        ch.update(snap, rows)
        if step < 2:
            assert not ch.known.any()
    assert ch.known.tolist() == [True, False]  # the second CV is out of range
    assert ch.state[0, 0] == pytest.approx(10.0)  # sent at step 1, received at step 3
    assert ch.age(1.5)[0] == pytest.approx(1.0 / 10.0)


def test_v2x_loss_is_coupled_across_loss_levels():
    def received(loss):
        ch = V2XChannel(_v2x_cfg(v2x_loss=loss, v2x_latency=0.0), 3, np.random.default_rng(5))
        got = []
        for step in range(40):
            snap = make_snapshot([0.0, 10.0, 20.0, 30.0], [0, 0, 1, 1])
            snap.time = 0.5 * step
            before = ch.sent_at.copy()
            ch.update(snap, np.array([1, 2, 3]))
            got.append(ch.sent_at != before)
        return np.array(got)

    none, some, most = received(0.0), received(0.3), received(0.8)
    assert none.all() and not most.all()
    assert (most <= some).all() and (some <= none).all() and most.sum() < some.sum()


def test_v2x_apply_overwrites_only_the_emv_fields():
    from sb3_corridor.envs.observation import ObservationEncoder

    cfg = _v2x_cfg()
    enc = ObservationEncoder(cfg, 8)
    snap = make_snapshot([50.0, 80.0, 100.0], [0, 0, 1])
    rows, active = np.array([1, 2]), np.array([True, True])
    obs, state = enc.encode(snap, rows, active, 3)
    truth = obs.copy()
    ch = V2XChannel(cfg, 2, np.random.default_rng(0))
    ch.known[:] = [True, False]
    ch.state[0] = [40.0, 1.75, 10.0, 0.0, 0.0]
    ch.sent_at[0] = -1.0
    ch.apply(obs, enc.layout, snap, rows, (200.0, 3.5, 13.89, 4.0, 2))
    lay = enc.layout
    assert obs[0, lay.local][0] == pytest.approx((40.0 - 80.0) / 200.0)
    assert obs[1, lay.mask][0] == 0.0 and obs[0, lay.mask][0] == 1.0  # unknown: no EMV row
    assert obs[1, lay.v2x_age][0] == 1.0 and obs[0, lay.v2x_age][0] == pytest.approx(0.1)
    assert np.array_equal(obs[:, lay.mask][:, 1:], truth[:, lay.mask][:, 1:])
    assert np.array_equal(obs[2], truth[2])  # an empty slot stays empty
    assert np.array_equal(state, enc.encode(snap, rows, active, 3)[1])  # truth for the critic


# ------------------------------------------------------------------ EMV driver, siren
def test_emv_driver_steers_into_a_rescue_lane_between_edge_aligned_cars():
    cfg = congested().scenario
    # EMV in lane 0's centre; ahead: lane 0 car at its right edge, lane 1 car at its left
    snap = make_snapshot([0.0, 20.0, 22.0], [0, 0, 1], lat=[0.0, -0.85, 0.85],
                         width=[cfg.emv_width, 1.8, 1.8])  # fmt: skip
    driver = GapSeekingDriver(cfg)
    api = TraciRecorder()
    driver.step(api, "emv", snap)
    assert abs(driver.target - cfg.lane_width) < 0.3  # the lane boundary
    assert api.calls[0][0] == "changeSublane" and api.calls[0][2] > 0


def test_emv_driver_never_moves_into_a_vehicle_beside_it():
    cfg = congested().scenario
    # a centred car in lane 1 right beside the EMV (which is near the boundary)
    snap = make_snapshot([50.0, 48.0], [0, 1], lat=[1.0, 0.0], width=[cfg.emv_width, 1.8])
    driver = GapSeekingDriver(cfg)
    ok = driver.reachable(snap)
    edge = snap.y[1] - (1.8 + cfg.emv_width) / 2 - cfg.min_gap_lat  # clearance kept
    assert not ok[driver.candidates > edge].any()
    assert ok[driver.candidates < snap.y[0]].all()  # moving away stays possible


def test_emv_driver_sends_a_reached_target_once_so_sumo_stops_the_last_move():
    cfg = congested().scenario
    snap = make_snapshot([0.0, 20.0, 22.0], [0, 0, 1], lat=[0.0, -0.85, 0.85],
                         width=[cfg.emv_width, 1.8, 1.8])  # fmt: skip
    driver, api = GapSeekingDriver(cfg), TraciRecorder()
    driver.step(api, "emv", snap)  # far from the boundary: a move is sent
    moves = lambda: [c for c in api.calls if c[0] == "changeSublane"]  # noqa: E731
    assert len(moves()) == 1
    snap.y[0] = driver.target + 0.02  # within the dead band of the target
    driver.step(api, "emv", snap)
    driver.step(api, "emv", snap)
    # once, to end SUMO's request there (it would carry the rest of the first one on)
    assert len(moves()) == 2 and abs(moves()[1][2] + 0.02) < 1e-9


def test_emv_driver_crawls_past_a_vehicle_closer_than_its_gap_that_it_does_not_touch():
    cfg = congested().scenario
    # a human 2 m ahead whose body is 0.15 m clear of the EMV's: inside min_gap_lat
    y_h = 1.8 / 2 + cfg.emv_width / 2 + 0.15
    snap = make_snapshot([100.0, 106.5], [1, 1], lat=[0.0, -y_h], speed=[0.0, 0.0],
                         length=[6.5, 4.5], width=[cfg.emv_width, 1.8])  # fmt: skip
    driver, api = GapSeekingDriver(cfg), TraciRecorder()
    driver.step(api, "emv", snap)
    speeds = [c[2] for c in api.calls if c[0] == "setSpeed"]
    assert speeds and 0.0 < speeds[-1] <= 2.0  # crawls instead of waiting for it
    touching = make_snapshot([100.0, 106.5], [1, 1], lat=[0.0, -(y_h - 0.2)],
                             speed=[0.0, 0.0], length=[6.5, 4.5],
                             width=[cfg.emv_width, 1.8])  # fmt: skip
    driver, api = GapSeekingDriver(cfg), TraciRecorder()
    driver.step(api, "emv", touching)
    assert [c[2] for c in api.calls if c[0] == "setSpeed"][-1] == 0.0  # bodies overlap


def test_siren_response_waits_for_range_and_reaction_time_then_returns():
    cfg = congested().scenario
    resp = SirenResponse(cfg, np.array([1, 2]))
    api = TraciRecorder()
    ids = ["emv", "a", "b"]
    snap = make_snapshot([0.0, 40.0, 30.0], [0, 0, 1], length=[6.5, 4.5, 4.5])
    for t, x_emv in ((0.0, 0.0), (0.5, 10.0), (1.0, 10.0), (1.5, 10.0)):
        snap.time, snap.x[0] = t, x_emv
        resp.step(api, ids, snap)
    # "b" (rear at 25.5 m) heard at t=0.5 (within 25 m), acted at t=1.5; "a" (rear 35.5) never
    assert api.calls == [("setLateralAlignment", "b", "left")]
    snap.time, snap.x[0] = 2.0, 45.0  # the EMV's rear is 8.5 m past b's front
    resp.step(api, ids, snap)
    assert api.calls[-1] == ("setLateralAlignment", "b", "center")


def test_rescue_lane_rule_moves_to_the_edge_away_from_the_corridor():
    from sb3_corridor.envs.observation import ObservationEncoder

    cfg = congested().scenario
    enc = ObservationEncoder(cfg, 8)
    snap = make_snapshot([0.0, 40.0, 45.0, 300.0], [0, 0, 1, 1])
    obs, _ = enc.encode(snap, np.array([1, 2, 3]), np.array([True, True, True]), 3)
    obs[:, enc.layout.v2x_age] = 0.05
    act = RescueLanePolicy().act(obs, enc.layout, cfg)
    assert act[0, 2] == -1.0 and act[1, 2] == 1.0  # right lane right, leftmost lane left
    assert act[2, 2] == 0.0  # the EMV is more than reaction_distance behind
    obs[:, enc.layout.v2x_age] = 1.0  # no V2X message: nobody reacts
    assert (RescueLanePolicy().act(obs, enc.layout, cfg)[:, 2] == 0).all()


def test_rescue_lane_rule_slows_only_when_boxed_in():
    from sb3_corridor.envs.observation import ObservationEncoder

    cfg = congested().scenario
    enc = ObservationEncoder(cfg, 8)
    # two CVs in lane 0, 20 m ahead of the EMV: one centred (boxed in), one at its edge
    snap = make_snapshot([0.0, 26.5, 27.0], [0, 0, 1], lat=[0.0, 0.0, 0.85])
    obs, _ = enc.encode(snap, np.array([1, 2]), np.array([True, True]), 2)
    obs[:, enc.layout.v2x_age] = 0.05
    act = RescueLanePolicy().act(obs, enc.layout, cfg)
    assert act[0, 0] < 0 and act[1, 0] == cfg.cv_accel  # only the boxed-in one slows


def test_rescue_lane_rule_resumes_only_once_the_emv_is_clear_ahead():
    from sb3_corridor.envs.observation import ObservationEncoder

    cfg = congested().scenario
    enc = ObservationEncoder(cfg, 8)
    # the EMV's front 5 m and 35 m past two CVs' fronts (resume_margin 30 m)
    snap = make_snapshot([50.0, 45.0, 15.0], [0, 0, 0], lat=[0.0, -0.85, -0.85])
    obs, _ = enc.encode(snap, np.array([1, 2]), np.array([True, True]), 2)
    obs[:, enc.layout.v2x_age] = 0.05
    act = RescueLanePolicy().act(obs, enc.layout, cfg)
    assert act[0, 2] == -1.0 and act[1, 2] == 0.0  # level: stay at the edge; past: centre
    assert (act[:, 0] == cfg.cv_accel).all()  # nobody slows for an EMV that is past


def test_baselines_set_compliance_and_action_mode():
    base = congested()
    assert get_baseline("nocontrol").env_config(base).scenario.hv_compliance == 0.0
    assert get_baseline("bluelight").env_config(base).scenario.hv_compliance == 0.0
    assert get_baseline("siren").env_config(base).scenario.hv_compliance == 0.5
    assert get_baseline("heuristic").env_config(base).action_mode == "lateral"
    assert get_baseline("heuristic").env_config(EnvConfig()).action_mode == "control"
    assert get_baseline("throttle").env_config(base).cv_mode == "controlled"


# ------------------------------------------------------------------ real SUMO
def _policy(name, env):
    act = get_baseline(name).act

    def run(env, obs):
        if act is None:
            return {}
        batch = np.stack([obs[a] for a in env.possible_agents])
        out = act(batch, env.layout, env.config.scenario)
        return {a: out[i] for i, a in enumerate(env.possible_agents)}

    return run


@pytest.mark.slow
def test_congested_passes_the_pettingzoo_api_test(make_env):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(make_env(congested(cv_rate=0.67, action_mode="lateral")), num_cycles=200)


@pytest.mark.slow
def test_congested_rescue_lane_beats_nocontrol_and_throttle_does_not(make_env):
    results = {}
    for name in ("nocontrol", "throttle", "heuristic"):
        env = make_env(get_baseline(name).env_config(congested(cv_rate=1.0)))
        results[name] = [rollout(env, s, _policy(name, env)) for s in (11, 12)]
        env.close()
    t = {k: np.mean([m["t_emv"] for m in v]) for k, v in results.items()}
    floor = congested().scenario.emv_floor_time
    assert t["nocontrol"] > floor + 8.0  # the EMV is really blocked
    assert t["heuristic"] < floor + 0.4 * (t["nocontrol"] - floor)
    assert t["throttle"] > floor + 0.7 * (t["nocontrol"] - floor)
    assert not any(m["collided"] for v in results.values() for m in v)
    assert all(m["background_delay"] > 0 for v in results.values() for m in v)


@pytest.mark.slow
def test_congested_same_seed_same_episode(make_env):
    env = make_env(get_baseline("heuristic").env_config(congested(cv_rate=0.5, v2x_loss=0.3)))
    pol = _policy("heuristic", env)
    assert rollout(env, 4, pol) == rollout(env, 4, pol)


@pytest.mark.slow
def test_congested_levels_lie_on_the_congested_branch():
    from sb3_corridor.evaluation.traffic_state import measure_scenarios

    light, heavy = measure_scenarios(["congested-light", "congested-heavy"], episodes=3)
    assert heavy["density"] > light["density"] + 10  # veh/km/lane
    assert heavy["speed"] < light["speed"] - 1.0  # m/s: denser is slower
    assert heavy["flow"] < light["flow"]  # past capacity, flow falls as density rises
    for row in (light, heavy):  # measured close to the configured density
        lo, hi = row["density_set"]
        assert lo - 8 <= row["density"] <= hi + 2


@pytest.mark.slow
def test_diagnose_traffic_rejects_an_unknown_scenario():
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.diagnose", "traffic", "--scenarios", "jammed"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2 and "unknown ['jammed']" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.slow
def test_congested_passes_the_pettingzoo_seed_test():
    from pettingzoo.test import parallel_seed_test

    from sb3_corridor.envs.corridor_env import CorridorParallelEnv

    # two simulations alive at once: libsumo allows one per process, so use traci here
    config = congested(cv_rate=0.67, v2x_loss=0.3, action_mode="lateral", backend="traci")
    parallel_seed_test(lambda: CorridorParallelEnv(config), num_cycles=60)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["residual-lateral", "hierarchical-residual"])
def test_a_zero_residual_is_the_rule_and_a_correction_changes_the_episode(make_env, mode):
    rule = get_baseline("heuristic").env_config(congested(cv_rate=0.67))
    env = make_env(rule)
    want = rollout(env, 5, _policy("heuristic", env))
    env.close()
    env = make_env(rule.replace(action_mode=mode))
    zero = np.zeros(env.action_space(env.possible_agents[0]).shape, np.float32)
    assert rollout(env, 5, lambda e, obs: dict.fromkeys(e.agents, zero)) == want
    space = env.action_space(env.possible_agents[0])
    braking = zero.copy()
    braking[-3] = space.low[-3]  # every CV brakes fully, whatever the rule says
    assert braking[-3] + env.config.scenario.cv_accel <= -4.0  # reachable from full throttle
    got = rollout(env, 5, lambda e, obs: dict.fromkeys(e.agents, braking))
    assert got["t_emv"] != want["t_emv"]


def test_heuristic_options_change_only_the_named_constants():
    from sb3_corridor.baselines.heuristic import CorridorHeuristic

    rule = CorridorHeuristic.with_options(reaction_distance=300, slow_distance=60)
    assert rule.rescue_lane.reaction_distance == 300 == rule.lane_based.reaction_distance
    assert rule.rescue_lane.slow_distance == 60
    assert rule.rescue_lane.resume_margin == RescueLanePolicy().resume_margin
    named = get_baseline("heuristic{reaction_distance: 300, slow_distance: 60}")
    assert named.name == "heuristic{reaction_distance: 300, slow_distance: 60}"
    assert named.env_config(congested()).action_mode == "lateral"
    with pytest.raises(ValueError, match="no option 'speed'"):
        CorridorHeuristic.with_options(speed=1)
    assert (
        CorridorHeuristic.with_options(reaction_distance="1e3").rescue_lane.reaction_distance == 1e3
    )
    with pytest.raises(ValueError, match="finite"):
        CorridorHeuristic.with_options(slow_distance=float("nan"))


def test_a_model_path_with_a_brace_is_not_read_as_options():
    from sb3_corridor.baselines import is_baseline
    from sb3_corridor.baselines.registry import split_options

    assert split_options("runs/{seed: 1}/model.zip") == ("runs/{seed: 1}/model.zip", {})
    assert not is_baseline("runs/{a}/model.zip") and is_baseline("heuristic{slow_distance: 0}")
