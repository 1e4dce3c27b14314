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

The ``congested`` scenario (``sb3_corridor.scenarios``) switches on the fields of the
last four groups below: ``traffic="jam"`` (every background vehicle wants the speed
limit and is slowed by the queue ahead, which a bottleneck keeps congested), the sublane
model with an EMV that steers into the freest lateral gap (``emv_lateral="gap"``), human
drivers who comply with the siren with probability ``hv_compliance``, and CVs that know
the EMV only from its V2X broadcasts (``v2x``). Their defaults here are the paper's
scenario, which has none of them.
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


TRAFFIC_MODES = ("desired", "jam")
MAX_INCIDENT_VEHICLES = 4
EMV_TURNS = ("right", "straight", "left")  # index - 1 = the turn's sign (> 0: left)
# the variants' observation fields, in their order in the observation (envs.observation)
OBSERVABLE_VARIANTS = ("incident", "follower", "junction")
INCIDENT_VEHICLE_LENGTH = 4.5  # [m] each stopped vehicle of an incident
INCIDENT_GAP = 1.0  # [m] between two stopped vehicles
EMV_LATERAL_MODES = ("lane", "gap")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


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
    # [m] a bottleneck edge after the downstream edge, speed limit ``bottleneck_speed``;
    # 0: none (paper). It keeps the queue behind it congested for the whole episode.
    bottleneck_length: float = 0.0
    bottleneck_speed: float = 4.5  # [m/s]
    # --- simulation ---
    step_length: float = 0.5  # [s] SUMO step = one env step
    time_limit: float = 120.0  # [s] episode truncation
    # --- background traffic (paper Appendix B) ---
    vehicles: tuple[int, int] = (9, 12)  # CVs + HVs, uniform integer range, inclusive
    # [veh/km/lane] range; when set it defines ``vehicles`` (rounded) for this road's
    # length and lanes, so a 3-lane or 400 m variant keeps the density (congested)
    density: tuple[float, float] | None = None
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
    # SUMO's lcSpeedGain of the human drivers (sublane model); None: SUMO's default (1).
    # SUMO 1.28's SL2015 lets a speed-gain move pass a vehicle standing at the other edge
    # of the same lane with 0.1 m of overlap (2 x 1.8 m > 3.5 m), a collision SUMO reports
    # against whoever stands there; 0 turns those moves off (reports/findings.md, "The
    # collisions beside the closed lane")
    hv_speed_gain: float | None = None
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
    # --- congestion (the paper's traffic is slow by desire instead) ---
    # "desired": desired speed = sampled initial speed (paper); "jam": everyone wants the
    # speed limit, vehicles start as a queue at the sampled speeds over the segment *and*
    # the downstream edges (same density), behind the bottleneck edge
    traffic: str = "desired"
    # --- sublane model: lateral moves inside a lane (rescue lane) ---
    sublane: bool = False  # SUMO's sublane model with lateral_resolution (also on with bluelight)
    vehicle_width: float = 1.8  # [m] background vehicles (SUMO's passenger default)
    min_gap_lat: float = 0.6  # [m] SUMO minGapLat of every vehicle (sublane model)
    # [m] the human drivers' own minGapLat; None: min_gap_lat. With 0.3 m SL2015 lets a
    # human driver pass a CV standing at the other edge of their shared lane, 0.1 m
    # overlapping (2 x 1.8 m > 3.5 m), a collision no CV command causes; SUMO's default
    # 0.6 m keeps them behind it (reports/findings.md, "Phantom collisions")
    hv_min_gap_lat: float | None = None
    # the CVs' safety layer (sim.safety): a speed command is capped behind every vehicle
    # ahead whose body overlaps the CV's laterally (SL2015 misses overlaps of less than a
    # sublane), a lateral move stops min_gap_lat short of a vehicle beside it
    cv_safety: bool = True
    max_speed_lat: float = 1.0  # [m/s] SUMO maxSpeedLat of background vehicles
    # "lane": the EMV keeps the centre of its lane (paper); "gap": it steers to the
    # lateral position with the longest free distance ahead (a cleared lane or a rescue
    # lane between lanes); needs the sublane model
    emv_lateral: str = "lane"
    emv_lookahead: float = 60.0  # [m] how far ahead the "gap" EMV looks for a free path
    # --- human drivers and the siren (every policy but nocontrol / bluelight) ---
    hv_compliance: float = 0.0  # per-driver probability of moving to the lane edge
    siren_range: float = 25.0  # [m] EMV front to vehicle rear at which the siren is heard
    siren_reaction_time: float = 1.0  # [s] from hearing to acting
    # --- V2X: what CVs know of the EMV (off: exact knowledge, as in the paper) ---
    v2x: bool = False
    v2x_range: float = 300.0  # [m] broadcast range
    v2x_latency: float = 0.1  # [s] message delay (rounded up to whole steps)
    v2x_loss: float = 0.0  # per-message, per-receiver drop probability
    # [m] the jam's queue also covers this much of the upstream edge, ahead of the EMV
    # (traffic "jam" only): the road behind the segment stays congested while a second
    # EMV comes (a closed queue's tail recedes at the discharge speed, ~5 m/s)
    queue_upstream: float = 0.0
    # --- a second EMV (congested-2emv): same type, behind the first at t=0 ---
    emv_count: int = 1  # 1 or 2
    # [s] headway of the second EMV behind the first, uniform per episode: it starts
    # emv_speed x headway metres behind the first, in a lane drawn per episode
    emv_headway: tuple[float, float] = (5.0, 25.0)
    # --- an incident: stopped vehicles that block one lane (congested-incident) ---
    incident_vehicles: int = 0  # stopped vehicles, nose to tail; 0: no incident
    # None: a uniformly random lane per episode; a list of lanes: uniform over them
    incident_lane: int | tuple[int, ...] | None = None
    # [m] front of the first stopped vehicle from the segment start, uniform per episode
    incident_position: tuple[float, float] = (120.0, 170.0)
    # --- a signalised junction at the segment's end (congested-junction) ---
    # the segment's end (road_length) is the stop line of a junction with a cross street
    # (one lane each way) and SUMO's own traffic-light program; background traffic goes
    # straight on, the EMV goes straight, left or right (``emv_turn``)
    junction: bool = False
    # [s] red left on the segment's approach at t=0, uniform per episode (a queue at red)
    signal_red: tuple[float, float] = (10.0, 40.0)
    emv_turn: str | None = None  # "straight" / "left" / "right"; None: uniform per episode
    emv_red_speed: float = 5.0  # [m/s] the EMV crosses a red light at most this fast
    # [m] signal pre-emption (the ``preempt`` baseline): the EMV's approach gets green
    # (after the cross street's yellow) once the EMV is this close to the stop line; 0: off
    preempt_distance: float = 0.0
    # --- observation fields of variants this scenario does not have, kept as zeros
    # ("incident", "follower", "junction"): one observation layout for every variant of a
    # mixture (``EnvConfig.mixture``), so one model trains and runs on each of them
    observe_variants: tuple[str, ...] = field(default_factory=tuple)
    # --- extra SUMO command-line options, appended verbatim ---
    sumo_args: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen dataclass: normalise ranges once
        if self.density is not None:
            set_(self, "density", parse_range(self.density, "density", float))
            _check(self.density[0] >= 0, "density", "a range of numbers >= 0", self.density)
            _check(_is_number(self.road_length), "road_length", "a number > 0", self.road_length)
            _check(isinstance(self.lanes, int), "lanes", "an int in [1, 8]", self.lanes)
            per_km = self.road_length * self.lanes / 1000.0
            set_(self, "vehicles", tuple(round(d * per_km) for d in self.density))
        set_(self, "vehicles", parse_range(self.vehicles, "vehicles", int))
        set_(self, "cv_rate", parse_range(self.cv_rate, "cv_rate", float))
        set_(self, "speed_range", parse_range(self.speed_range, "speed_range", float))
        set_(self, "length_range", parse_range(self.length_range, "length_range", float))
        set_(self, "sumo_args", tuple(self.sumo_args))
        _check(isinstance(self.observe_variants, (list, tuple))
               and set(self.observe_variants) <= set(OBSERVABLE_VARIANTS), "observe_variants",
               f"a list of {', '.join(OBSERVABLE_VARIANTS)}", self.observe_variants)  # fmt: skip
        set_(self, "observe_variants",
             tuple(v for v in OBSERVABLE_VARIANTS if v in self.observe_variants))  # fmt: skip
        for name in ("incident_position", "emv_headway", "signal_red"):
            set_(self, name, parse_range(getattr(self, name), name, float))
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
            "bottleneck_speed",
            "vehicle_width",
            "max_speed_lat",
            "emv_lookahead",
            "v2x_range",
        ):
            value = getattr(self, name)
            _check(
                _is_number(value) and math.isfinite(value) and value > 0,
                name,
                positive,
                value,
            )
        for name in (
            "position_noise",
            "speed_std",
            "length_std",
            "min_gap",
            "emv_depart_speed",
            "bottleneck_length",
            "min_gap_lat",
            "siren_range",
            "siren_reaction_time",
            "v2x_latency",
        ):
            value = getattr(self, name)
            _check(
                _is_number(value) and math.isfinite(value) and value >= 0,
                name,
                "a finite number >= 0",
                value,
            )
        # every other field by its annotation, before any comparison below can raise a
        # TypeError on a string ("emv_depart_pos: abc")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("float", "float | None") and value is not None:
                ok = _is_number(value) and math.isfinite(value)
                _check(ok, f.name, "a finite number" + (" or null" * ("None" in f.type)), value)
            elif f.type in ("int", "int | None") and value is not None:
                _check(
                    isinstance(value, int) and not isinstance(value, bool), f.name, "an int", value
                )
            elif f.type == "str":
                _check(isinstance(value, str), f.name, "a string", value)
        for name in ("bluelight", "sublane", "v2x", "cv_safety"):
            value = getattr(self, name)
            _check(isinstance(value, bool), name, "true or false", value)
        for name in ("hv_compliance", "v2x_loss"):
            value = getattr(self, name)
            _check(_is_number(value) and 0.0 <= value <= 1.0, name, "a number in [0, 1]", value)
        _check(self.traffic in TRAFFIC_MODES, "traffic", f"one of {TRAFFIC_MODES}", self.traffic)
        _check(
            self.emv_lateral in EMV_LATERAL_MODES,
            "emv_lateral",
            f"one of {EMV_LATERAL_MODES}",
            self.emv_lateral,
        )
        if self.emv_lateral == "gap":
            _check(self.sublane, "emv_lateral", "'lane' unless sublane is true", self.emv_lateral)
        _check(
            self.vehicle_width <= self.lane_width,
            "vehicle_width",
            f"<= lane_width {self.lane_width} m",
            self.vehicle_width,
        )
        if self.uses_sublanes:
            _check(
                self.lateral_resolution <= self.lane_width,
                "lateral_resolution",
                f"in (0, lane_width={self.lane_width}] m",
                self.lateral_resolution,
            )
        if self.hv_compliance > 0:
            _check(
                self.uses_sublanes,
                "hv_compliance",
                "0 unless sublane is true (complying drivers move to their lane edge)",
                self.hv_compliance,
            )
        if self.traffic == "jam":
            _check(
                self.bottleneck_length > 0,
                "bottleneck_length",
                "> 0 with traffic='jam' (the bottleneck keeps the queue congested)",
                self.bottleneck_length,
            )
            _check(
                self.bottleneck_speed <= self.speed_limit,
                "bottleneck_speed",
                f"in (0, speed_limit={self.speed_limit}] m/s",
                self.bottleneck_speed,
            )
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
        _check(
            _is_number(self.hv_sigma) and 0.0 <= self.hv_sigma <= 1.0,
            "hv_sigma",
            "a number in [0, 1]",
            self.hv_sigma,
        )
        if self.hv_min_gap_lat is not None:
            _check(self.hv_min_gap_lat >= 0, "hv_min_gap_lat", "null or a number >= 0",
                   self.hv_min_gap_lat)  # fmt: skip
        if self.hv_speed_gain is not None:
            _check(self.hv_speed_gain >= 0, "hv_speed_gain", "null or a number >= 0",
                   self.hv_speed_gain)  # fmt: skip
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
        self._check_incident()
        self._check_second_emv()
        self._check_queue_upstream()
        self._check_junction()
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

    def _check_incident(self) -> None:
        """The incident fields: a few vehicles, a lane of this road, inside the segment."""
        n = self.incident_vehicles
        _check(isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= MAX_INCIDENT_VEHICLES,
               "incident_vehicles", f"an int in [0, {MAX_INCIDENT_VEHICLES}]", n)  # fmt: skip
        lane = self.incident_lane
        if lane is not None:
            many = isinstance(lane, (list, tuple))
            lanes = tuple(lane) if many else (lane,)
            ok = bool(lanes) and all(
                isinstance(x, int) and not isinstance(x, bool) and 0 <= x < self.lanes
                for x in lanes
            )
            _check(ok, "incident_lane",
                   f"None, an int in [0, {self.lanes - 1}] or a list of them", lane)  # fmt: skip
            if many:  # a list from YAML / JSON: one hashable, sorted, duplicate-free tuple
                object.__setattr__(self, "incident_lane", tuple(sorted(set(lanes))))
        lo, hi = self.incident_position
        first = INCIDENT_VEHICLE_LENGTH * n + INCIDENT_GAP * max(n - 1, 0)
        _check(lo >= first and hi <= self.road_length, "incident_position",
               f"a range within [{first:g}, road_length={self.road_length:g}] m (the stopped "
               "vehicles on the segment)", self.incident_position)  # fmt: skip
        if n:
            _check(self.lanes > 1, "incident_vehicles", "0 on a one-lane road", n)

    def _check_queue_upstream(self) -> None:
        """The upstream queue: a jam's, between the EMV and the segment."""
        q = self.queue_upstream
        _check(_is_number(q) and q >= 0, "queue_upstream", "a number of metres >= 0", q)
        if q > 0:
            _check(self.traffic == "jam", "queue_upstream", "0 unless traffic is 'jam'", q)
            tail = -(q + self.length_range[1] + self.min_gap)
            _check(self.emv_depart_pos <= tail, "emv_depart_pos",
                   f"<= {tail:g} m with queue_upstream {q:g} m (the EMV starts behind the "
                   "queue)", self.emv_depart_pos)  # fmt: skip

    def _check_junction(self) -> None:
        """The junction fields: a red time, a turn, pre-emption only at a junction."""
        lo, _ = self.signal_red
        _check(lo >= 0, "signal_red", "a range of seconds >= 0", self.signal_red)
        _check(self.emv_turn in (None, *EMV_TURNS), "emv_turn",
               f"None or one of {', '.join(EMV_TURNS)}", self.emv_turn)  # fmt: skip
        _check(_is_number(self.emv_red_speed) and self.emv_red_speed > 0, "emv_red_speed",
               "a speed > 0 m/s", self.emv_red_speed)  # fmt: skip
        d = self.preempt_distance
        _check(_is_number(d) and d >= 0, "preempt_distance", "a number of metres >= 0", d)
        if d > 0:
            _check(self.junction, "preempt_distance", "0 without a junction", d)
        if self.junction:  # one EMV, no incident: the combinations are not modelled yet
            _check(self.emv_count == 1, "emv_count", "1 with a junction", self.emv_count)
            _check(self.incident_vehicles == 0, "incident_vehicles", "0 with a junction",
                   self.incident_vehicles)  # fmt: skip

    @property
    def turn(self) -> int | None:
        """``emv_turn`` as -1 (right), 0 (straight), +1 (left); ``None`` when drawn."""
        return None if self.emv_turn is None else EMV_TURNS.index(self.emv_turn) - 1

    @property
    def upstream_vehicles_max(self) -> int:
        """Most vehicles the upstream queue can hold (``queue_upstream`` at the segment's
        per-lane spacing, ``sim.scenario``); 0 without one."""
        if not self.queue_upstream or not self.vehicles[1]:
            return 0
        per_lane = math.ceil(self.vehicles[1] / self.lanes)
        return self.lanes * (math.floor(self.queue_upstream * per_lane / self.road_length) + 1)

    def _check_second_emv(self) -> None:
        """One or two EMVs; the second one's start (its headway behind the first) on the
        upstream edge."""
        n = self.emv_count
        _check(n in (1, 2) and not isinstance(n, bool), "emv_count", "1 or 2", n)
        lo, hi = self.emv_headway
        _check(lo >= 0, "emv_headway", "a range of seconds >= 0", self.emv_headway)
        if n == 2:
            room = self.upstream_length - self.emv_length + self.emv_depart_pos
            _check(self.emv_speed * hi <= room, "emv_headway",
                   f"at most {room / self.emv_speed:.1f} s (the second EMV starts "
                   f"emv_speed x headway behind the first, on the {self.upstream_length:g} m "
                   "upstream edge: raise upstream_length)", self.emv_headway)  # fmt: skip

    @property
    def second_emv(self) -> bool:
        """Whether the scenario has a second EMV."""
        return self.emv_count == 2

    @property
    def capacity(self) -> int:
        """Most background vehicles that always fit: every lane packed with the longest ones."""
        per_lane = math.floor(self.road_length / (self.length_range[1] + self.min_gap))
        return per_lane * self.lanes

    @property
    def max_rows(self) -> int:
        """Most snapshot rows an episode can have: the background vehicles (with the
        upstream queue), the EMVs and the incident's stopped vehicles."""
        return (self.vehicles[1] + self.upstream_vehicles_max + self.emv_count
                + self.incident_vehicles)  # fmt: skip

    @property
    def uses_sublanes(self) -> bool:
        """Whether SUMO runs the sublane model (``sublane`` or SUMO's bluelight device)."""
        return self.sublane or self.bluelight

    @property
    def cv_speed_cap(self) -> float:
        """[m/s] The controlled CVs' top speed (``cv_max_speed`` or the speed limit)."""
        return self.speed_limit if self.cv_max_speed is None else float(self.cv_max_speed)

    @property
    def max_cvs(self) -> int:
        """Largest number of CVs any episode of this scenario can have."""
        return round((self.vehicles[1] + self.upstream_vehicles_max) * self.cv_rate[1])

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
        if "vehicles" in changes and "density" not in changes:
            data["density"] = None  # an explicit vehicle count replaces the density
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
