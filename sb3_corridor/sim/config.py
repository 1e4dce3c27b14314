"""Typed, validated description of one corridor scenario (road, traffic, EMV, SUMO).

Every field is checked once in ``__post_init__`` and a bad value raises
:class:`ConfigError` naming the field and the allowed range, before SUMO starts.

Choices the paper leaves open (documented here and in README):

* ``vehicles`` counts the *background* vehicles (CVs + HVs); the EMV comes on top, so
  the paper's N = vehicles + 1.
* Each background vehicle's desired speed is its sampled initial speed
  (N(4.5, 1) truncated to [2, 7] m/s, set through SUMO's ``speedFactor``), so background
  traffic flows at the paper's "normal" 4.5 m/s, well below the EMV's 12 m/s.
* The number of CVs is ``round(rho * vehicles)`` with rho drawn uniformly from
  ``cv_rate`` each episode; which vehicles are CVs is a uniform random subset.
* ``emv_lane=None`` puts the EMV in a uniformly random lane each episode.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and allowed range."""


def parse_range(value: Any, name: str, cast: type = float) -> tuple[Any, Any]:
    """Turn ``3``, ``"6-9"``, ``"0.3:0.6"``, ``[6, 9]`` into an inclusive ``(lo, hi)``.

    :raises ConfigError: malformed value or ``lo > hi``
    """
    try:
        if isinstance(value, str):
            text = value.strip()
            for sep in (":", ","):
                if sep in text:
                    parts = text.split(sep)
                    break
            else:
                # "6-9"; a leading minus belongs to the number, not the separator
                head, sep, tail = text[1:].partition("-")
                parts = [text[0] + head, tail] if sep else [text]
            if len(parts) == 1:
                parts = [parts[0], parts[0]]
            if len(parts) != 2 or not all(p.strip() for p in parts):
                raise ValueError
            lo, hi = (cast(p) if cast is float else int(p) for p in parts)
        elif isinstance(value, (list, tuple)):
            if len(value) != 2:
                raise ValueError
            lo, hi = cast(value[0]), cast(value[1])
        else:
            lo = hi = cast(value)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{name}: expected a number or a range 'LO-HI' of {cast.__name__}s, got {value!r}"
        ) from None
    if cast is float and not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"{name}: range must be finite, got {value!r}")
    if lo > hi:
        raise ConfigError(f"{name}: lower bound {lo} is above upper bound {hi}")
    return lo, hi


