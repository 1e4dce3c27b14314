"""Episode metrics, accumulated step by step and reported in the final ``info``.

Definitions (all times in seconds):

* ``t_emv``: time between the EMV's front bumper crossing the segment start (x = 0) and
  crossing its end (x = L), both linearly interpolated within the step. If the episode is
  truncated first, ``t_emv`` is the censored value (truncation time - entry time) and
  ``emv_finished`` is False. An EMV still upstream of the segment at truncation (a second
  EMV held up behind a jam at the segment's start) is censored from the time it would
  have reached x = 0 at its target speed: dropping it instead would make a policy that
  blocks the segment's entrance look faster than one that lets the EMV in.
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
* With two EMVs (``emv_count`` 2): ``t_emv`` / ``t_corridor`` are the pair's means, each
  EMV's are ``t_emv_1`` / ``t_emv_2`` (``t_corridor_k``), ``t_emv_max`` the larger;
  ``emv_finished`` needs both; ``emv_blocked_time`` is their sum.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sb3_corridor.envs.reward import StepStatistics
from sb3_corridor.sim.simulation import Snapshot, interpolate_crossing

BLOCKED_SPEED_FRACTION = 0.9


@dataclass
class EmvTrack:
    """One EMV's segment entry and exit, blocked time and corridor clearance."""

    road_length: float
    emv_speed: float
    entry_time: float | None = None
    exit_time: float | None = None
    last_blocked_time: float | None = None
    clear_after_block: float | None = None
    blocked_time: float = 0.0
    _prev_t: float = 0.0
    _prev_x: float = field(default=float("nan"))
    # when the EMV would reach x = 0 at its target speed (the censored entry, ``times``)
    _free_entry: float = 0.0

    def start(self, t: float, x: float) -> None:
        """Record the EMV's position after insertion."""
        self._prev_t, self._prev_x = t, x
        self._free_entry = t + max(0.0, -x) / self.emv_speed
        if x >= 0.0:  # EMV configured to start on the segment
            self.entry_time = t

    def update(self, t: float, x: float, speed: float, zone_blocked: bool) -> None:
        """Account for the step that ended at time ``t`` with the EMV at ``x``."""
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
            if speed < BLOCKED_SPEED_FRACTION * self.emv_speed:
                self.blocked_time += dt
        self._prev_t, self._prev_x = t, x

    @property
    def finished(self) -> bool:
        return self.exit_time is not None

    def times(self, end_time: float) -> tuple[float | None, float | None]:
        """(t_emv, t_corridor); censored at ``end_time`` when the EMV has not left, from
        its free-flow arrival at x = 0 when it has not even entered (module doc)."""
        entry = self.entry_time
        if entry is None:
            censored = max(0.0, end_time - self._free_entry)
            return censored, censored  # the corridor was never clear for it either
        exit_ = self.exit_time if self.exit_time is not None else end_time
        if self.last_blocked_time is None:
            return exit_ - entry, 0.0
        cleared = self.clear_after_block if self.clear_after_block is not None else exit_
        return exit_ - entry, max(0.0, min(cleared, exit_) - entry)


@dataclass
class EpisodeMetrics:
    """Accumulator of one episode's metrics; feed it every snapshot with :meth:`update`.

    :param n_emvs: EMVs of the episode (``emv_count``); with two, ``t_emv`` and
        ``t_corridor`` are the pair's means, beside each EMV's (``t_emv_1``, ``t_emv_2``)
        and the pair's maximum (``t_emv_max``). An EMV's corridor zone is counted while
        it leads (snapshot row 0: the second EMV from the first one's exit on).
    """

    road_length: float
    emv_speed: float
    normal_speed: float = 4.5
    n_emvs: int = 1
    n_collisions: int = 0
    background_delay: float = 0.0
    tracks: list[EmvTrack] = field(default_factory=list)
    _eff_sum: float = 0.0
    _eff_steps: int = 0

    def __post_init__(self) -> None:
        self.tracks = [EmvTrack(self.road_length, self.emv_speed) for _ in range(self.n_emvs)]

    def start(self, snap: Snapshot, rows: tuple[int, ...] = (0,)) -> None:
        """Record the initial state (after insertion); ``rows``: each EMV's row."""
        for track, row in zip(self.tracks, rows, strict=True):
            track.start(snap.time, float(snap.x[row]))

    def update(
        self, snap: Snapshot, stats: StepStatistics, has_cvs: bool, rows: tuple[int, ...] = (0,)
    ) -> None:
        """Account for the step that ended in ``snap`` (``has_cvs``: the episode has CVs;
        ``rows``: each EMV's row now, ``CorridorSimulation.emv_rows``)."""
        dt = snap.time - self.tracks[0]._prev_t
        for track, row in zip(self.tracks, rows, strict=True):
            blocked = row == 0 and stats.n_block > 0  # the zone is the leading EMV's
            track.update(snap.time, float(snap.x[row]), float(snap.speed[row]), blocked)
        self.n_collisions += len(snap.collisions)
        self.background_delay += dt * stats.background_lag
        if has_cvs:
            self._eff_sum += stats.mean_cv_speed / self.normal_speed
            self._eff_steps += 1

    @property
    def emv_finished(self) -> bool:
        return all(track.finished for track in self.tracks)

    def summary(self, end_time: float) -> dict[str, float | bool | int | None]:
        """Final metrics; ``end_time`` is the episode time at termination / truncation."""
        times = [track.times(end_time) for track in self.tracks]
        t_emv, t_corridor = (_mean([t[i] for t in times]) for i in (0, 1))
        out: dict[str, float | bool | int | None] = {
            "t_emv": t_emv,
            "emv_finished": self.emv_finished,
            "t_corridor": t_corridor,
            "emv_blocked_time": sum(track.blocked_time for track in self.tracks),
            "collided": self.n_collisions > 0,
            "n_collisions": self.n_collisions,
            "background_delay": self.background_delay,
            "episode_time": end_time,
            "traffic_efficiency": self._eff_sum / self._eff_steps if self._eff_steps else None,
        }
        if len(times) > 1:
            for k, (t, c) in enumerate(times, 1):
                out[f"t_emv_{k}"], out[f"t_corridor_{k}"] = t, c
            out["t_emv_max"] = None if None in (t[0] for t in times) else max(t[0] for t in times)
        return out


def _mean(values: list[float | None]) -> float | None:
    """The mean, or ``None`` when a value is missing."""
    return None if None in values else sum(values) / len(values)
