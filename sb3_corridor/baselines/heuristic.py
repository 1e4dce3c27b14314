"""A rule-based corridor policy, as a traffic engineer would write it.

It reads only each CV's own 19-d local observation (``envs.observation``), like a CV
that hears the EMV's V2X beacon and sees its four neighbours:

* a CV **ahead of the EMV, in the EMV's lane, within** ``reaction_distance`` moves one
  lane over (left if it can, otherwise right) as soon as the adjacent-lane gap is safe:
  front gap >= ``min_front_gap`` and back gap >= ``min_back_gap`` + ``back_headway`` x
  speed of the follower there. Until then it slows (``slow_accel``) down to
  ``hold_speed`` and holds, letting the adjacent lane slide past to open a gap;
* every other CV keeps going: it tracks the normal traffic speed with a proportional
  speed controller and never changes lane.

SUMO's safety checks stay on underneath (``sim.simulation``), so an optimistic rule still
cannot cause a collision by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig

# columns of the 19-d local observation
_DX_EMV, _DV_EMV, _DLANE_EMV, _X, _V, _LANE, _A = range(7)
_FRONT_ADJ, _BACK_ADJ = 13, 16  # each (gap/50 m, dv/v_lim, exists)


@dataclass(frozen=True)
class HeuristicPolicy:
    """Move over when safe, else slow and hold; everyone else keeps going.

    :param reaction_distance: [m] react when the EMV is at most this far behind
    :param min_front_gap: [m] required gap to the new leader in the target lane
    :param min_back_gap: [m] required gap to the new follower, plus ``back_headway``
    :param back_headway: [s] extra back gap per m/s of the new follower's speed
    :param slow_accel: [m/s^2] deceleration while waiting for a gap
    :param hold_speed: [m/s] do not slow below this while waiting
    :param cruise_gain: [1/s] gain of the speed controller of unaffected CVs
    :param normal_speed: [m/s] speed unaffected CVs track
    """

    reaction_distance: float = 100.0
    min_front_gap: float = 3.0
    min_back_gap: float = 4.0
    back_headway: float = 0.6
    slow_accel: float = -2.0
    hold_speed: float = 1.0
    cruise_gain: float = 0.5
    normal_speed: float = 4.5
    neighbour_range: float = 50.0  # must match the observation encoder

    def act(
        self, obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
    ) -> np.ndarray:
        """Actions (n, 2) = [accel, lane] for a batch of observations (n, size)."""
        local = obs[:, layout.local].astype(float)
        active = obs[:, layout.active][:, 0] > 0.5
        v_lim, lanes = scenario.speed_limit, scenario.lanes
        speed = local[:, _V] * v_lim
        lane = np.rint(local[:, _LANE] * lanes)
        emv_behind = -local[:, _DX_EMV] * scenario.road_length  # > 0: EMV behind the ego
        in_emv_lane = np.abs(local[:, _DLANE_EMV]) < 0.5
        yielding = active & in_emv_lane & (emv_behind > 0) & (emv_behind <= self.reaction_distance)
        if lanes < 2:
            yielding[:] = False
        direction = np.where(lane < lanes - 1, 1.0, -1.0)  # left if possible
        f_gap = np.where(
            local[:, _FRONT_ADJ + 2] > 0.5, local[:, _FRONT_ADJ] * self.neighbour_range, np.inf
        )
        b_exists = local[:, _BACK_ADJ + 2] > 0.5
        b_gap = np.where(b_exists, local[:, _BACK_ADJ] * self.neighbour_range, np.inf)
        b_speed = speed + local[:, _BACK_ADJ + 1] * v_lim
        safe = (f_gap >= self.min_front_gap) & (
            b_gap >= self.min_back_gap + self.back_headway * np.maximum(b_speed, 0.0)
        )
        cruise = np.clip(self.cruise_gain * (self.normal_speed - speed), -2.0, 2.0)
        hold = np.where(speed > self.hold_speed, self.slow_accel, 0.0)
        accel = np.where(yielding, np.where(safe, 0.0, hold), cruise)
        lane_cmd = np.where(yielding & safe, direction, 0.0)
        out = np.stack([accel, lane_cmd], axis=1).astype(np.float32)
        out[~active] = 0.0
        return out
