"""The EMV's lateral driver (``emv_lateral="gap"``): steer into the freest path ahead.

SUMO's ``latAlignment="arbitrary"`` alone keeps an EMV at the centre of its lane; it does
not look for a rescue lane between two lanes. This driver does, every step: for each
lateral position the EMV's body could take on the road (a grid at the sublane
resolution) it measures the free distance ahead (to the rear of the nearest vehicle whose
body, widened by ``min_gap_lat`` on both sides, overlaps the EMV's there; capped at
``emv_lookahead``) and steers (``changeSublane``) to the position with the longest one,
preferring the nearest of those within ``TIE_MARGIN`` of the best. A cleared lane (the
paper's corridor) and a rescue lane between lanes are both found.

At a junction (``junction``) the EMV keeps to the lanes it can make its turn from once
it is within ``TURN_DISTANCE`` of the stop line (its centre inside one of them), like a
driver who knows the route; SUMO would otherwise stop it at the end of a lane without
the connection. Near the stop line it does not enter the junction beside a vehicle on
its turn side that will cross its turn (``turn_guard``): a human driver that is moving, or
a CV beside it still faster than the EMV (the CVs' safety layer keeps those behind it
from coming up beside it, ``sim.safety.turn_holds``). Both links leave from the same
lane, so SUMO's junction model does not see the EMV's turn cross them (measured at 100
episodes per cell: 1 EMV-CV collision for the informed rule at 67 % CV and 1 for
``preempt`` at 33 %, both a right turn from the left part of lane 0 across a CV going
straight at its right edge).

A lateral move never sweeps through a vehicle beside the EMV (its body widened by
``min_gap_lat``): SUMO checks TraCI sublane changes for safety, but measured with SUMO
1.28 it still let the EMV brush a vehicle alongside (2 collisions in 20 ``siren``
episodes before this rule, 0 after).
"""

from __future__ import annotations

import math

import numpy as np

from sb3_corridor.sim.config import ScenarioConfig

TIE_MARGIN = 1.0  # [m] free distances this close to the best count as equally good
DEADBAND = 0.05  # [m] lateral errors below this are not corrected
GUARD_DECEL = 4.5  # [m/s^2] braking the speed guard plans with (SUMO's default decel)
GUARD_GAP = 2.0  # [m] stop this far behind the first vehicle in the EMV's path
SIDE_AHEAD = 2.0  # [m] a vehicle whose rear is less than this ahead counts as beside
# [m/s] the guard lets the EMV crawl at up to this past a vehicle beside its path that is
# closer than min_gap_lat but does not touch it: a human waiting to merge there would
# otherwise wait for the EMV and the EMV for it, for the rest of the episode
CREEP_SPEED = 2.0
TURN_DISTANCE = 60.0  # [m] from the stop line on, only the lanes of the EMV's turn
TURN_MARGIN = -0.01  # [m] the centre this far inside a turning lane (< 0: its edges count)
MOVING = 0.5  # [m/s] a vehicle beside the EMV's turn this fast may still cross it
STOP_MARGIN = 1.0  # [m] the turn guard stops the EMV this far before the stop line


