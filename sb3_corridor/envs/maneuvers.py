"""Rule-level maneuvers that turn a discrete decision into [acceleration, lane command].

Used by the discrete action modes (``envs.actions``: ``yield`` for the MAAC / DQJL
baseline, ``discrete`` for QMIX) and by the rule heuristic (``baselines.heuristic``), so
that "yield" means the same maneuver everywhere. Everything reads only each CV's own
19-d local observation (``envs.observation``).

**Yield** (:meth:`Maneuvers.commands` with ``yielding`` True):

* a CV **in the EMV's lane, ahead of it** moves one lane over (left if it can, otherwise
  right) as soon as the adjacent-lane gap is safe: front gap >= ``min_front_gap`` and
  back gap >= ``min_back_gap`` + ``back_headway`` x speed of the follower there. Until
  then it slows (``slow_accel``) down to ``hold_speed`` and holds, letting the adjacent
  lane slide past to open a gap;
* any other CV slows down to ``hold_speed`` (it opens gaps for vehicles leaving the EMV's
  lane and lets the EMV by).

**Keep going** (``yielding`` False): track the normal traffic speed with a proportional
speed controller (``cruise_gain``), never change lane.

**Rescue lane** (:class:`RescueLanePolicy`, sublane model): the rule heuristic's lateral
moves (``baselines.heuristic``), also the base the residual action modes add to; its
``informed`` variant moves the corridor off a lane an incident closes
(:func:`corridor_boundary`).

SUMO's safety checks stay on underneath (``sim.simulation``), so an optimistic gap rule
cannot cause a collision by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig

# columns of the 19-d local observation
DX_EMV, DV_EMV, DLANE_EMV, X, V, LANE, A = range(7)
FRONT_ADJ, BACK_ADJ = 13, 16  # each (gap/50 m, dv/v_lim, exists)


@dataclass(frozen=True)
class LocalView:
    """The decoded local observation of a batch of CVs (all arrays of shape (n,))."""

    active: np.ndarray
    speed: np.ndarray  # [m/s]
    lane: np.ndarray  # index, 0 = rightmost
    emv_behind: np.ndarray  # [m] > 0: the EMV is behind the ego
    in_emv_lane: np.ndarray
    local: np.ndarray  # (n, 19) raw local observation
    emv_known: np.ndarray  # the CV has EMV information (always, without V2X)
    lat: np.ndarray  # [m] lateral offset from the ego lane's centre (> 0 left)

    @classmethod
    def decode(
        cls, obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
    ) -> LocalView:
        """Decode flat observations (n, size)."""
        local = obs[:, layout.local].astype(float)
        known = obs[:, layout.v2x_age][:, 0] < 1.0 if layout.v2x else np.ones(len(obs), dtype=bool)
        # the ego's own node row holds its lateral position (y from the right road edge)
        ego = obs[:, layout.ego_index][:, 0].astype(int)
        nodes = obs[:, layout.nodes].reshape(len(obs), layout.max_vehicles, -1)
        y = nodes[np.arange(len(obs)), ego, 1].astype(float) * scenario.lane_width
        lane = np.rint(local[:, LANE] * scenario.lanes)
        return cls(
            active=obs[:, layout.active][:, 0] > 0.5,
            speed=local[:, V] * scenario.speed_limit,
            lane=lane,
            emv_behind=-local[:, DX_EMV] * scenario.road_length,
            in_emv_lane=np.abs(local[:, DLANE_EMV]) < 0.5,
            local=local,
            emv_known=known,
            lat=y - (lane + 0.5) * scenario.lane_width,
        )


def in_yield_range(
    view: LocalView, scenario: ScenarioConfig, reaction_distance: float
) -> np.ndarray:
    """CVs for which yielding can matter: ahead of the EMV, in its lane, at most
    ``reaction_distance`` ahead of it, on a road with a lane to move to.

    The rule heuristic yields exactly there; the ``committed-yield`` action mode asks for
    a decision only there (``envs.actions``).
    """
    return (
        view.active
        & view.in_emv_lane
        & (view.emv_behind > 0)
        & (view.emv_behind <= reaction_distance)
        & (scenario.lanes > 1)
    )


@dataclass(frozen=True)
class Maneuvers:
    """Gap acceptance and speed rules of the yield / keep-going maneuvers.

    :param min_front_gap: [m] required gap to the new leader in the target lane
    :param min_back_gap: [m] required gap to the new follower, plus ``back_headway``
    :param back_headway: [s] extra back gap per m/s of the new follower's speed
    :param slow_accel: [m/s^2] deceleration while yielding without a gap
    :param hold_speed: [m/s] do not slow below this while yielding
    :param cruise_gain: [1/s] gain of the speed controller when keeping going
    :param normal_speed: [m/s] speed tracked when keeping going
    :param neighbour_range: [m] gap scale of the observation (``envs.observation``)
    """

    min_front_gap: float = 3.0
    min_back_gap: float = 4.0
    back_headway: float = 0.6
    slow_accel: float = -2.0
    hold_speed: float = 1.0
    cruise_gain: float = 0.5
    normal_speed: float = 4.5
    neighbour_range: float = 50.0

    def commands(
        self, view: LocalView, yielding: np.ndarray, scenario: ScenarioConfig
    ) -> np.ndarray:
        """Actions (n, 2) = [accel, lane command]; inactive rows get zeros."""
        local, speed = view.local, view.speed
        ahead_in_lane = view.in_emv_lane & (view.emv_behind > 0)
        move_over = yielding & ahead_in_lane & (scenario.lanes > 1)
        direction = np.where(view.lane < scenario.lanes - 1, 1.0, -1.0)  # left if possible
        nb = self.neighbour_range
        f_gap = np.where(local[:, FRONT_ADJ + 2] > 0.5, local[:, FRONT_ADJ] * nb, np.inf)
        b_exists = local[:, BACK_ADJ + 2] > 0.5
        b_gap = np.where(b_exists, local[:, BACK_ADJ] * nb, np.inf)
        b_speed = speed + local[:, BACK_ADJ + 1] * scenario.speed_limit
        safe = (f_gap >= self.min_front_gap) & (
            b_gap >= self.min_back_gap + self.back_headway * np.maximum(b_speed, 0.0)
        )
        cruise = np.clip(self.cruise_gain * (self.normal_speed - speed), -2.0, 2.0)
        hold = np.where(speed > self.hold_speed, self.slow_accel, 0.0)
        accel = np.where(yielding, np.where(move_over & safe, 0.0, hold), cruise)
        lane_cmd = np.where(move_over & safe, direction, 0.0)
        out = np.stack([accel, lane_cmd], axis=1).astype(np.float32)
        out[~view.active] = 0.0
        return out


@dataclass(frozen=True)
class RescueLanePolicy:
    """Rule rescue lane with lateral moves (``lateral`` action mode, sublane model).

    :param reaction_distance: [m] react when the EMV is at most this far behind (its V2X
        broadcasts reach 300 m; reacting at 100 m and slowing within 30 m removed far less
        of the delay at partial penetration: ``reports/findings.md``)
    :param resume_margin: [m] back to the lane centre once the EMV's front is this far
        ahead of the CV's: clear of its rear, also when the information is a few
        messages old (1.5 s at 12 m/s = 18 m). Returning as soon as it was level made
        losing V2X messages look *better* (``reports/findings.md``)
    :param slow_distance: [m] a CV still boxed in this close to the EMV slows down
    :param boxed_tolerance: [m] farther than this from its lateral target counts as boxed in
    :param hold_speed: [m/s] do not slow below this
    :param slow_accel: [m/s^2] deceleration while slowing
    """

    reaction_distance: float = 200.0
    resume_margin: float = 30.0
    slow_distance: float = 30.0
    boxed_tolerance: float = 0.3
    hold_speed: float = 1.0
    slow_accel: float = -2.0
    # the informed rule: with an incident (the observation's ``incident`` field) the
    # corridor moves to the open lanes (``corridor_boundary``); with two EMVs a CV the
    # first has passed reacts to the second (``follower``) instead of returning, and
    # every CV reacts to an EMV as soon as it hears of it
    informed: bool = False

    def act(
        self, obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
    ) -> np.ndarray:
        """Actions (n, 3) = [accel, lane, lateral] for a batch of observations (n, size)."""
        view = LocalView.decode(obs, layout, scenario)
        not_passed = view.emv_known & (view.emv_behind > -self.resume_margin)
        behind = view.emv_behind  # [m] the next EMV that has not passed the CV
        if self.informed and layout.follower:  # the second EMV, once the first has passed
            follower = obs[:, layout.follower_info]
            f_behind = -follower[:, 1] * scenario.road_length
            f_next = (follower[:, 0] > 0.5) & (f_behind > -self.resume_margin) & ~not_passed
            behind = np.where(f_next, f_behind, behind)
            not_passed = not_passed | f_next
        # with two EMVs the informed rule reacts to every EMV it has heard of (the V2X
        # range), not only within reaction_distance: the first EMV drives through a queue
        # upstream of the segment, and the 200 m reaction left the corridor ahead of it
        # closed (congested-2emv, 67 % CV, 50 episodes: its T_EMV 27.0 s at 200 m, 23.8 s
        # reacting at any distance, the constant yield-always 23.8 s; reports/findings.md)
        reach = np.inf if self.informed and layout.follower else self.reaction_distance
        react = view.active & not_passed & (behind <= reach)
        boundary = np.full(len(obs), scenario.lanes - 1)
        if self.informed and layout.incident:
            blocked = np.rint(obs[:, layout.incident_info][:, 0] * scenario.lanes).astype(int)
            boundary = np.array([corridor_boundary(scenario.lanes, b) for b in blocked])
        if self.informed and layout.junction:  # a right turn: beside the rightmost lane
            right = obs[:, layout.junction_info][:, 0] > 0.5
            boundary = np.where(right, turn_boundary(scenario.lanes, -1), boundary)
        left = (view.lane >= boundary) & (scenario.lanes > 1)
        lateral = np.where(react, np.where(left, 1.0, -1.0), 0.0)
        room = (scenario.lane_width - scenario.vehicle_width) / 2
        off_target = np.abs(view.lat - lateral * room) > self.boxed_tolerance
        boxed = react & (behind > 0) & off_target
        slow = boxed & (behind <= self.slow_distance) & (view.speed > self.hold_speed)
        accel = np.where(slow, self.slow_accel, scenario.cv_accel)
        out = np.stack([accel, np.zeros(len(obs)), lateral], axis=1).astype(np.float32)
        out[~view.active] = 0.0
        return out


def turn_boundary(lanes: int, turn: int) -> int:
    """The informed rule's boundary for an EMV that turns at the junction ahead: the
    German one (between the leftmost lane and the rest) for straight on and a left turn,
    between the rightmost lane and the rest for a right turn, so that the rescue lane
    leads into the lane the turn is made from (SUMO's right turns leave from lane 0)."""
    return 1 if turn < 0 and lanes > 1 else max(lanes - 1, 0)


def corridor_boundary(lanes: int, blocked_lane: int | None = None) -> int:
    """The lane boundary the rescue lane opens on: the CVs of lanes ``>=`` it move left,
    the others right; boundary ``b`` lies between lanes ``b - 1`` and ``b``.

    The rule's (German) corridor is between the leftmost lane and the rest (``lanes - 1``).
    With a lane ``blocked_lane`` closed by an incident the informed rule takes the
    boundary nearest to it whose two lanes both stay open, and the rule's own when no
    boundary has two open lanes (the middle lane of three, either lane of two): a rescue
    lane beside a stopped vehicle at its lane centre is 2.55 m wide (3.5 m lane - 0.85 m
    half-room + 1.7 m room of the neighbour at its edge), narrower than the EMV with its
    lateral gaps (2.16 + 2 x 0.3 m), so only the open lanes can carry it.
    """
    german = max(lanes - 1, 0)
    if blocked_lane is None or blocked_lane not in (german - 1, german):
        return german
    open_ = [b for b in range(1, lanes) if blocked_lane not in (b - 1, b)]
    return min(open_, key=lambda b: (abs(b - german), -b)) if open_ else german
