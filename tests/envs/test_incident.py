"""The ``congested-incident`` scenario: validation, the incident's draw and placement, the
observation field, the informed rule's corridor (pure, no SUMO) and real-SUMO episodes
(``slow``): deterministic, stopped vehicles that stay stopped, the same incident under
every policy of a seed, and the informed rule faster where the rule's corridor is closed."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.baselines import get_baseline
from sb3_corridor.envs._kernels import step_statistics
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import corridor_boundary
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.experiments.headroom import headroom
from sb3_corridor.sim.config import INCIDENT_GAP, INCIDENT_VEHICLE_LENGTH, ConfigError
from sb3_corridor.sim.scenario import draw_incident, place_incident, sample_episode
from tests.conftest import make_snapshot, rescue_lane_laterals, rollout


def incident(**kw) -> EnvConfig:
    return EnvConfig.from_kwargs(scenario="congested-incident", **kw)


# ------------------------------------------------------------------ config
def test_the_preset_is_congested_on_three_lanes_with_two_stopped_vehicles():
    cfg = incident().scenario
    assert cfg.lanes == 3 and cfg.traffic == "jam" and cfg.sublane
    assert cfg.incident_vehicles == 2 and cfg.incident_lane is None
    assert EnvConfig.from_kwargs(scenario="congested").scenario.incident_vehicles == 0


@pytest.mark.parametrize(
    "option, value, field",
    [
        ("incident_vehicles", 9, "incident_vehicles"),
        ("incident_vehicles", -1, "incident_vehicles"),
        ("incident_lane", 3, "incident_lane"),
        ("incident_lane", "left", "incident_lane"),
        ("incident_lane", [], "incident_lane"),
        ("incident_lane", [0, 3], "incident_lane"),
        ("incident_lane", [True], "incident_lane"),
        ("incident_position", "300-320", "incident_position"),
        ("incident_position", "2-50", "incident_position"),  # the vehicles would start behind
        ("incident_position", "abc", "incident_position"),
        ("hv_speed_gain", -1, "hv_speed_gain"),
        ("hv_speed_gain", "off", "hv_speed_gain"),
        ("variant_fields", "hidden", "variant_fields must be one of shown, shuffled"),
    ],
)
def test_bad_incident_options_name_the_field(option, value, field):
    with pytest.raises(ConfigError, match=field):
        incident(**{option: value})


# ------------------------------------------------------------------ draw and placement
def test_no_incident_draws_nothing():
    cfg = EnvConfig.from_kwargs(scenario="congested").scenario
    rng = np.random.default_rng(0)
    assert draw_incident(cfg, rng) is None
    assert rng.integers(1 << 30) == np.random.default_rng(0).integers(1 << 30)


def test_a_list_of_lanes_draws_the_closed_lane_among_them_only():
    """incident_lane [2, 0]: the episodes close lane 0 or lane 2, both, never the middle
    (the cases where the informed corridor's side differs)."""
    cfg = incident(incident_lane=[2, 0, 2]).scenario
    assert cfg.incident_lane == (0, 2)
    lanes = {draw_incident(cfg, np.random.default_rng(seed))[0] for seed in range(40)}
    assert lanes == {0, 2}
    assert EnvConfig.from_kwargs(**incident(incident_lane=[0, 2]).to_dict()) == incident(
        incident_lane=(0, 2)
    )  # the run's saved config reads back


def test_the_incident_is_placed_nose_to_tail_and_overlapping_vehicles_leave():
    cfg = incident(incident_lane=1, incident_position="150-150").scenario
    lane, fronts = draw_incident(cfg, np.random.default_rng(0))
    assert lane == 1
    np.testing.assert_allclose(fronts, [150.0, 150.0 - INCIDENT_VEHICLE_LENGTH - INCIDENT_GAP])
    spec = sample_episode(cfg, np.random.default_rng(3))
    placed = place_incident(spec, cfg, (lane, fronts))
    assert placed.incident_lane == 1 and placed.n_vehicles < spec.n_vehicles
    same_lane = placed.lane == 1
    rear = placed.front - placed.length
    tail = fronts[-1] - INCIDENT_VEHICLE_LENGTH - cfg.min_gap
    clear = (placed.front <= tail) | (rear >= fronts[0] + cfg.min_gap)
    assert clear[same_lane].all()
    # the other lanes keep every vehicle, with its CV flag
    assert (placed.lane != 1).sum() == (spec.lane != 1).sum()
    assert placed.is_cv.shape == placed.front.shape
    assert place_incident(spec, cfg, None) is spec


def test_the_incident_field_round_trips_through_the_layout():
    for v2x in (False, True):
        for inc in (False, True):
            lay = ObservationLayout(20, v2x=v2x, incident=inc)
            assert ObservationLayout.from_size(lay.size) == lay
            assert lay.incident_info.stop - lay.incident_info.start == 2 * inc


def test_stopped_vehicles_are_neither_traffic_delay_nor_corridor_blockers():
    # EMV at 0 in lane 0; a stopped vehicle 20 m ahead in its path; a queued car at 2 m/s
    snap = make_snapshot([0.0, 20.0, 40.0], [0, 0, 0], speed=[10.0, 0.0, 2.0])
    args = lambda free: (snap.x, snap.length, snap.lane, snap.present, snap.speed,  # noqa: E731
                         snap.accel, np.zeros(0, dtype=np.int64), 200.0, 50.0,
                         np.asarray(free, dtype=float), snap.y, snap.width, True)  # fmt: skip
    n_block, _, _, _, lag = step_statistics(*args([12.0, 13.89, 13.89]))
    assert n_block == 2 and lag == pytest.approx(1.0 + (1 - 2.0 / 13.89))
    n_block, _, _, _, lag = step_statistics(*args([12.0, 0.0, 13.89]))  # row 1 stopped
    assert n_block == 1 and lag == pytest.approx(1 - 2.0 / 13.89)


@pytest.mark.parametrize(
    ("scenario", "margin"), [("congested", 0.0), ("congested", 0.3), ("paper", 0.0)]
)
def test_the_reward_counts_stopped_vehicles_in_the_emv_s_path_as_blockers(scenario, margin):
    from sb3_corridor.envs.reward import RewardConstants, reward_terms
    from sb3_corridor.envs.reward import step_statistics as statistics

    cfg = EnvConfig.from_kwargs(scenario=scenario, incident_vehicles=2).scenario
    # EMV at 0 in lane 0; stopped vehicles 20 m and 30 m ahead in its path (then in the
    # next lane: clear), one beside it
    consts = RewardConstants.from_any({"corridor_capacity": 4, "corridor_margin": margin})
    for lanes, clearance in (([0, 0, 0, 1], 0.5), ([0, 1, 1, 1], 1.0)):
        snap = make_snapshot([0.0, 20.0, 30.0, 25.0], lanes, speed=[10.0, 0.0, 0.0, 0.0])
        snap.free_speed[1:] = 0.0
        stats = statistics(snap, cfg, np.zeros(0, dtype=np.int64), 50.0)
        assert stats.n_block == 0  # the metrics' count leaves them out (no CV clears them)
        terms = reward_terms(snap, cfg, consts, stats)
        assert terms["corridor_clearance"] == pytest.approx(clearance)


# ------------------------------------------------------------------ the informed rule
@pytest.mark.parametrize(
    "lanes, blocked, boundary",
    [(3, None, 2), (3, 0, 2), (3, 1, 2), (3, 2, 1), (2, 0, 1), (2, 1, 1), (4, 3, 2), (4, 2, 1)],
)
def test_the_informed_corridor_avoids_a_closed_lane_where_it_can(lanes, blocked, boundary):
    assert corridor_boundary(lanes, blocked) == boundary


def _lateral(informed: bool, blocked_lane: int) -> np.ndarray:
    """Lateral commands of one CV per lane of a 3-lane incident road, EMV 40 m behind."""
    cfg = incident().scenario
    return rescue_lane_laterals(cfg, informed, "incident_info", [blocked_lane / cfg.lanes, 0.75])


def test_the_informed_rule_moves_the_corridor_only_off_a_closed_leftmost_lane():
    np.testing.assert_array_equal(_lateral(False, 2), [-1, -1, 1])  # the German rule
    np.testing.assert_array_equal(_lateral(True, 2), [-1, 1, 1])  # between lanes 0 and 1
    np.testing.assert_array_equal(_lateral(True, 0), [-1, -1, 1])
    np.testing.assert_array_equal(_lateral(True, 1), [-1, -1, 1])


def test_headroom_is_points_of_the_avoidable_delay_paired_per_lane():
    def row(policy, times, lanes=(0, 2, 2)):
        eps = [{"seed": s, "t_emv": t, "incident_lane": ln}
               for s, (t, ln) in enumerate(zip(times, lanes, strict=True))]  # fmt: skip
        return {"policy": policy, "t_emv": {"mean": float(np.mean(times))}, "per_episode": eps}

    col = {
        "rows": [
            row("nocontrol", [40.0, 40.0, 40.0]),
            row("empty", [20.0, 20.0, 20.0]),
            row("heuristic", [30.0, 36.0, 34.0]),
            row("informed", [30.0, 22.0, 24.0]),
        ]
    }
    room = headroom(col)  # a point is 0.2 s here
    assert room["all"]["over_rule"]["points"] == pytest.approx((0 + 14 + 10) / 3 / 0.2)
    assert room["by_lane"][0]["over_rule"]["points"] == pytest.approx(0.0)
    assert room["by_lane"][2]["over_rule"]["points"] == pytest.approx(12 / 0.2)
    assert room["by_lane"][2]["to_floor"]["points"] == pytest.approx(3 / 0.2)
    lo, hi = room["all"]["over_rule"]["ci95"]
    assert lo < room["all"]["over_rule"]["points"] < hi


def test_informed_is_a_registered_baseline():
    base = get_baseline("informed")
    assert base.env_config(incident()).action_mode == "lateral"


# ------------------------------------------------------------------ real SUMO
@pytest.mark.slow
def test_an_incident_episode_is_deterministic_and_its_vehicles_stay_stopped(make_env):
    cfg = incident(incident_lane=2, cv_rate=1.0)
    rule = get_baseline("informed")
    env = make_env(rule.env_config(cfg))
    seen = []

    def policy(env, obs):
        snap = env.simulation.snapshot
        seen.append((snap.x[snap.obstacle].copy(), snap.speed[snap.obstacle].copy()))
        batch = np.stack([obs[a] for a in env.agents])
        acts = rule.act(batch, env.layout, env.config.scenario)
        return dict(zip(env.agents, acts, strict=True))

    first = rollout(env, 11, policy)
    spec = env.episode_spec
    assert spec.incident_lane == 2 and len(spec.incident_front) == 2
    x0 = seen[0][0]
    for x, v in seen:
        np.testing.assert_allclose(x, x0, atol=0.05)
        np.testing.assert_allclose(v, 0.0, atol=1e-6)
    assert rollout(env, 11, policy) == first


@pytest.mark.slow
def test_the_incident_is_the_same_under_every_policy_of_a_seed(make_env):
    places = []
    for name in ("nocontrol", "empty", "heuristic"):
        env = make_env(get_baseline(name).env_config(incident()))
        env.reset(seed=5)
        places.append((env.episode_spec.incident_lane, env.episode_spec.incident_front.copy()))
        env.close()
    for lane, fronts in places[1:]:
        assert lane == places[0][0]
        np.testing.assert_allclose(fronts, places[0][1])


@pytest.mark.slow
def test_shuffled_variant_fields_show_another_draw_and_leave_the_episode(make_env):
    """``variant_fields: shuffled`` (issue 40's control): the incident field's lane is an
    independent draw (equal to the episode's in some episodes, not in others), the episode
    itself (the incident, the traffic) is the one ``shown`` gives."""
    shown = make_env(incident(incident_lane=[0, 2]))
    shuffled = make_env(incident(incident_lane=[0, 2], variant_fields="shuffled"))
    agree = []
    for seed in range(10):
        obs_a, _ = shown.reset(seed=seed)
        obs_b, _ = shuffled.reset(seed=seed)
        a, b = shown.episode_spec, shuffled.episode_spec
        assert a.incident_lane == b.incident_lane
        np.testing.assert_allclose(a.incident_front, b.incident_front)
        field = shown.layout.incident_info
        k = next(i for i, name in enumerate(shown.possible_agents) if obs_a[name][0] > 0.5)
        agent = shown.possible_agents[k]
        lanes = shown.config.scenario.lanes
        assert obs_a[agent][field][0] * lanes == pytest.approx(a.incident_lane)
        np.testing.assert_allclose(obs_a[agent][: field.start], obs_b[agent][: field.start])
        shown_lane = round(float(obs_b[agent][field][0]) * lanes)
        assert shown_lane in (0, 2)
        agree.append(shown_lane == a.incident_lane)
    assert 0 < sum(agree) < len(agree)


@pytest.mark.slow
def test_the_informed_rule_passes_where_the_rules_corridor_runs_into_the_incident():
    from sb3_corridor.evaluation.runner import evaluate_policies

    cfg = incident(incident_lane=2, cv_rate=1.0)
    rule, informed = evaluate_policies(["heuristic", "informed"], cfg, [1, 2, 3], n_jobs=1,
                                       progress=False)  # fmt: skip
    assert informed["t_emv"]["mean"] < rule["t_emv"]["mean"] - 5.0


@pytest.mark.slow
@pytest.mark.parametrize("option", [{"hv_min_gap_lat": 0.6}, {"hv_speed_gain": 0.0}])
def test_either_fix_removes_the_phantom_collisions_of_a_rule_episode(option):
    """An episode (middle lane closed, 33 % CV) where, with every vehicle's minGapLat at
    0.3 m, a rule CV and a human at opposite edges of one lane run into each other both
    ways, 0.1 m overlapping; the humans keeping SUMO's default 0.6 m (the congested
    presets' since issue 42), or making no speed-gain moves, removes it."""
    from sb3_corridor.evaluation.runner import evaluate_policies
    from sb3_corridor.sim.collisions import summarize_collisions

    found = []
    for kw in ({}, option):
        cfg = incident(incident_lane=1, cv_rate=0.33,
                       **{"hv_min_gap_lat": 0.3, "cv_safety": False, **kw})  # fmt: skip
        (rule,) = evaluate_policies(["heuristic"], cfg, [3549136632], n_jobs=1, progress=False)
        found.append(summarize_collisions(rule["per_episode"]))
    assert found == [{"cv -> hv, same lane": 2, "hv -> cv, same lane": 2}, {}]


@pytest.mark.slow  # SUMO's vehicle types
def test_the_human_drivers_keep_their_own_lateral_gap_and_the_cvs_theirs():
    from sb3_corridor.sim.simulation import CorridorSimulation

    cfg = incident(hv_min_gap_lat=0.6, min_gap_lat=0.3).scenario
    sim = CorridorSimulation(cfg)
    try:
        sim.reset(sample_episode(cfg, np.random.default_rng(3)), seed=3)
        vt = sim.api.vehicletype
        assert vt.getMinGapLat("hv") == pytest.approx(0.6)
        assert vt.getMinGapLat("cv") == pytest.approx(0.3)
        assert vt.getMinGapLat("emv") == pytest.approx(0.3)
    finally:
        sim.close()


@pytest.mark.slow
def test_a_humans_aborted_lane_change_is_recorded_as_not_the_cvs_and_the_layer_foresees_it():
    """The episode (right lane closed, 33 % CV, humans at 0.6 m) where a rule CV at the
    right edge of its lane sped up to 11 m/s the moment the human ahead of it, at the left
    edge, moved out of its path, and the human aborted the lane change back in front of it
    5 m ahead (0.1 m of overlap, which SL2015 does not see). Without the safety layer the
    record says who moved (the human, 0.9 m towards the CV in the 1.5 s before: "other");
    with it the human's band over that window still caps the CV, and nothing collides."""
    from sb3_corridor.evaluation.runner import evaluate_policies

    found = {}
    for safe in (False, True):
        cfg = incident(cv_rate=0.33, hv_min_gap_lat=0.6, cv_safety=safe)
        (rule,) = evaluate_policies(["heuristic"], cfg, [49018332], n_jobs=1, progress=False)
        found[safe] = rule["per_episode"][0].get("collisions", [])
    (rec,) = found[False]
    assert (rec["collider"]["kind"], rec["victim"]["kind"]) == ("cv", "hv")
    assert rec["victim"]["moved_lat"] < -0.5 and rec["lateral_gap"] < 0
    assert rec["collider"]["command"]["kind"] == "lateral" and rec["cause"] == "other"
    assert found[True] == []


@pytest.mark.slow
def test_the_emv_does_not_carry_a_lateral_move_on_into_a_stopped_vehicle():
    """Two episodes (middle lane closed, 33 % CV) where SUMO carried the EMV's last lateral
    move on past the target its driver had reached, into the incident's stopped vehicle;
    the driver now sends the reached target too."""
    from sb3_corridor.evaluation.runner import evaluate_policies

    cfg = incident(cv_rate=0.33, hv_min_gap_lat=0.6)
    (rule,) = evaluate_policies(["heuristic"], cfg, [715150840, 2162122506], n_jobs=1,
                                progress=False)  # fmt: skip
    assert [ep.get("incident_lane") for ep in rule["per_episode"]] == [1, 1]
    assert rule["collision_rate"] == 0.0 and rule["unfinished"] == 0
