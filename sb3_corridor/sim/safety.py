"""The CVs' safety layer: no speed or lateral command may drive a CV into another vehicle.

SUMO keeps a commanded vehicle safe behind the leader its car-following model sees, and
checks a TraCI lane change against the target lane (``sim.simulation``). In the sublane
model (SL2015) that is not enough: a vehicle is a leader only if it occupies one of the
ego's sublanes (``lateral_resolution`` wide), so two cars at opposite edges of one lane
whose bodies overlap by less than a sublane do not see each other, and a CV commanded to
speed up drives through a human ahead of it (``reports/findings.md``, "Phantom
collisions": a CV at 6.8 m/s into a human at the other edge of its lane, 0.1 m of
overlap). SUMO exposes no switch for that check, so the executor does it on the
snapshot's geometry before it passes the command on:

* :func:`speed_caps`: the fastest speed each CV may be commanded this step so that it can
  still stop behind every vehicle ahead whose body overlaps its own laterally (Krauss's
  safe speed with the CV's own deceleration and a reaction time of one step). Not every
  vehicle ahead in the CV's lane: a human at the far edge of a lane, often straddling its
  boundary, would then hold every CV behind it, and on ``congested-junction`` that left
  the EMV stuck at the stop line in 13-17 of 100 rule episodes at 67-100 % CV (measured
  with such a lane rule, issue 42). A vehicle that overlapped the CV's path in the last
  seconds (``y_lo``/``y_hi``: its lateral band over the simulation's collision window)
  still counts, as a driver does not overtake a car that has just begun to leave the
  lane and may come back: a human aborting a lane change 5 m in front of a rule CV that
  had sped up to 11 m/s the moment the human's body left its path was the last rule
  collision on ``congested-incident`` (seed 49018332, 33 % CV). A human who cuts in from
  beside without having been in the CV's path, less than a step ahead, is not foreseen
  (that collision's cause is "other", ``sim.collisions``);
* :func:`lateral_room`: how far each CV may move sideways this step without coming closer
  than ``min_gap_lat`` to a vehicle beside it;
* :func:`turn_holds`: approaching a junction, a CV behind an EMV that turns towards the
  CV's side does not come up beside it (it keeps behind the EMV's rear as behind a
  leader) until the EMV has crossed the stop line. Holding every CV beside or behind the
  EMV at the stop line instead cost the informed rule 1.8 s at 100 % CV (8 right-turn
  episodes), and holding them behind the EMV's rear, one beside it included, left one of
  those episodes stuck: SUMO makes a turning EMV beside a lane's head vehicle at the line
  wait for it to move. Both links leave from
  the same lane, so SUMO's junction model does not see the EMV's turn cross the CV's
  straight path: a CV going straight at 9.7 m/s at lane 0's right edge was hit by an EMV
  turning right from the lane's left part (1 in 100 informed-rule episodes at 67 % CV).
  The EMV waiting for such CVs instead (``sim.emv_driver``) cost the informed rule 7 s at
  100 % CV, where a stream of CVs passes it on the right at green.

Both are pure functions of arrays, so they are tested without SUMO
(``tests/sim/test_safety.py``) and checked in a real episode by the slow tier.
"""

from __future__ import annotations

import numpy as np

# [m] lateral bodies closer than this count as overlapping: SUMO's lateral positions are
# read once a step and a lateral move can still be going on
LATERAL_MARGIN = 0.1
# [m] longitudinal slack on each side of a vehicle beside the CV for the lateral check
ALONGSIDE_MARGIN = 1.0