class GapSeekingDriver:
    """Chooses the EMV's lateral target each step.

    :param config: scenario (road width, widths, lateral gap, lookahead)
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        w = config.emv_width
        road = config.lanes * config.lane_width
        step = min(config.lateral_resolution, 0.25)
        grid = np.arange(w / 2 + 0.05, road - w / 2 - 0.05 + 1e-9, step)
        # lane centres (the paper's corridor) and lane boundaries (rescue lanes) exactly
        marks = np.arange(1, 2 * config.lanes) * config.lane_width / 2
        marks = marks[(marks >= w / 2) & (marks <= road - w / 2)]
        self.candidates = np.unique(np.round(np.concatenate([grid, marks]), 6))
        self.target = float("nan")
        self._limited = False
        self._moving = False  # a lateral move was sent and may still be under way
        self.turn_lanes: list[int] | None = None  # set by the simulation at a junction
        self.turn = 0  # the EMV's turn there (-1 right, 0 straight, +1 left)
        # whether the CVs' safety layer keeps CVs behind the EMV on its turn side (set by
        # the simulation, sim.safety.turn_holds): the guard then waits only for CVs passing it
        self.cvs_hold = False

    def free_distance(
        self, snap, centres: np.ndarray | None = None, row: int = 0, gap_lat: float | None = None
    ) -> np.ndarray:
        """Free distance ahead [m] of every candidate lateral centre (or of ``centres``)
        of the EMV in snapshot ``row``, keeping ``gap_lat`` (default ``min_gap_lat``) to
        the side of other vehicles."""
        cfg = self.config
        gap_lat = cfg.min_gap_lat if gap_lat is None else gap_lat
        centres = self.candidates if centres is None else centres
        x_e = snap.x[row]
        rear = snap.x - snap.length
        others = snap.present.copy()
        others[row] = False
        ahead = others & (snap.x > x_e - snap.length[row]) & (rear < x_e + cfg.emv_lookahead)
        if not ahead.any():
            return np.full(len(centres), cfg.emv_lookahead)
        dist = np.maximum(rear[ahead] - x_e, 0.0)
        half = (snap.width[ahead] + cfg.emv_width) / 2 + gap_lat
        overlap = np.abs(centres[:, None] - snap.y[ahead][None, :]) < half[None, :]
        return np.where(overlap, dist[None, :], cfg.emv_lookahead).min(axis=1)

    def reachable(self, snap, row: int = 0) -> np.ndarray:
        """Candidates the EMV in ``row`` can move to without sweeping through a vehicle
        beside it."""
        cfg = self.config
        y = snap.y[row]
        beside = self._beside(snap, row)
        if not beside.any():
            return np.ones(len(self.candidates), dtype=bool)
        half = (snap.width[beside] + cfg.emv_width) / 2 + cfg.min_gap_lat
        y_j = snap.y[beside][None, :]
        lo, hi = y_j - half[None, :], y_j + half[None, :]
        c = self.candidates[:, None]
        path_lo, path_hi = np.minimum(c, y), np.maximum(c, y)
        sweeps = (path_hi > lo) & (path_lo < hi)
        # already closer than the clearance: only moves away from that vehicle are allowed
        inside = (y > lo) & (y < hi)
        towards = np.where(y_j < y, c < y, c > y)
        blocked = np.where(inside, towards, sweeps)
        return ~blocked.any(axis=1)

    @staticmethod
    def _beside(snap, row: int) -> np.ndarray:
        """The other vehicles beside the EMV in ``row``: alongside, just ahead, or a
        follower within 1 s + 2 m of its rear."""
        x_e, len_e = snap.x[row], snap.length[row]
        near = (snap.x > x_e - len_e - 2.0 - snap.speed) & (snap.x - snap.length < x_e + SIDE_AHEAD)
        near &= snap.present
        near[row] = False
        return near

    def _to_line(self, snap, row: int) -> float | None:
        """Metres from the EMV in ``row`` to the stop line while it turns and is within
        ``TURN_DISTANCE`` of it, else None."""
        if self.turn == 0 or self.turn_lanes is None:
            return None
        to_line = self.config.road_length - snap.x[row]
        return float(to_line) if 0.0 <= to_line <= TURN_DISTANCE else None

    def _on_route(self, snap, row: int) -> np.ndarray:
        """Candidates whose centre lies in a lane the EMV can turn from (all of them far
        from the stop line or without a junction)."""
        cfg = self.config
        if self.turn_lanes is None or cfg.road_length - snap.x[row] > TURN_DISTANCE:
            return np.ones(len(self.candidates), dtype=bool)
        lo = np.asarray(self.turn_lanes)[None, :] * cfg.lane_width + TURN_MARGIN
        c = self.candidates[:, None]
        return ((c >= lo) & (c <= lo + cfg.lane_width - 2 * TURN_MARGIN)).any(axis=1)

    def in_turn_lanes(self, snap, row: int = 0) -> bool:
        """Whether SUMO has the EMV in ``row`` in a lane it can make its turn from, within
        ``TURN_DISTANCE`` of the stop line (False without a junction, when it goes
        straight on, or elsewhere). SUMO's lane, not the driver's lateral band: an EMV
        centred on the boundary of its turn lane can still be in the lane beside it, from
        which it cannot turn."""
        return self._to_line(snap, row) is not None and int(snap.lane[row]) in self.turn_lanes

    def turn_guard(self, snap, row: int = 0) -> float:
        """The speed [m/s] from which the EMV in ``row`` stops before the stop line while a
        vehicle beside it on its turn side would cross its turn (``inf`` if none, when it
        goes straight, or past the line): a moving human driver, or a CV that the safety
        layer drives but that is passing the EMV."""
        to_line = self._to_line(snap, row)
        if to_line is None:
            return math.inf
        side = (snap.y - snap.y[row]) * self.turn > 0  # y grows to the left; right is -1
        held = snap.is_cv if self.cvs_hold else np.zeros_like(snap.is_cv)
        crosses = (snap.speed > MOVING) & (~held | (snap.speed > snap.speed[row]))
        if not (self._beside(snap, row) & side & crosses).any():
            return math.inf
        return math.sqrt(2.0 * GUARD_DECEL * max(to_line - STOP_MARGIN, 0.0))

    def step(self, api, emv_id: str, snap, row: int = 0) -> None:
        """Steer the EMV ``emv_id`` (snapshot ``row``) towards the freest lateral position
        (before ``simulation.step``)."""
        y = snap.y[row]
        # the candidates and, last, the EMV's own lateral position (for the speed guard)
        everywhere = self.free_distance(snap, np.append(self.candidates, y), row)
        free = np.where(self.reachable(snap, row) & self._on_route(snap, row),
                        everywhere[:-1], -1.0)  # fmt: skip
        here = everywhere[-1]
        # boxed in beside other vehicles: hold the lateral position where it is
        choice = y
        if free.max() >= 0:
            good = free >= free.max() - TIE_MARGIN
            choice = self.candidates[good][np.argmin(np.abs(self.candidates[good] - y))]
            self.target = float(choice)
        # SUMO goes on with a changeSublane request over the next steps until it has moved
        # the whole distance, so a target reached (or one to hold) is sent too, once, or
        # the EMV overshoots it into what it steered around (measured: 3 EMV-blocker
        # collisions in 100 heuristic episodes, congested-incident at 33 % CV)
        if abs(choice - y) > DEADBAND or self._moving:
            api.vehicle.changeSublane(emv_id, float(choice - y))
            self._moving = abs(choice - y) > DEADBAND
        # speed guard: able to stop before the first vehicle closer than min_gap_lat to
        # the EMV's path; SUMO 1.28's car following misses such leaders and then reports
        # a collision when they are side by side (measured: 3 in 100 heuristic episodes
        # at 33 % CV with a 0.1 m guard clearance)
        v_safe = math.sqrt(2.0 * GUARD_DECEL * max(here - GUARD_GAP, 0.0))
        if v_safe < CREEP_SPEED:  # past a vehicle closer than min_gap_lat, at a crawl
            body = self.free_distance(snap, np.array([y]), row, gap_lat=0.0)[0]
            creep = math.sqrt(2.0 * GUARD_DECEL * max(body - GUARD_GAP, 0.0))
            v_safe = max(v_safe, min(creep, CREEP_SPEED))
        v_safe = min(v_safe, self.turn_guard(snap, row))
        limited = v_safe < self.config.emv_speed
        if limited or self._limited:
            api.vehicle.setSpeed(emv_id, v_safe if limited else -1.0)  # -1: back to SUMO
        self._limited = limited
