"""Episode metrics, accumulated step by step and reported in the final ``info``.

Definitions (all times in seconds):

* ``t_emv``: time between the EMV's front bumper crossing the segment start (x = 0) and
  crossing its end (x = L), both linearly interpolated within the step. If the episode is
  truncated first, ``t_emv`` is the censored value (truncation time - entry time) and
  ``emv_finished`` is False.
* ``t_corridor``: time from the EMV's segment entry until the corridor zone (its lane,
  50 m ahead of its front, cut at the segment end; see ``envs.reward``) becomes clear *for
  good*, i.e. the first step after the last step at which a vehicle was inside the zone
  while the EMV was on the segment; 0 if the zone was never blocked. Always <= t_emv.
* ``emv_blocked_time``: time on the segment during which the EMV drove below 90 % of its
  target speed.
* ``collided`` / ``n_collisions``: whether / how many collisions SUMO reported.
* ``background_delay``: total delay of the background vehicles (CVs and HVs of the
  segment, not the EMV or the downstream filler) against their free-flow time, in
  vehicle-seconds: the sum over steps and vehicles still in the network of
  dt x max(0, 1 - v / v_free), v_free = the vehicle's desired speed (the speed limit in
  a jam, the sampled desire in the paper scenario). It covers the episode, i.e. until the
  EMV leaves the segment, so compare it between policies with similar T_EMV, or per
  second (``background_delay / episode_time``).
* ``traffic_efficiency``: mean over steps of (mean speed of the CVs still in the network /
  4.5 m/s), as in the paper; ``None`` when the episode has no CV.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sb3_corridor.envs.reward import StepStatistics
from sb3_corridor.sim.simulation import Snapshot, interpolate_crossing

BLOCKED_SPEED_FRACTION = 0.9


@dataclass
class EpisodeMetrics:
    """Accumulator of one episode's metrics; feed it every snapshot with :meth:`update`."""

    road_length: float
    emv_speed: float
    normal_speed: float = 4.5
    entry_time: float | None = None
    exit_time: float | None = None
    last_blocked_time: float | None = None
    clear_after_block: float | None = None
    blocked_time: float = 0.0
    n_collisions: int = 0
    background_delay: float = 0.0
    _eff_sum: float = 0.0
    _eff_steps: int = 0
    _prev_t: float = 0.0
    _prev_x: float = field(default=float("nan"))

    def start(self, snap: Snapshot) -> None:
        """Record the initial state (after insertion)."""
        self._prev_t, self._prev_x = snap.time, float(snap.x[0])
        if self._prev_x >= 0.0:  # EMV configured to start on the segment
            self.entry_time = snap.time

    def update(self, snap: Snapshot, stats: StepStatistics, has_cvs: bool) -> None:
        """Account for the step that ended in ``snap`` (``has_cvs``: the episode has CVs)."""
        zone_blocked = stats.n_block > 0
        t, x = snap.time, float(snap.x[0])
        dt = t - self._prev_t
        if self.entry_time is None and x >= 0.0:
            self.entry_time = interpolate_crossing(self._prev_t, self._prev_x, t, x, 0.0)
        on_segment = self.entry_time is not None and self.exit_time is None
        if on_segment and x >= self.road_length:
            self.exit_time = interpolate_crossing(
                self._prev_t, self._prev_x, t, x, self.road_length
            )
        if on_segment:
            if zone_blocked and x < self.road_length:
                self.last_blocked_time, self.clear_after_block = t, None
            elif self.last_blocked_time is not None and self.clear_after_block is None:
                self.clear_after_block = t if x < self.road_length else self.exit_time
            if snap.speed[0] < BLOCKED_SPEED_FRACTION * self.emv_speed:
                self.blocked_time += dt
        self.n_collisions += len(snap.collisions)
        self.background_delay += dt * stats.background_lag
        if has_cvs:
            self._eff_sum += stats.mean_cv_speed / self.normal_speed
            self._eff_steps += 1
        self._prev_t, self._prev_x = t, x

    @property
    def emv_finished(self) -> bool:
        return self.exit_time is not None

    def summary(self, end_time: float) -> dict[str, float | bool | int | None]:
        """Final metrics; ``end_time`` is the episode time at termination / truncation."""
        entry = self.entry_time
        exit_ = self.exit_time if self.exit_time is not None else end_time
        t_emv = None if entry is None else exit_ - entry
        if entry is None:
            t_corridor = None
        elif self.last_blocked_time is None:
            t_corridor = 0.0
        else:
            cleared = self.clear_after_block if self.clear_after_block is not None else exit_
            t_corridor = max(0.0, min(cleared, exit_) - entry)
        return {
            "t_emv": t_emv,
            "emv_finished": self.emv_finished,
            "t_corridor": t_corridor,
            "emv_blocked_time": self.blocked_time,
            "collided": self.n_collisions > 0,
            "n_collisions": self.n_collisions,
            "background_delay": self.background_delay,
            "episode_time": end_time,
            "traffic_efficiency": self._eff_sum / self._eff_steps if self._eff_steps else None,
        }
