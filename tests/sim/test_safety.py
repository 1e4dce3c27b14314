"""``sim.safety``: the CVs' safety layer on hand-made geometry (no SUMO): a CV may not be
commanded faster than it can stop behind a vehicle ahead whose body overlaps its own by
less than a sublane, nor move sideways closer than ``min_gap_lat`` to a vehicle beside it.
The slow tier replays the episode that showed the need (``tests/envs/test_incident.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.sim.safety import LATERAL_MARGIN, krauss, lateral_room, speed_caps, turn_holds


def road(x, y, speed=None, length=5.0, width=1.8):
    """Arrays of vehicles at fronts ``x`` and lateral centres ``y`` (from the road's right
    edge; 3.5 m lanes), all present: the layer reads bodies, not lane indices."""
    n = len(x)
    return dict(x=np.asarray(x, float), y=np.asarray(y, float),
                speed=np.asarray(speed if speed is not None else [0.0] * n, float),
                length=np.full(n, length), width=np.full(n, width),
                present=np.ones(n, dtype=bool))  # fmt: skip


def caps(v, rows=(0,), decel=4.5, dt=0.5, min_gap=2.5):
    return speed_caps(v["x"], v["y"], v["speed"], v["length"], v["width"], v["present"],
                      np.asarray(rows), decel, dt, min_gap)  # fmt: skip


def test_a_vehicle_overlapping_by_a_tenth_of_a_metre_ahead_caps_the_cv():
    # the traced case: CV at the right edge of a 3.5 m lane, a human at the left edge
    v = road([100.0, 112.0], [4.40, 6.10], speed=[11.0, 2.0])
    (cap,) = caps(v)
    g = 112.0 - 5.0 - 100.0 - 2.5
    assert cap == pytest.approx(-2.25 + np.sqrt(2.25**2 + 2.0**2 + 2 * 4.5 * g))
    # bodies that do not touch but are closer than the margin count too (a move under way)
    close = road([100.0, 112.0], [4.40, 4.40 + 1.8 + LATERAL_MARGIN - 0.05], speed=[11.0, 2.0])
    assert caps(close)[0] == pytest.approx(cap)
    # stopping from the cap at 4.5 m/s^2 (one step's reaction) ends behind the human
    assert cap * 0.5 + cap**2 / (2 * 4.5) <= g + 2.0**2 / (2 * 4.5) + 1e-9


def test_a_vehicle_ahead_in_the_cvs_lane_that_does_not_overlap_it_does_not_cap_it():
    # a human at the far edge of the CV's lane, bodies 0.2 m apart: the CV may pass (a
    # lane rule held CVs behind such humans and jammed the junction, sim.safety)
    v = road([100.0, 112.0], [4.40, 4.40 + 1.8 + LATERAL_MARGIN + 0.1])
    assert caps(v)[0] == np.inf


def test_a_vehicle_that_overlapped_the_cvs_path_in_the_window_still_caps_it():
    # the traced case (seed 49018332): a human leaving the CV's path, 0.3 m clear of it
    # now, its centre 0.25 m further right 1 s ago; it may abort and come back
    v = road([92.7, 112.5], [4.40, 6.50], speed=[9.0, 4.7])
    assert caps(v)[0] == np.inf  # on positions alone the CV may speed past
    lo, hi = np.array([4.40, 6.25]), np.array([4.40, 6.50])
    (cap,) = speed_caps(v["x"], v["y"], v["speed"], v["length"], v["width"], v["present"],
                        np.array([0]), 4.5, 0.5, 2.5, lo, hi)  # fmt: skip
    g = 112.5 - 5.0 - 92.7 - 2.5
    assert cap == pytest.approx(-2.25 + np.sqrt(2.25**2 + 4.7**2 + 2 * 4.5 * g))
    # a band that never came within the margin of the CV's body does not count
    far = np.array([4.40, 6.50 - 0.1])
    (free,) = speed_caps(v["x"], v["y"], v["speed"], v["length"], v["width"], v["present"],
                         np.array([0]), 4.5, 0.5, 2.5, far, hi)  # fmt: skip
    assert free == np.inf


def test_what_does_not_overlap_or_is_behind_does_not_cap():
    beside = road([100.0, 112.0], [4.40, 4.40 + 1.8 + LATERAL_MARGIN + 0.01])
    behind = road([100.0, 90.0], [4.40, 4.40])
    gone = road([100.0, 112.0], [4.40, 4.40])
    gone["present"][1] = False
    for v in (beside, behind, gone):
        assert caps(v)[0] == np.inf
    assert len(caps(beside, rows=())) == 0


def test_the_nearest_overlapping_vehicle_sets_the_cap_and_a_stopped_one_right_ahead_stops_it():
    v = road([100.0, 130.0, 110.0], [4.4, 4.4, 5.0], speed=[10.0, 0.0, 0.0])
    near = road([100.0, 110.0], [4.4, 5.0])
    assert caps(v)[0] == pytest.approx(caps(near)[0])
    touching = road([100.0, 107.0], [4.4, 4.4])  # 2 m gap < min_gap
    assert caps(touching)[0] == pytest.approx(0.0)
    # each CV row gets its own cap; a CV does not cap itself
    both = caps(road([100.0, 112.0], [4.4, 4.4]), rows=(0, 1))
    assert both[0] < np.inf and both[1] == np.inf


def room(v, row=0, direction=1.0, gap=0.3):
    return lateral_room(v["x"], v["y"], v["length"], v["width"], v["present"], row,
                        direction, gap)  # fmt: skip


def test_a_lateral_move_stops_min_gap_lat_short_of_a_vehicle_beside():
    v = road([100.0, 101.0], [4.0, 6.5])  # bodies 0.7 m apart, the other on the left
    assert room(v) == pytest.approx(0.7 - 0.3)
    assert room(v, direction=-1.0) == np.inf  # nothing on the right
    assert room(v, gap=0.9) == 0.0  # already too close: stays, is not pushed
    ahead = road([100.0, 108.0], [4.0, 6.5])  # 3 m ahead of the CV's front: not beside
    assert room(ahead) == np.inf
    behind = road([100.0, 94.5], [4.0, 6.5])  # its front 0.5 m behind the CV's rear
    assert room(behind) == pytest.approx(0.4)


def holds(v, emv_x, turn=-1, emv_speed=8.0, line=200.0):
    """``turn_holds`` for the CVs of ``v`` (rows 1..) behind an EMV (row 0, 6.5 m long)
    at the left part of lane 0 (y 3.38), ``emv_x`` its front."""
    x = np.concatenate([[emv_x], v["x"]])
    y = np.concatenate([[3.38], v["y"]])
    speed = np.concatenate([[emv_speed], v["speed"]])
    length = np.concatenate([[6.5], v["length"]])
    present = np.ones(len(x), dtype=bool)
    rows = np.arange(1, len(x))
    return turn_holds(x, y, speed, length, present, rows, 0, turn, line, 4.5, 0.5, 2.5, 60.0)


def test_a_cv_behind_an_emv_that_turns_towards_it_does_not_come_up_beside_it():
    # CVs at lane 0's right edge (y 0.9) 5 m behind the EMV's rear, beside it, ahead of
    # it; one at the left of the EMV (y 5.3)
    v = road([183.5 - 5.0, 190.0, 199.0, 180.0], [0.9, 0.9, 0.9, 5.3], speed=[9.7] * 4)
    cap = holds(v, emv_x=190.0)
    g = 190.0 - 6.5 - 178.5 - 2.5
    assert cap[0] == pytest.approx(krauss(8.0, g, 4.5, 0.5))
    assert cap[0] == pytest.approx(-2.25 + np.sqrt(2.25**2 + 8.0**2 + 2 * 4.5 * g))
    # beside or ahead: the EMV's to wait for (sim.emv_driver); on the other side: free
    assert list(cap[1:]) == [np.inf] * 3
    assert holds(v, emv_x=190.0, turn=1)[3] < np.inf  # a left turn holds the left one
    for kw in ({"emv_x": 190.0, "turn": 0}, {"emv_x": 130.0}, {"emv_x": 201.0}):
        assert (holds(v, **kw) == np.inf).all()  # straight on, far from the line, past it
