"""Sample the initial state of one episode (paper Appendix B). Pure NumPy, no SUMO.

* N background vehicles evenly spaced along the segment (slot centres ``(k + 0.5) L / N``)
  plus N(0, ``position_noise``) noise; lanes uniform.
* Speeds N(4.5, 1) truncated to [2, 7] m/s; lengths N(4.5, 1) truncated to [2, 8] m
  (truncation by resampling, i.e. a true truncated normal).
* Overlaps are resolved per lane so that every bumper-to-bumper gap is at least
  ``min_gap``: a forward sweep pushes vehicles ahead, then a backward sweep pulls them
  back inside the segment. ``ScenarioConfig.capacity`` guarantees a feasible packing.

With ``traffic="jam"`` (the ``congested`` scenario) the vehicles form a queue instead:
the lanes get equal shares (the remainder to random lanes), each lane's vehicles are
evenly spaced at L / n_lane with a random phase plus the same position noise, and the
downstream edge is filled at the same per-lane spacing with *filler* vehicles (human
drivers that are not observed and never enter the segment), so the segment's traffic
cannot drive off into an empty road.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sb3_corridor.sim.config import INCIDENT_GAP, INCIDENT_VEHICLE_LENGTH, ScenarioConfig


@dataclass(frozen=True)
class EpisodeSpec:
    """Initial conditions of one episode; arrays are indexed by background vehicle.

    ``front`` is the front-bumper position in metres from the segment start.
    """

    front: np.ndarray  # [m] float, shape (N,)
    lane: np.ndarray  # int, shape (N,)
    speed: np.ndarray  # [m/s] initial and desired speed
    length: np.ndarray  # [m]
    is_cv: np.ndarray  # bool
    emv_lane: int
    cv_rate: float  # the rho drawn for this episode
    # filler vehicles on the downstream edge (``traffic="jam"``); front from segment start
    filler_front: np.ndarray = field(default_factory=lambda: np.zeros(0))
    filler_lane: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    filler_length: np.ndarray = field(default_factory=lambda: np.zeros(0))
    filler_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # one U(0, 1) draw per background vehicle: the driver complies with the siren when
    # it is below ``hv_compliance`` (so compliance is coupled across its values)
    compliance_draw: np.ndarray = field(default_factory=lambda: np.ones(0))
    # an incident (``incident_vehicles > 0``): the stopped vehicles' lane (-1: none) and
    # their front positions from the segment start, first (downstream) one first
    incident_lane: int = -1
    incident_front: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # a second EMV (``emv_count`` 2): its lane (-1: none) and how far behind the first
    # one's front its front starts [m]
    emv2_lane: int = -1
    emv2_behind: float = 0.0
    # a junction (``junction``): the EMV's turn (-1 right, 0 straight, +1 left) and the red
    # left on the segment's approach at t=0 [s] (NaN: no junction)
    emv_turn: int = 0
    red_remaining: float = float("nan")

    @property
    def n_vehicles(self) -> int:
        """Number of background vehicles."""
        return int(self.front.shape[0])

    @property
    def n_cvs(self) -> int:
        """Number of connected vehicles."""
        return int(self.is_cv.sum())


def truncated_normal(
    rng: np.random.Generator, mean: float, std: float, lo: float, hi: float, size: int
) -> np.ndarray:
    """Draw ``size`` samples of N(mean, std) restricted to [lo, hi] by rejection."""
    if std == 0.0 or lo == hi:
        return np.full(size, float(np.clip(mean, lo, hi)))
    out = rng.normal(mean, std, size)
    bad = (out < lo) | (out > hi)
    for _ in range(1000):
        if not bad.any():
            return out
        out[bad] = rng.normal(mean, std, int(bad.sum()))
        bad = (out < lo) | (out > hi)
    # the window holds almost no mass: fall back to clipping rather than looping forever
    return np.clip(out, lo, hi)


def resolve_overlaps(
    front: np.ndarray, lane: np.ndarray, length: np.ndarray, road_length: float, min_gap: float
) -> np.ndarray:
    """Shift front positions so vehicles in one lane keep ``min_gap`` and stay on the road.

    Vehicles keep their order within a lane. Assumes the lane's vehicles fit, i.e.
    ``sum(length) + (n - 1) * min_gap <= road_length``.
    """
    front = front.astype(float).copy()
    for ln in np.unique(lane):
        idx = np.flatnonzero(lane == ln)
        idx = idx[np.argsort(front[idx], kind="stable")]
        pos = front[idx]
        lens = length[idx]
        pos[0] = max(pos[0], lens[0])  # rear bumper not before the segment start
        for k in range(1, len(idx)):
            pos[k] = max(pos[k], pos[k - 1] + min_gap + lens[k])
        pos[-1] = min(pos[-1], road_length)
        for k in range(len(idx) - 2, -1, -1):
            pos[k] = min(pos[k], pos[k + 1] - lens[k + 1] - min_gap)
        front[idx] = pos
    return front


def _queue(
    cfg: ScenarioConfig, rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segment front positions and lanes of a jam of ``n`` vehicles, and the filler's
    (front, lane, length) over the downstream edge at the same per-lane spacing."""
    per_lane = np.full(cfg.lanes, n // cfg.lanes)
    per_lane[rng.choice(cfg.lanes, size=n % cfg.lanes, replace=False)] += 1
    front, lane, f_front, f_lane, up_front, up_lane = [], [], [], [], [], []
    for ln, count in enumerate(per_lane.tolist()):
        if count == 0:
            continue
        spacing = cfg.road_length / count
        phase = rng.uniform(0.0, spacing)
        front.append(phase + spacing * np.arange(count))
        lane.append(np.full(count, ln))
        n_fill = int(cfg.downstream_length // spacing)
        f_front.append(cfg.road_length + phase + spacing * np.arange(n_fill))
        f_lane.append(np.full(n_fill, ln))
        n_up = int((cfg.queue_upstream + phase) // spacing)  # the queue upstream, if any
        up_front.append(phase - spacing * np.arange(1, n_up + 1))
        up_lane.append(np.full(n_up, ln))
    order = rng.permutation(n)  # vehicle index order independent of the lane
    front_a = np.concatenate(front)[order] if front else np.zeros(0)
    lane_a = np.concatenate(lane)[order] if lane else np.zeros(0, dtype=int)
    f_front_a = np.concatenate(f_front) if f_front else np.zeros(0)
    f_lane_a = np.concatenate(f_lane) if f_lane else np.zeros(0, dtype=int)
    f_length = truncated_normal(rng, cfg.length_mean, cfg.length_std, *cfg.length_range,
                                len(f_front_a))  # fmt: skip
    f_front_a = cfg.road_length + resolve_overlaps(
        np.clip(f_front_a - cfg.road_length, 0.0, cfg.downstream_length), f_lane_a, f_length,
        cfg.downstream_length, cfg.min_gap,
    )  # fmt: skip
    n_up = sum(len(u) for u in up_front)
    if n_up:  # after the segment's vehicles, in an order of their own (drawn only here)
        up_order = rng.permutation(n_up)
        front_a = np.concatenate([front_a, np.concatenate(up_front)[up_order]])
        lane_a = np.concatenate([lane_a, np.concatenate(up_lane)[up_order]])
    return front_a, lane_a, f_front_a, f_lane_a, f_length


def sample_episode(cfg: ScenarioConfig, rng: np.random.Generator) -> EpisodeSpec:
    """Draw one episode's initial conditions from ``cfg`` with ``rng``."""
    n = int(rng.integers(cfg.vehicles[0], cfg.vehicles[1] + 1))
    rho = float(rng.uniform(*cfg.cv_rate)) if cfg.cv_rate[0] < cfg.cv_rate[1] else cfg.cv_rate[0]
    emv_lane = int(rng.integers(cfg.lanes)) if cfg.emv_lane is None else cfg.emv_lane
    if cfg.traffic == "jam":
        return _sample_jam(cfg, rng, n, rho, emv_lane)
    base = (np.arange(n) + 0.5) * cfg.road_length / max(n, 1)
    front = base + rng.normal(0.0, cfg.position_noise, n) if cfg.position_noise else base
    lane = rng.integers(cfg.lanes, size=n)
    return _vehicles(cfg, rng, front, lane, rho, emv_lane)


def _vehicles(
    cfg: ScenarioConfig,
    rng: np.random.Generator,
    front: np.ndarray,
    lane: np.ndarray,
    rho: float,
    emv_lane: int,
    n_upstream: int = 0,
    **filler: np.ndarray,
) -> EpisodeSpec:
    """Speeds, lengths, gap-resolved positions and the CV subset of the segment's vehicles
    at drawn ``front`` / ``lane`` (one draw order for both traffic modes)."""
    n = len(front)
    speed = truncated_normal(rng, cfg.speed_mean, cfg.speed_std, *cfg.speed_range, n)
    length = truncated_normal(rng, cfg.length_mean, cfg.length_std, *cfg.length_range, n)
    seg = np.arange(n) < n - n_upstream  # the last n_upstream queue on the upstream edge
    front = front.astype(float).copy()
    front[seg] = resolve_overlaps(
        np.clip(front[seg], 0.0, cfg.road_length), lane[seg], length[seg], cfg.road_length,
        cfg.min_gap,
    )  # fmt: skip
    if n_upstream:  # on [-queue_upstream, -min_gap]: a min gap to the segment's last car
        room = cfg.queue_upstream - cfg.min_gap
        up = ~seg
        front[up] = resolve_overlaps(
            np.clip(front[up] + cfg.queue_upstream, 0.0, room), lane[up], length[up], room,
            cfg.min_gap,
        ) - cfg.queue_upstream  # fmt: skip
    is_cv = np.zeros(n, dtype=bool)
    n_cv = min(n, round(rho * n))
    is_cv[rng.choice(n, size=n_cv, replace=False)] = True
    return EpisodeSpec(
        front=front,
        lane=lane.astype(int),
        speed=speed,
        length=length,
        is_cv=is_cv,
        emv_lane=emv_lane,
        cv_rate=rho,
        **filler,
    )


def _sample_jam(
    cfg: ScenarioConfig, rng: np.random.Generator, n: int, rho: float, emv_lane: int
) -> EpisodeSpec:
    """``sample_episode`` for ``traffic="jam"``: a queue over the segment and downstream
    (and ``queue_upstream`` metres of the upstream edge: those vehicles come last)."""
    front, lane, f_front, f_lane, f_length = _queue(cfg, rng, n)
    if cfg.position_noise:
        front = front + rng.normal(0.0, cfg.position_noise, len(front))
    f_speed = truncated_normal(rng, cfg.speed_mean, cfg.speed_std, *cfg.speed_range,
                               len(f_front))  # fmt: skip
    return _vehicles(
        cfg, rng, front, lane, rho, emv_lane, n_upstream=len(front) - n, filler_front=f_front,
        filler_lane=f_lane.astype(int), filler_length=f_length, filler_speed=f_speed,
    )  # fmt: skip


def sample_drivers(spec: EpisodeSpec, rng: np.random.Generator) -> EpisodeSpec:
    """``spec`` with one siren-compliance draw per background vehicle.

    Drawn from a generator of its own (the env seeds it from the episode's SUMO seed), so
    the paper scenario's episodes are the same draws as before compliance existed.
    """
    return replace(spec, compliance_draw=rng.uniform(size=spec.n_vehicles))


def draw_incident(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[int, np.ndarray] | None:
    """The incident of one episode: its lane and the front positions of its stopped
    vehicles (first, downstream one first); ``None`` and no draw without an incident.

    The env draws it first from the episode's generator, so the same seed puts the
    incident at the same place whatever the traffic (``empty``'s floor included).
    """
    n = cfg.incident_vehicles
    if n == 0:
        return None
    if cfg.incident_lane is None:
        lane = int(rng.integers(cfg.lanes))
    elif isinstance(cfg.incident_lane, tuple):  # one of the lanes listed, uniformly
        lane = cfg.incident_lane[int(rng.integers(len(cfg.incident_lane)))]
    else:
        lane = cfg.incident_lane
    first = float(rng.uniform(*cfg.incident_position))
    return lane, first - (INCIDENT_VEHICLE_LENGTH + INCIDENT_GAP) * np.arange(n)


def place_incident(
    spec: EpisodeSpec, cfg: ScenarioConfig, incident: tuple[int, np.ndarray] | None
) -> EpisodeSpec:
    """``spec`` with ``incident`` (:func:`draw_incident`) in it, or unchanged for ``None``.

    The stopped vehicles stand nose to tail at the centre of their lane. Background
    vehicles of that lane whose body (with ``min_gap``) overlaps theirs are left out of the
    episode: the incident has just happened where they would have been.
    """
    if incident is None:
        return spec
    lane, fronts = incident
    tail, head = fronts[-1] - INCIDENT_VEHICLE_LENGTH - cfg.min_gap, fronts[0] + cfg.min_gap
    rear = spec.front - spec.length
    keep = (spec.lane != lane) | (spec.front <= tail) | (rear >= head)
    per_vehicle = ("front", "lane", "speed", "length", "is_cv", "compliance_draw")
    changes = {k: getattr(spec, k)[keep] for k in per_vehicle if len(getattr(spec, k))}
    return replace(spec, **changes, incident_lane=lane, incident_front=fronts)


def draw_second_emv(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[int, float] | None:
    """The second EMV of one episode: its lane (uniform) and its start behind the first
    [m] (``emv_speed`` x a headway drawn from ``emv_headway``); ``None`` and no draw
    without one. Drawn first, like the incident, so ``empty``'s floor has the same EMVs."""
    if not cfg.second_emv:
        return None
    lane = int(rng.integers(cfg.lanes))
    return lane, cfg.emv_speed * float(rng.uniform(*cfg.emv_headway))


def draw_junction(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[int, float] | None:
    """The junction of one episode: the EMV's turn (``emv_turn``, else uniform over right,
    straight, left) and the red left on its approach at t=0 (uniform over
    ``signal_red``); ``None`` and no draw without a junction. Drawn first, like the
    incident, so ``empty``'s floor has the same turn and signal."""
    if not cfg.junction:
        return None
    turn = cfg.turn if cfg.turn is not None else int(rng.integers(3)) - 1
    return turn, float(rng.uniform(*cfg.signal_red))