def speed_caps(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    present: np.ndarray,
    rows: np.ndarray,
    decel: float,
    dt: float,
    min_gap: float,
    y_lo: np.ndarray | None = None,
    y_hi: np.ndarray | None = None,
) -> np.ndarray:
    """[m/s] The highest safe speed of each vehicle in ``rows`` (``inf`` when nothing
    overlapping is ahead).

    ``x`` is the front bumper along the road, ``y`` the lateral centre, ``y_lo``/``y_hi``
    the lowest and highest lateral centre of each vehicle over the last seconds (default
    ``y``); a vehicle counts when it is present, its rear is ahead of the row's front, and
    the row's body is less than :data:`LATERAL_MARGIN` from the band the other's body
    swept over those seconds. The cap is Krauss's safe speed
    ``-b dt + sqrt((b dt)^2 + v_l^2 + 2 b g)`` with the gap ``g`` less ``min_gap``:
    at that speed the CV can stop (at ``decel``) behind a leader that brakes as hard.
    """
    rows = np.asarray(rows, dtype=int)
    caps = np.full(len(rows), np.inf)
    if not len(rows):
        return caps
    gap = (x - length)[None, :] - x[rows][:, None]  # row's front to each rear
    y_lo = y if y_lo is None else y_lo
    y_hi = y if y_hi is None else y_hi
    half = (width[None, :] + width[rows][:, None]) / 2
    y_row = y[rows][:, None]
    lateral = np.maximum(y_lo[None, :] - y_row, y_row - y_hi[None, :]) - half
    ahead = (gap >= 0.0) & (lateral < LATERAL_MARGIN) & present[None, :]
    ahead[np.arange(len(rows)), rows] = False
    if not ahead.any():
        return caps
    safe = krauss(speed[None, :], np.maximum(gap - min_gap, 0.0), decel, dt)
    return np.where(ahead, safe, np.inf).min(axis=1)


def krauss(leader_speed, gap, decel: float, dt: float):
    """[m/s] Krauss's safe speed ``-b dt + sqrt((b dt)^2 + v_l^2 + 2 b g)``: from it a
    vehicle that reacts after one step ``dt`` and brakes at ``decel`` stops behind a leader
    ``gap`` ahead (beyond the minimum gap) that brakes as hard from ``leader_speed``."""
    bt = decel * dt
    return -bt + np.sqrt(bt * bt + leader_speed**2 + 2.0 * decel * gap)


def lateral_room(
    x: np.ndarray,
    y: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    present: np.ndarray,
    row: int,
    direction: float,
    min_gap_lat: float,
) -> float:
    """[m] How far vehicle ``row`` may move sideways in ``direction`` (> 0 left) before it
    is closer than ``min_gap_lat`` to a vehicle beside it (``inf`` when none is); never
    negative, so a CV already too close stays where it is rather than being pushed."""
    sign = 1.0 if direction > 0 else -1.0
    front, rear = x[row] + ALONGSIDE_MARGIN, x[row] - length[row] - ALONGSIDE_MARGIN
    beside = present & (x - length < front) & (x > rear)
    beside[row] = False
    side = sign * (y - y[row]) > 0
    mask = beside & side
    if not mask.any():
        return float("inf")
    clearance = np.abs(y[mask] - y[row]) - (width[mask] + width[row]) / 2
    return float(max(clearance.min() - min_gap_lat, 0.0))


def turn_holds(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    length: np.ndarray,
    present: np.ndarray,
    rows: np.ndarray,
    emv: int,
    turn: int,
    line: float,
    decel: float,
    dt: float,
    min_gap: float,
    distance: float,
) -> np.ndarray:
    """[m/s] The highest safe speed of each vehicle in ``rows`` behind EMV ``emv``'s rear,
    for those on the EMV's turn side (``turn``: -1 right, +1 left; ``y`` grows to the
    left) whose front is behind that rear, while the EMV is within ``distance`` of the stop
    line at ``line``: they do not come up beside it there. ``inf`` for every other vehicle
    (one already beside it is the EMV's to wait for, ``sim.emv_driver``), once the EMV has
    crossed the line, and when it goes straight on."""
    rows = np.asarray(rows, dtype=int)
    caps = np.full(len(rows), np.inf)
    if turn == 0 or not present[emv] or not 0.0 <= line - x[emv] <= distance:
        return caps
    rear = x[emv] - length[emv]
    held = ((y[rows] - y[emv]) * turn > 0) & (x[rows] <= rear) & present[rows]
    gap = np.maximum(rear - x[rows] - min_gap, 0.0)
    return np.where(held, krauss(speed[emv], gap, decel, dt), caps)
