"""``sim.collisions``: the record of a SUMO collision (kinds, lanes, lateral offsets,
lane-change reasons) and its classes, on a stand-in for TraCI (no SUMO); the evaluate
CLI's line of who hit whom."""

from __future__ import annotations

from types import SimpleNamespace

from sb3_corridor.evaluation.cli import format_collisions
from sb3_corridor.sim.collisions import (
    base_rate_note,
    cause,
    collision_rates,
    collision_record,
    format_collision_rate,
    lane_change_reasons,
    pattern,
    summarize_collisions,
    vehicle_kind,
)

STATE = {  # vehicle id -> (lane, lateral offset, lane-change state)
    "v18": (1, 0.85, 34),  # speed gain, left
    "v44": (1, -0.85, 0),
    "v2": (0, 0.0, 8),  # strategic
}


class FakeVehicle:
    def getLaneIndex(self, vid):
        return STATE[vid][0]

    def getLateralLanePosition(self, vid):
        return STATE[vid][1]

    def getLaneChangeState(self, vid, direction):
        return (STATE[vid][2], 0)


API = SimpleNamespace(vehicle=FakeVehicle())


def collision(collider, victim, ctype="hv@x", vtype="cv@y"):
    return SimpleNamespace(collider=collider, victim=victim, colliderType=ctype,
                           victimType=vtype, colliderSpeed=2.31, victimSpeed=0.0,
                           type="side")  # fmt: skip


def test_kinds_read_through_sumos_per_vehicle_type_copies():
    assert [vehicle_kind(t) for t in ("hv@v18", "cv", "emv", "blocker@x0", "DEFAULT")] == [
        "hv", "cv", "emv", "blocker", "other"]  # fmt: skip


def test_lane_change_reasons_are_the_bits_set():
    assert lane_change_reasons(34) == ["left", "speed gain"]
    assert lane_change_reasons(8 | 4) == ["right", "strategic"]
    assert lane_change_reasons(0) == []


def test_a_record_has_both_vehicles_state_at_that_step():
    rec = collision_record(API, collision("v18", "v44"), 26.5)
    assert rec["t"] == 26.5 and rec["type"] == "side"
    assert rec["collider"] == {"id": "v18", "kind": "hv", "speed": 2.31, "lane": 1,
                               "lateral": 0.85, "reasons": ["left", "speed gain"]}  # fmt: skip
    assert rec["cause"] == "other"  # a human drove into a CV
    assert rec["victim"]["kind"] == "cv" and rec["victim"]["lateral"] == -0.85
    assert pattern(rec) == "hv -> cv, same lane"
    other = collision_record(API, collision("v2", "v44", "cv@v2", "hv@v44"), 3.0)
    assert pattern(other) == "cv -> hv, adjacent lanes"


def test_the_summary_counts_patterns_over_episodes_most_frequent_first():
    same = collision_record(API, collision("v18", "v44"), 1.0)
    adjacent = collision_record(API, collision("v2", "v44", "cv", "hv"), 2.0)
    episodes = [{"collisions": [same, adjacent]}, {"collisions": [same]}, {}]
    assert summarize_collisions(episodes) == {"hv -> cv, same lane": 2,
                                              "cv -> hv, adjacent lanes": 1}  # fmt: skip
    results = [{"policy": "heuristic", "per_episode": episodes},
               {"policy": "nocontrol", "per_episode": [{}]}]  # fmt: skip
    assert format_collisions(results) == (
        "- heuristic: hv -> cv, same lane 2, cv -> hv, adjacent lanes 1"
    )


def _record(collider="cv@a", victim="hv@b", moved=(0.0, 0.0)):
    """v44 (right edge of lane 1) drives into v18 (left edge of lane 1); each side moved
    ``moved`` metres sideways (> 0 left) before it."""
    context = {"collider": {"moved_lat": moved[0]}, "victim": {"moved_lat": moved[1]},
               "lateral_gap": -0.1}  # fmt: skip
    return collision_record(API, collision("v44", "v18", collider, victim), 5.0, context)


def test_the_collider_made_the_collision_unless_the_victim_cut_in():
    assert _record()["cause"] == "cv"  # a CV drove into a human who stayed put
    assert _record(moved=(0.0, -0.9))["cause"] == "other"  # the human cut in (rightwards)
    assert _record(moved=(0.0, 0.9))["cause"] == "cv"  # the human moved away: not a cut-in
    assert _record(moved=(0.5, -0.9))["cause"] == "cv"  # both moved: the collider's
    # a CV that cut in in front of a human is the CV's, a human into a human nobody's
    assert _record("hv@a", "cv@b", moved=(0.0, -0.9))["cause"] == "cv"
    assert _record("hv@a", "hv@b")["cause"] == "other"
    rec = _record()
    assert rec["lateral_gap"] == -0.1 and rec["collider"]["moved_lat"] == 0.0


def test_rates_by_cause_and_the_table_cell():
    cv, other = _record(), _record(moved=(0.0, -0.9))
    old = {k: v for k, v in cv.items() if k != "cause"}  # stored before causes were kept
    episodes = [{"collisions": [cv, other]}, {"collisions": [other]}, {"collisions": [old]}, {}]
    assert cause(old) == "cv"
    assert collision_rates(episodes) == {"cv": 0.5, "other": 0.5}
    summary = {"policy": "heuristic", "collision_rate": 0.75, "collision_cause": {"cv": 0.5}}
    assert format_collision_rate(summary) == "75.0 % (CV 50.0 %)"
    assert format_collision_rate({"collision_rate": 0.02}, 0) == "2 %"  # an old summary
    assert base_rate_note([summary]) == ""
    note = base_rate_note([summary, {"policy": "nocontrol", "collision_rate": 0.01}])
    assert "nocontrol's 1.0 % is the simulator's base rate" in note
