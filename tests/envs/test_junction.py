"""The ``congested-junction`` scenario: validation, the junction's draw, the observation
field, the informed rule's corridor for a right turn, the EMV's lane choice near the stop
line (pure, no SUMO) and real-SUMO episodes (``slow``): the stop line at the segment's
end, the red at the start, deterministic episodes, pre-emption turning the approach
green, and the informed rule faster where a right turn needs the rightmost lane."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.baselines import get_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import turn_boundary
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.sim.emv_driver import TURN_DISTANCE, GapSeekingDriver
from sb3_corridor.sim.scenario import draw_junction
from sb3_corridor.sim.signal import GREEN, RED
from tests.conftest import TraciRecorder, make_snapshot, rescue_lane_laterals, rollout


def junction(**kw) -> EnvConfig:
    return EnvConfig.from_kwargs(scenario="congested-junction", **kw)


# ------------------------------------------------------------------ config
def test_the_preset_is_congested_on_three_lanes_before_a_signal():
    cfg = junction().scenario
    assert cfg.lanes == 3 and cfg.traffic == "jam" and cfg.sublane and cfg.junction
    assert cfg.emv_turn is None and cfg.preempt_distance == 0
    assert not EnvConfig.from_kwargs(scenario="congested").scenario.junction


@pytest.mark.parametrize(
    "option, value, field",
    [
        ("signal_red", "-5-10", "signal_red"),
        ("emv_turn", "up", "emv_turn"),
        ("emv_red_speed", 0, "emv_red_speed"),
        ("preempt_distance", -1, "preempt_distance"),
        ("emv_count", 2, "emv_count"),
        ("incident_vehicles", 2, "incident_vehicles"),
    ],
)
def test_bad_junction_options_name_the_field(option, value, field):
    with pytest.raises(ConfigError, match=field):
        junction(**{option: value, "upstream_length": 500.0})


def test_pre_emption_needs_a_junction():
    with pytest.raises(ConfigError, match="preempt_distance"):
        EnvConfig.from_kwargs(scenario="congested", preempt_distance=100.0)
    with pytest.raises(ConfigError, match="preempt needs a junction"):
        get_baseline("preempt").env_config(EnvConfig.from_kwargs(scenario="congested"))
    assert get_baseline("preempt").env_config(junction()).scenario.preempt_distance > 0


# ------------------------------------------------------------------ the draw
def test_no_junction_draws_nothing_and_a_junction_draws_turn_and_red():
    rng = np.random.default_rng(0)
    assert draw_junction(EnvConfig.from_kwargs(scenario="congested").scenario, rng) is None
    assert rng.integers(1 << 30) == np.random.default_rng(0).integers(1 << 30)
    cfg = junction(signal_red="12-30").scenario
    draws = [draw_junction(cfg, np.random.default_rng(s)) for s in range(60)]
    assert {t for t, _ in draws} == {-1, 0, 1}
    assert all(12.0 <= r <= 30.0 for _, r in draws)
    right = junction(emv_turn="right").scenario
    assert {draw_junction(right, np.random.default_rng(s))[0] for s in range(10)} == {-1}


# ------------------------------------------------------------------ observation
def test_the_junction_field_round_trips_through_the_layout():
    for v2x in (False, True):
        for follower in (False, True):
            for jn in (False, True):
                lay = ObservationLayout(20, v2x=v2x, follower=follower, junction=jn)
                assert ObservationLayout.from_size(lay.size) == lay
                assert lay.junction_info.stop - lay.junction_info.start == 8 * jn


# ------------------------------------------------------------------ the informed rule
@pytest.mark.parametrize(
    "lanes, turn, boundary", [(3, -1, 1), (3, 0, 2), (3, 1, 2), (2, -1, 1), (4, -1, 1)]
)
def test_a_right_turn_moves_the_informed_corridor_beside_the_rightmost_lane(lanes, turn, boundary):
    assert turn_boundary(lanes, turn) == boundary


def _lateral(informed: bool, turn: int) -> np.ndarray:
    """Lateral commands of one CV per lane of the 3-lane junction road, EMV 40 m behind."""
    info = np.zeros(8, dtype=np.float32)
    info[turn + 1] = 1.0
    return rescue_lane_laterals(junction().scenario, informed, "junction_info", info)


def test_the_informed_rule_opens_the_corridor_into_the_lane_of_a_right_turn():
    np.testing.assert_array_equal(_lateral(False, -1), [-1, -1, 1])  # the German rule
    np.testing.assert_array_equal(_lateral(True, -1), [-1, 1, 1])  # between lanes 0 and 1
    np.testing.assert_array_equal(_lateral(True, 0), [-1, -1, 1])
    np.testing.assert_array_equal(_lateral(True, 1), [-1, -1, 1])


# ------------------------------------------------------------------ the EMV's lane
def test_near_the_stop_line_the_emv_keeps_to_the_lanes_of_its_turn():
    cfg = junction().scenario
    driver = GapSeekingDriver(cfg)
    driver.turn_lanes = [0]
    far = make_snapshot([200.0 - TURN_DISTANCE - 5.0], [0])
    near = make_snapshot([200.0 - TURN_DISTANCE + 5.0], [0])
    assert driver._on_route(far, 0).all()
    ok = driver._on_route(near, 0)
    assert ok.any() and (driver.candidates[ok] <= cfg.lane_width + 0.01).all()
    assert cfg.lane_width in driver.candidates[ok]  # the boundary: a rescue lane's centre
    assert (driver.candidates[~ok] > cfg.lane_width).all()


def test_emv_driver_does_not_turn_across_a_moving_vehicle_beside_it_on_its_turn_side():
    cfg = junction().scenario
    # the traced case (seed 2206408994): the EMV at the left part of lane 0, 5 m before the
    # stop line, turning right; a CV at lane 0's right edge beside it going straight
    to_line = 5.0
    x = cfg.road_length - to_line
    snap = make_snapshot([x, x - 0.3], [0, 0], lat=[1.63, -0.85], speed=[8.0, 9.7],
                         length=[6.5, 4.5], width=[cfg.emv_width, 1.8])  # fmt: skip
    driver, api = GapSeekingDriver(cfg), TraciRecorder()
    driver.turn_lanes, driver.turn = [0], -1
    stop = np.sqrt(2 * 4.5 * (to_line - 1.0))  # stops 1 m before the line
    assert driver.turn_guard(snap) == pytest.approx(stop)
    driver.step(api, "emv", snap)
    assert [c[2] for c in api.calls if c[0] == "setSpeed"][-1] <= stop
    driver.turn = 1  # a left turn does not cross a vehicle on its right
    assert driver.turn_guard(snap) == np.inf
    driver.turn = 0
    assert driver.turn_guard(snap) == np.inf
    driver.turn = -1
    snap.speed[1] = 0.0  # a vehicle that stands beside the stop line crosses nothing
    assert driver.turn_guard(snap) == np.inf
    # CVs the safety layer drives: only one beside the EMV and faster than it counts
    snap.is_cv[1], driver.cvs_hold = True, True
    snap.speed[1] = 9.7
    assert driver.turn_guard(snap) == pytest.approx(stop)
    snap.speed[1] = 7.0  # slower than the EMV: falling back
    assert driver.turn_guard(snap) == np.inf
    snap.is_cv[1] = False  # a human at that speed still may cross
    assert driver.turn_guard(snap) == pytest.approx(stop)
    snap.speed[1], snap.x[:] = 9.7, snap.x + 10.0  # past the stop line: too late to stop
    assert driver.turn_guard(snap) == np.inf


def test_the_cvs_hold_behind_the_emv_only_once_sumo_has_it_in_its_turn_lane():
    cfg = junction().scenario
    driver = GapSeekingDriver(cfg)
    driver.turn_lanes, driver.turn = [2], 1  # a left turn from lane 2
    # centred on the boundary of lanes 1 and 2: the driver's band counts it, SUMO has it in
    # lane 1 (held CVs behind it kept it from getting into lane 2: stuck at the line)
    snap = make_snapshot([195.0], [1], lat=[cfg.lane_width / 2])
    assert not driver.in_turn_lanes(snap)
    snap.lane[0] = 2
    assert driver.in_turn_lanes(snap)
    snap.x[0] = 200.0 - TURN_DISTANCE - 1.0  # too far from the line
    assert not driver.in_turn_lanes(snap)
    snap.x[0], driver.turn = 195.0, 0  # straight on: nothing to hold for
    assert not driver.in_turn_lanes(snap)


# ------------------------------------------------------------------ real SUMO
@pytest.mark.slow
def test_the_stop_line_is_the_segment_end_and_each_turn_has_its_lanes(make_env):
    from sb3_corridor.sim.network import SEGMENT_EDGE
    from sb3_corridor.sim.signal import turn_lanes

    env = make_env(junction())
    env.reset(seed=1)
    api = env.simulation.api
    cfg = env.config.scenario
    for i in range(cfg.lanes):
        end = api.lane.getShape(f"{SEGMENT_EDGE}_{i}")[-1][0]
        assert end == pytest.approx(cfg.road_length, abs=0.01)
    assert turn_lanes(api, cfg, -1) == [0]
    assert turn_lanes(api, cfg, 1) == [cfg.lanes - 1]
    assert turn_lanes(api, cfg, 0) == list(range(cfg.lanes))


def _signals(env, seed: int, policy=None) -> tuple[dict, list[tuple[float, int, float]]]:
    seen: list[tuple[float, int, float]] = []

    def record(env):
        snap = env.simulation.snapshot
        seen.append((snap.time, snap.signal, float(snap.x[0])))

    return rollout(env, seed, policy, record), seen


@pytest.mark.slow
def test_a_junction_episode_is_deterministic_and_starts_at_red(make_env):
    env = make_env(junction(signal_red="20-20", cv_rate=1.0))
    first, seen = _signals(env, 3)
    assert all(s == RED for t, s, _ in seen if t < 19.5)
    assert any(s == GREEN for t, s, _ in seen if 20.5 <= t <= 22.0)
    again, _ = _signals(env, 3)
    assert again == first
    # T_EMV: from the segment's start to the EMV's front crossing the stop line (its end)
    entered = next(t for t, _, x in seen if x >= 0.0)
    crossed = next(t for t, _, x in seen if x >= env.config.scenario.road_length)
    dt = env.config.scenario.step_length
    assert crossed - entered - dt <= first["t_emv"] <= crossed - entered + dt


@pytest.mark.slow
def test_pre_emption_gives_the_approach_green_before_the_red_ends(make_env):
    cfg = junction(signal_red="60-60", cv_rate=1.0)
    for name, green_early in (("heuristic", False), ("preempt", True)):
        rule = get_baseline(name)
        env = make_env(rule.env_config(cfg))

        def policy(env, obs, rule=rule):
            batch = np.stack([obs[a] for a in env.agents])
            acts = rule.act(batch, env.layout, env.config.scenario)
            return dict(zip(env.agents, acts, strict=True))

        _, seen = _signals(env, 4, policy)
        early = [s for t, s, x in seen if t < 55 and x < 200.0]
        assert (GREEN in early) is green_early
        env.close()


@pytest.mark.slow
def test_the_informed_rule_passes_where_a_right_turn_needs_the_rightmost_lane():
    from sb3_corridor.evaluation.runner import evaluate_policies

    cfg = junction(emv_turn="right", cv_rate=1.0)
    rule, informed = evaluate_policies(["heuristic", "informed"], cfg, [1, 2, 3], n_jobs=1,
                                       progress=False)  # fmt: skip
    assert informed["t_emv"]["mean"] < rule["t_emv"]["mean"] - 5.0


def test_headroom_has_a_row_per_turn_and_the_pre_emption_column(monkeypatch):
    from sb3_corridor.experiments import headroom as module
    from sb3_corridor.experiments.headroom import headroom, render

    def row(policy, times, turns=(-1, 0, 1)):
        eps = [{"seed": s, "t_emv": t, "emv_turn": k}
               for s, (t, k) in enumerate(zip(times, turns, strict=True))]  # fmt: skip
        return {"policy": policy, "t_emv": {"mean": float(np.mean(times))}, "per_episode": eps}

    col = {"section": "congested-junction", "label": "100% CV", "rows": [
        row("nocontrol", [40.0, 40.0, 40.0]), row("empty", [20.0, 20.0, 20.0]),
        row("heuristic", [36.0, 21.0, 22.0]), row("informed", [26.0, 21.0, 22.0]),
        row("preempt", [30.0, 20.0, 21.0])]}  # fmt: skip
    room = headroom(col)  # a point is 0.2 s here
    assert room["by_turn"][-1]["over_rule"]["points"] == pytest.approx(10 / 0.2)
    assert room["by_turn"][0]["over_rule"]["points"] == pytest.approx(0.0)
    assert room["all"]["preempt"]["points"] == pytest.approx(8 / 3 / 0.2)
    prov = {"command": "x", "machine": "m", "commit": "c", "dirty": False, "date": "d"}
    monkeypatch.setattr(module, "column_table", lambda col: [])  # the policies' table
    text = render([{**col, "policy_labels": {}}], prov, 3, 1)
    assert "EMV turns right" in text and "pre-emption over the rule" in text


@pytest.mark.slow
def test_the_emv_waits_at_the_stop_line_for_a_cv_going_straight_beside_its_turn(monkeypatch):
    """The two episodes (100 per cell, issue 42) where the EMV turned right from the left
    part of lane 0 across a CV going straight at its right edge: the informed rule at 67 %
    CV, ``preempt`` at 33 %. SUMO does not see the crossing (both links leave lane 0)."""
    from sb3_corridor.evaluation.runner import evaluate_policies

    cases = (("informed", {"cv_rate": 0.67}, 2206408994),
             ("preempt", {"cv_rate": 0.33, "preempt_distance": 150.0}, 3577416257))  # fmt: skip

    def run():
        out = []
        for policy, kw, seed in cases:
            (r,) = evaluate_policies([policy], junction(**kw), [seed], n_jobs=1, progress=False)
            out.append([(c["collider"]["kind"], c["victim"]["kind"], c["type"])
                        for c in r["per_episode"][0].get("collisions", [])])  # fmt: skip
        return out

    from sb3_corridor.sim import safety, simulation

    assert run() == [[], []]
    # the CVs' layer as it was when the collisions were found (on positions alone, no
    # holding behind the EMV): the EMV's guard alone keeps them apart, without it they hit
    monkeypatch.setattr(simulation, "speed_caps", lambda *a: safety.speed_caps(*a[:10]))
    monkeypatch.setattr(simulation, "turn_holds", lambda *a: np.full(len(a[5]), np.inf))
    assert run() == [[], []]
    monkeypatch.setattr(GapSeekingDriver, "turn_guard", lambda self, snap, row=0: np.inf)
    assert run() == [[("emv", "cv", "junction")]] * 2
