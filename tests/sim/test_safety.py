"""``sim.safety``: the CVs' safety layer on hand-made geometry (no SUMO): a CV may not be
commanded faster than it can stop behind a vehicle ahead whose body overlaps its own by
less than a sublane, nor move sideways closer than ``min_gap_lat`` to a vehicle beside it.
The slow tier replays the episode that showed the need (``tests/envs/test_incident.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.sim.safety import LATERAL_MARGIN, lateral_room, speed_caps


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