def _check(ok: bool, name: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{name} must be {allowed}, got {value!r}")


@dataclass(frozen=True)
class ScenarioConfig:
    """One straight multi-lane corridor with background traffic and one EMV.

    Units are SI throughout: metres, seconds, m/s, m/s^2.
    """

    # --- road (network geometry; the network file is cached by these values) ---
    road_length: float = 200.0  # [m] length L of the controlled segment
    lanes: int = 2  # number of lanes, same direction; lane 0 is the rightmost (SUMO)
    lane_width: float = 3.5  # [m]
    speed_limit: float = 13.89  # [m/s] 50 km/h
    upstream_length: float = 100.0  # [m] edge before the segment (EMV spawn area)
    downstream_length: float = 100.0  # [m] edge after the segment
    # --- simulation ---
    step_length: float = 0.5  # [s] SUMO step = one env step
    time_limit: float = 120.0  # [s] episode truncation
    # --- background traffic (paper Appendix B) ---
    vehicles: tuple[int, int] = (9, 12)  # CVs + HVs, uniform integer range, inclusive
    cv_rate: tuple[float, float] = (1.0, 1.0)  # rho range: share of CVs among them
    position_noise: float = 5.0  # [m] std of the noise on even spacing
    speed_mean: float = 4.5  # [m/s] initial (and desired) speed distribution
    speed_std: float = 1.0  # [m/s]
    speed_range: tuple[float, float] = (2.0, 7.0)  # [m/s] truncation
    length_mean: float = 4.5  # [m] vehicle length distribution
    length_std: float = 1.0  # [m]
    length_range: tuple[float, float] = (2.0, 8.0)  # [m] truncation
    min_gap: float = 2.5  # [m] minimum bumper-to-bumper gap at insertion (SUMO minGap)
    hv_sigma: float = 0.5  # Krauss driver imperfection of human-driven vehicles
    cv_accel: float = 4.0  # [m/s^2] CV max acceleration (the command range is [-4, 4])
    cv_decel: float = 4.5  # [m/s^2] CV comfortable deceleration (SUMO decel)
    # [m/s] top speed a controlled CV may be commanded to; None: the speed limit. With the
    # limit (13.89) above the EMV's 12 m/s, CVs can clear the corridor by outrunning the
    # EMV; a cap below emv_speed forces them to open a gap instead.
    cv_max_speed: float | None = None
    # --- emergency vehicle ---
    emv_depart_pos: float = -50.0  # [m] front position at t=0, relative to segment start
    emv_depart_speed: float = 8.0  # [m/s]
    emv_speed: float = 12.0  # [m/s] target and maximum speed
    emv_lane: int | None = None  # None: uniformly random lane per episode
    emv_length: float = 6.5  # [m] SUMO's emergency vClass default
    emv_width: float = 2.16  # [m] SUMO's emergency vClass default
    # --- SUMO's own rescue-lane device (the `bluelight` baseline) ---
    bluelight: bool = False  # equip the EMV with device.bluelight (sublane model)
    bluelight_reactiondist: float = 50.0  # [m] distance at which vehicles react
    lateral_resolution: float = 0.4  # [m] sublane width used when bluelight is on
    # --- extra SUMO command-line options, appended verbatim ---
    sumo_args: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen dataclass: normalise ranges once
        set_(self, "vehicles", parse_range(self.vehicles, "vehicles", int))
        set_(self, "cv_rate", parse_range(self.cv_rate, "cv_rate", float))
        set_(self, "speed_range", parse_range(self.speed_range, "speed_range", float))
        set_(self, "length_range", parse_range(self.length_range, "length_range", float))
        set_(self, "sumo_args", tuple(self.sumo_args))
        positive = "a finite number > 0"
        for name in (
            "road_length",
            "lane_width",
            "speed_limit",
            "upstream_length",
            "downstream_length",
            "step_length",
            "time_limit",
            "speed_mean",
            "length_mean",
            "cv_accel",
            "cv_decel",
            "emv_speed",
            "emv_length",
            "emv_width",
            "bluelight_reactiondist",
            "lateral_resolution",
        ):
            value = getattr(self, name)
            _check(
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0,
                name,
                positive,
                value,
            )
        for name in ("position_noise", "speed_std", "length_std", "min_gap", "emv_depart_speed"):
            value = getattr(self, name)
            _check(isinstance(value, (int, float)) and value >= 0, name, "a number >= 0", value)
        _check(
            isinstance(self.lanes, int) and 1 <= self.lanes <= 8,
            "lanes",
            "an int in [1, 8]",
            self.lanes,
        )
        _check(
            self.lane_width >= self.emv_width,
            "lane_width",
            f">= the EMV width {self.emv_width} m",
            self.lane_width,
        )
        _check(self.step_length <= 2.0, "step_length", "in (0, 2] s", self.step_length)
        _check(self.time_limit >= self.step_length, "time_limit", ">= step_length", self.time_limit)
        _check(0.0 <= self.hv_sigma <= 1.0, "hv_sigma", "in [0, 1]", self.hv_sigma)
        if self.cv_max_speed is not None:
            _check(
                isinstance(self.cv_max_speed, (int, float)) and 0 < self.cv_max_speed
                <= self.speed_limit,
                "cv_max_speed", f"None or in (0, speed_limit={self.speed_limit}] m/s",
                self.cv_max_speed,
            )  # fmt: skip
        lo, hi = self.cv_rate
        _check(lo >= 0.0 and hi <= 1.0, "cv_rate", "within [0, 1]", self.cv_rate)
        slo, shi = self.speed_range
        _check(
            slo >= 0.0 and shi <= self.speed_limit,
            "speed_range",
            f"within [0, speed_limit={self.speed_limit}] m/s",
            self.speed_range,
        )
        llo, lhi = self.length_range
        _check(llo > 0.0, "length_range", "strictly positive lengths", self.length_range)
        _check(
            self.emv_speed <= 3 * self.speed_limit,
            "emv_speed",
            f"in (0, {3 * self.speed_limit:.2f}] m/s (3x speed_limit)",
            self.emv_speed,
        )
        _check(
            self.emv_depart_speed <= self.emv_speed,
            "emv_depart_speed",
            f"in [0, emv_speed={self.emv_speed}] m/s",
            self.emv_depart_speed,
        )
        _check(
            -self.upstream_length + self.emv_length <= self.emv_depart_pos <= 0.0,
            "emv_depart_pos",
            f"in [{-self.upstream_length + self.emv_length}, 0] m (on the upstream edge)",
            self.emv_depart_pos,
        )
        if self.emv_lane is not None:
            _check(
                isinstance(self.emv_lane, int) and 0 <= self.emv_lane < self.lanes,
                "emv_lane",
                f"None or an int in [0, {self.lanes - 1}]",
                self.emv_lane,
            )
        vlo, vhi = self.vehicles
        cap = self.capacity
        _check(vlo >= 0, "vehicles", f"in [0, {cap}]", self.vehicles)
        _check(
            vhi <= cap,
            "vehicles",
            f"at most {cap} on a {self.road_length:g} m road with {self.lanes} lane(s) "
            f"(longest vehicle {lhi:g} m + min_gap {self.min_gap:g} m each)",
            self.vehicles,
        )

    @property
    def capacity(self) -> int:
        """Most background vehicles that always fit: every lane packed with the longest ones."""
        per_lane = math.floor(self.road_length / (self.length_range[1] + self.min_gap))
        return per_lane * self.lanes

    @property
    def cv_speed_cap(self) -> float:
        """[m/s] The controlled CVs' top speed (``cv_max_speed`` or the speed limit)."""
        return self.speed_limit if self.cv_max_speed is None else float(self.cv_max_speed)

    @property
    def max_cvs(self) -> int:
        """Largest number of CVs any episode of this scenario can have."""
        return round(self.vehicles[1] * self.cv_rate[1])

    @property
    def emv_floor_time(self) -> float:
        """[s] Physical floor of T_EMV: the segment at the EMV's top speed."""
        return self.road_length / self.emv_speed

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A validated copy with ``changes`` applied."""
        data = asdict(self)
        unknown = set(changes) - set(data)
        if unknown:
            raise ConfigError(f"unknown scenario field(s) {sorted(unknown)}; known: {sorted(data)}")
        data.update(changes)
        return ScenarioConfig(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain-types dict (JSON / YAML friendly)."""
        data = asdict(self)
        for key, value in data.items():
            if isinstance(value, tuple):
                data[key] = list(value)
        return data

    @classmethod
    def field_names(cls) -> frozenset[str]:
        """Names accepted by the constructor."""
        return frozenset(f.name for f in fields(cls))
