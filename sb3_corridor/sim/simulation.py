"""``CorridorSimulation``: the one object that owns a SUMO simulation.

It builds the network, starts SUMO once, and on every episode *reloads* it
(``simulation.load``, a few ms, no process restart) with a fresh ``--seed``, inserts
every vehicle of an :class:`~sb3_corridor.sim.scenario.EpisodeSpec` before the episode
clock starts, applies CV commands and reads the state through subscriptions.

Vehicle indexing used everywhere downstream: index 0 is the EMV, indices 1..N are the
background vehicles in :class:`EpisodeSpec` order, then a second EMV (``emv_count`` 2),
and an incident's stopped vehicles (``Snapshot.obstacle``) come last. With two EMVs row 0
is the one that matters now: the second takes it when the first has left the segment
(``CorridorSimulation.emv_rows``).

Control of connected vehicles (``cv_mode="controlled"``):

* acceleration command ``a`` in [-4, 4] m/s^2 -> ``vehicle.setSpeed(v + a * dt)``, the
  target clipped to [0, the vehicle's own max speed] (the speed limit; a controlled CV's
  desired speed is lifted to it, since SUMO caps setSpeed at the desired speed). SUMO's
  speed mode stays at its default (31: safe speed, max accel / decel, right of way all
  enforced), so a command can slow a vehicle or make it follow its leader but never makes
  it crash or exceed its cap. The explicit clip also guards against speed modes that
  disregard the max speed (mode 0: a test sets it and checks the cap still holds).
* lane command ``l`` in [-1, 1]: ``|l| > 0.5`` requests a change one lane left (l > 0,
  towards higher SUMO lane indices) or right, with lane-change mode 512 (no autonomous
  changes, TraCI requests still checked for safety by SUMO).

* lateral command ``lat`` in [-1, 1] (sublane model only): target lateral offset inside
  the current lane, ``lat`` x the room to the lane edge ((lane_width - width) / 2; > 0 is
  left), reached with ``changeSublane`` at SUMO's lateral speed; NaN keeps the offset.

* the safety layer (``cv_safety``, ``sim.safety``) caps a speed command behind a vehicle
  whose body overlaps the CV's (SL2015 misses overlaps under a sublane) and stops a
  lateral move ``min_gap_lat`` short of a vehicle beside it.

With ``cv_mode="sumo"`` CVs are left to SUMO exactly like human-driven vehicles (and
answer the siren like them, ``sim.siren``).

Per step, before SUMO advances, the complying human drivers react to the siren
(``sim.siren``) and the EMV steers into the freest lateral gap (``sim.emv_driver``) when
the scenario asks for them.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from sb3_corridor.sim.backend import (
    SumoConnection,
    SumoError,
    start_sumo,
    traci_constants,
    traci_errors,
)
from sb3_corridor.sim.collisions import LATERAL_WINDOW, collision_record
from sb3_corridor.sim.config import INCIDENT_VEHICLE_LENGTH, ScenarioConfig
from sb3_corridor.sim.emv_driver import TURN_DISTANCE, GapSeekingDriver
from sb3_corridor.sim.network import UPSTREAM_EDGE, build_network, emv_route_edges, route_edges
from sb3_corridor.sim.safety import lateral_room, speed_caps, turn_holds
from sb3_corridor.sim.scenario import EpisodeSpec
from sb3_corridor.sim.signal import ApproachSignal, turn_lanes
from sb3_corridor.sim.siren import SirenResponse

EMV_ID = "emv"
EMV2_ID = "emv2"  # the second EMV (``emv_count`` 2)
CV_MODES = ("controlled", "sumo")
LANE_CHANGE_MODE_TRACI_ONLY = 512  # no autonomous changes; TraCI requests safety-checked
LANE_COMMAND_THRESHOLD = 0.5
LATERAL_DEADBAND = 0.05  # [m] lateral offset errors below this are not corrected
EMV_MAX_SPEED_LAT = 1.5  # [m/s] the EMV's lateral speed (sublane model)
# SUMO's default speed mode (31) without bit 3, "regard right of way at intersections":
# at a junction the EMV does not wait for vehicles on links SUMO counts as its foes (with
# the sublane model a left turn from a rescue lane waited for the straight-on traffic
# beside it for the whole green: 42 s instead of 23 s in a measured episode); red lights
# stay its type's junction-model parameters' (``sim.signal``)
EMV_SPEED_MODE_JUNCTION = 23


class CollisionWarning(UserWarning):
    """SUMO reported a collision (``collision.action=warn``: vehicles are not teleported)."""


@dataclass
class Snapshot:
    """State of every vehicle after a step; arrays have shape (N + 1,), index 0 = EMV.

    Vehicles that already left the network have ``present == False`` and hold their
    last known values.
    """

    time: float  # [s] since the episode started (all vehicles inserted)
    x: np.ndarray  # [m] front bumper, longitudinal, 0 = segment start
    y: np.ndarray  # [m] lateral position of the centre from the road's right edge
    speed: np.ndarray  # [m/s]
    accel: np.ndarray  # [m/s^2]
    lane: np.ndarray  # int lane index, 0 = rightmost
    lat: np.ndarray  # [m] lateral offset from the lane centre (> 0 left; 0 without sublanes)
    length: np.ndarray  # [m]
    width: np.ndarray  # [m]
    free_speed: np.ndarray  # [m/s] desired speed (the reference of background delay)
    max_speed: np.ndarray  # [m/s] each vehicle's own cap
    present: np.ndarray  # bool
    is_cv: np.ndarray  # bool
    is_emv: np.ndarray  # bool
    # bool: an incident's stopped vehicle (the last rows; free_speed 0, never in the
    # background delay); all False without an incident
    obstacle: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    collisions: list[tuple[str, str]] = field(default_factory=list)
    # at a junction (``sim.signal``): the EMV's movement (0 red, 1 yellow, 2 green; -1 no
    # junction), seconds to the signal's next switch, and whether it is pre-empted now
    signal: int = -1
    signal_left: float = float("nan")
    preempted: bool = False


class CorridorSimulation:
    """Owns one SUMO simulation of the corridor scenario.

    :param config: scenario description (validated)
    :param backend: ``"auto"``, ``"libsumo"`` (one per process) or ``"traci"``
        (``sim.backend``)
    :param cv_mode: ``"controlled"`` (CVs obey commands) or ``"sumo"`` (CVs drive like HVs)
    """

    def __init__(
        self, config: ScenarioConfig, backend: str = "auto", cv_mode: str = "controlled"
    ) -> None:
        if cv_mode not in CV_MODES:
            raise ValueError(f"cv_mode must be one of {CV_MODES}, got {cv_mode!r}")
        self.config = config
        self.backend = backend
        self.cv_mode = cv_mode
        self._conn: SumoConnection | None = None
        self._net = str(build_network(config))
        self._tc = traci_constants()
        self._errors = traci_errors()
        self._vars = (
            self._tc.VAR_POSITION,
            self._tc.VAR_SPEED,
            self._tc.VAR_ACCELERATION,
            self._tc.VAR_LANE_INDEX,
        )
        if config.uses_sublanes:
            self._vars = (*self._vars, self._tc.VAR_LANEPOSITION_LAT)
        self._spec: EpisodeSpec | None = None
        self._siren: SirenResponse | None = None
        self._emv_drivers: list[GapSeekingDriver] = []  # one per EMV, in emv_rows order
        self._signal: ApproachSignal | None = None  # the junction's (``junction``)
        self._emv_rows: list[int] = [0]
        self._swapped = False
        self.swapped_now = False  # the first EMV left the segment this step (two EMVs)
        self._ids: list[str] = []
        self._cv_rows: np.ndarray = np.zeros(0, dtype=int)
        self._t0 = 0.0
        # this episode's collisions, the first report of each pair (``sim.collisions``)
        self.collision_log: list[dict] = []
        self._logged_pairs: set[tuple[str, str]] = set()
        # what a collision record says each side did before it: every vehicle's lateral
        # position over the last LATERAL_WINDOW seconds, each CV's last lateral or lane
        # command (episode time, NaN: none yet; kind "lateral" / "lane")
        self._y_hist: deque[np.ndarray] = deque()
        self._move_t: np.ndarray = np.zeros(0)
        self._move_kind: list[str] = []
        self._snap: Snapshot | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def api(self):
        """The TraCI domain API of the running simulation."""
        if self._conn is None:
            raise SumoError("the simulation is not running; call reset() first")
        return self._conn.api

    @property
    def connection(self) -> SumoConnection | None:
        """The running SUMO connection (``None`` before the first reset or after close)."""
        return self._conn

    def sumo_args(self, seed: int) -> list[str]:
        """SUMO command-line options for one episode (without the binary)."""
        cfg = self.config
        args = [
            "--net-file",
            self._net,
            "--step-length",
            str(cfg.step_length),
            "--begin",
            "0",
            "--seed",
            str(int(seed)),
            "--no-step-log",
            "true",
            "--duration-log.disable",
            "true",
            "--no-warnings",
            "true",
            "--collision.action",
            "warn",  # keep colliding vehicles in place, never teleport
            "--collision.mingap-factor",
            "0",  # a collision is a physical overlap
            "--collision.check-junctions",
            "true",
            "--time-to-teleport",
            "-1",  # no silent jam teleports either
            # Our sampler already guarantees non-overlapping positions; without this SUMO
            # delays a vehicle whose sampled speed is "unsafe" and inserts it lazily.
            "--insertion-checks",
            "none",
        ]
        if cfg.uses_sublanes:
            args += ["--lateral-resolution", str(cfg.lateral_resolution)]
        if cfg.bluelight:
            args += [
                "--device.bluelight.explicit",
                EMV_ID if not cfg.second_emv else f"{EMV_ID},{EMV2_ID}",
                "--device.bluelight.reactiondist",
                str(cfg.bluelight_reactiondist),
            ]
        return args + list(cfg.sumo_args)

    def close(self) -> None:
        """Stop SUMO (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    # ------------------------------------------------------------------ episode
    def reset(self, spec: EpisodeSpec, seed: int) -> Snapshot:
        """Start a new episode with initial conditions ``spec``; SUMO RNG seeded by ``seed``."""
        args = self.sumo_args(seed)
        try:
            if self._conn is None:
                self._conn = start_sumo(args, self.backend)
            else:
                self._conn.api.load(args)
            self._insert(spec)
        except self._errors as err:
            self._die()
            raise SumoError(f"SUMO failed while resetting the episode: {err}") from err
        return self._snap  # type: ignore[return-value]

    def _insert(self, spec: EpisodeSpec) -> None:
        cfg, api = self.config, self.api
        self._spec = spec
        self.collision_log, self._logged_pairs = [], set()
        self._y_hist = deque(maxlen=max(1, round(LATERAL_WINDOW / cfg.step_length)) + 1)
        edges = route_edges(cfg)
        api.route.add("r_bg", edges)
        api.route.add("r_emv", emv_route_edges(cfg, spec.emv_turn))
        api.route.add("r_fill", edges[1:])
        if cfg.queue_upstream > 0:
            api.route.add("r_up", [UPSTREAM_EDGE, *edges])
        vt = api.vehicletype
        vt.copy("DEFAULT_VEHTYPE", "hv")
        vt.setMaxSpeed("hv", cfg.speed_limit)
        vt.setImperfection("hv", cfg.hv_sigma)
        vt.setMinGap("hv", cfg.min_gap)
        if cfg.sublane:  # bluelight alone keeps SUMO's defaults (the paper's tables)
            vt.setWidth("hv", cfg.vehicle_width)
            vt.setMinGapLat("hv", cfg.min_gap_lat)
            vt.setMaxSpeedLat("hv", cfg.max_speed_lat)
        vt.copy("hv", "cv")
        if cfg.sublane and cfg.hv_min_gap_lat is not None:  # the humans' own, not the CVs'
            vt.setMinGapLat("hv", cfg.hv_min_gap_lat)
        vt.setAccel("cv", cfg.cv_accel)
        vt.setMaxSpeed("cv", cfg.cv_speed_cap)
        vt.setDecel("cv", cfg.cv_decel)
        vt.setColor("cv", (0, 120, 255, 255))
        vt.copy("DEFAULT_VEHTYPE", "emv")
        vt.setVehicleClass("emv", "emergency")
        vt.setShapeClass("emv", "emergency")
        vt.setMaxSpeed("emv", cfg.emv_speed)
        vt.setLength("emv", cfg.emv_length)
        vt.setWidth("emv", cfg.emv_width)
        vt.setMinGap("emv", cfg.min_gap)
        vt.setImperfection("emv", 0.0)
        vt.setColor("emv", (255, 0, 0, 255))
        if cfg.sublane:
            vt.setMinGapLat("emv", cfg.min_gap_lat)
            vt.setMaxSpeedLat("emv", EMV_MAX_SPEED_LAT)
        if cfg.emv_lateral == "gap":
            vt.setLateralAlignment("emv", "arbitrary")
        if cfg.junction:  # crosses a red light, at most this fast (``sim.signal``)
            vt.setParameter("emv", "junctionModel.jmDriveAfterRedTime", "1e9")
            vt.setParameter("emv", "junctionModel.jmDriveRedSpeed", str(cfg.emv_red_speed))
        veh = api.vehicle
        emv_pos = cfg.upstream_length + cfg.emv_depart_pos  # position on the upstream edge
        veh.add(
            EMV_ID,
            "r_emv",
            typeID="emv",
            depart="now",
            departLane=str(spec.emv_lane),
            departPos=f"{emv_pos:.3f}",
            departSpeed=f"{cfg.emv_depart_speed:.3f}",
        )
        veh.setSpeedFactor(EMV_ID, cfg.emv_speed / cfg.speed_limit)
        if cfg.junction:  # an EMV with its siren on has the right of way at the junction
            veh.setSpeedMode(EMV_ID, EMV_SPEED_MODE_JUNCTION)
        jam = cfg.traffic == "jam"
        ids = [EMV_ID]
        for k in range(spec.n_vehicles):
            vid = f"v{k}"
            up = spec.front[k] < 0  # in the queue on the upstream edge (queue_upstream)
            veh.add(
                vid,
                "r_up" if up else "r_bg",
                typeID="cv" if spec.is_cv[k] else "hv",
                depart="now",
                departLane=str(int(spec.lane[k])),
                departPos=f"{spec.front[k] + (cfg.upstream_length if up else 0.0):.3f}",
                departSpeed=f"{spec.speed[k]:.3f}",
            )
            veh.setLength(vid, float(spec.length[k]))
            if not spec.is_cv[k]:
                self._human_driver(vid)
            # desired speed = sampled initial speed (see ScenarioConfig docstring); in a
            # jam everyone wants the limit and the queue ahead slows them down
            veh.setSpeedFactor(vid, 1.0 if jam else float(spec.speed[k]) / cfg.speed_limit)
            ids.append(vid)
        for k in range(len(spec.filler_front)):
            fid = f"f{k}"
            veh.add(
                fid,
                "r_fill",
                typeID="hv",
                depart="now",
                departLane=str(int(spec.filler_lane[k])),
                departPos=f"{spec.filler_front[k] - cfg.road_length:.3f}",
                departSpeed=f"{spec.filler_speed[k]:.3f}",
            )
            veh.setLength(fid, float(spec.filler_length[k]))
            veh.setSpeedFactor(fid, 1.0)
            self._human_driver(fid)
        n_bg = len(ids)  # the EMV and the background vehicles
        if spec.emv2_lane >= 0:
            veh.add(EMV2_ID, "r_emv", typeID="emv", depart="now",
                    departLane=str(spec.emv2_lane),
                    departPos=f"{emv_pos - spec.emv2_behind:.3f}",
                    departSpeed=f"{cfg.emv_depart_speed:.3f}")  # fmt: skip
            veh.setSpeedFactor(EMV2_ID, cfg.emv_speed / cfg.speed_limit)
            ids.append(EMV2_ID)
        n_emv2 = len(ids) - n_bg
        if len(spec.incident_front):
            vt.copy("hv", "blocker")
            vt.setColor("blocker", (255, 140, 0, 255))
            vt.setLength("blocker", INCIDENT_VEHICLE_LENGTH)
        for k, front in enumerate(spec.incident_front.tolist()):
            xid = f"x{k}"
            veh.add(xid, "r_bg", typeID="blocker", depart="now",
                    departLane=str(spec.incident_lane), departPos=f"{front:.3f}",
                    departSpeed="0")  # fmt: skip
            veh.setSpeed(xid, 0.0)  # stays stopped for the whole episode
            veh.setLaneChangeMode(xid, 0)
            ids.append(xid)
        self._ids = ids
        n = len(ids)
        api.simulation.step()
        missing = set(ids) - set(veh.getIDList())
        missing |= {f"f{k}" for k in range(len(spec.filler_front))} - set(veh.getIDList())
        if missing:
            raise SumoError(f"SUMO did not insert vehicles {sorted(missing)} at t=0")
        for vid in ids:
            veh.subscribe(vid, self._vars)
        self._cv_rows = 1 + np.flatnonzero(spec.is_cv)
        if self.cv_mode == "controlled":
            for row in self._cv_rows:
                veh.setLaneChangeMode(ids[row], LANE_CHANGE_MODE_TRACI_ONLY)
                # SUMO caps setSpeed at the *desired* speed (speedFactor x limit); a controlled
                # CV may use the whole speed limit, so lift its desired speed to the limit.
                veh.setSpeedFactor(ids[row], 1.0)
        self._t0 = api.simulation.getTime()
        # rows: the EMV, the background vehicles, the second EMV, the incident's vehicles
        n_x = n - n_bg - n_emv2
        self._emv_rows = [0, n_bg][: 1 + n_emv2]
        self._swapped = self.swapped_now = False
        length = np.concatenate([[cfg.emv_length], spec.length, np.full(n_emv2, cfg.emv_length),
                                 np.full(n_x, INCIDENT_VEHICLE_LENGTH)])  # fmt: skip
        max_speed = np.concatenate(
            [[cfg.emv_speed], np.where(spec.is_cv, cfg.cv_speed_cap, cfg.speed_limit),
             np.full(n_emv2, cfg.emv_speed), np.zeros(n_x)]
        )  # fmt: skip
        is_emv = np.zeros(n, dtype=bool)
        is_emv[self._emv_rows] = True
        obstacle = np.zeros(n, dtype=bool)
        obstacle[n_bg + n_emv2 :] = True
        width = np.full(n, cfg.vehicle_width)
        width[self._emv_rows] = cfg.emv_width
        # free speed 0: not background traffic (the second EMV, the incident's vehicles)
        free_speed = np.concatenate(
            [[cfg.emv_speed], np.full(n_bg - 1, cfg.speed_limit) if jam else spec.speed,
             np.zeros(n_emv2 + n_x)]
        )  # fmt: skip
        nb = n_bg - 1
        human = ~spec.is_cv if self.cv_mode == "controlled" else np.ones(nb, dtype=bool)
        draws = spec.compliance_draw if len(spec.compliance_draw) else np.ones(nb)
        complying = 1 + np.flatnonzero(human & (draws < cfg.hv_compliance))
        self._siren = SirenResponse(cfg, complying) if len(complying) else None
        gap = cfg.emv_lateral == "gap"
        self._emv_drivers = [GapSeekingDriver(cfg) for _ in self._emv_rows] if gap else []
        self._signal = None
        if cfg.junction:
            lanes = turn_lanes(api, cfg, spec.emv_turn)
            self._signal = ApproachSignal(api, cfg, lanes[0], spec.emv_turn)
            self._signal.start(spec.red_remaining)
            holds = cfg.cv_safety and self.cv_mode == "controlled"  # (sim.safety.turn_holds)
            for driver in self._emv_drivers:  # keep to the lanes it can turn from
                driver.turn_lanes, driver.turn, driver.cvs_hold = lanes, spec.emv_turn, holds
        self._snap = Snapshot(
            time=0.0,
            x=np.zeros(n),
            y=np.zeros(n),
            speed=np.zeros(n),
            accel=np.zeros(n),
            lane=np.zeros(n, dtype=int),
            lat=np.zeros(n),
            length=length,
            width=width,
            free_speed=free_speed,
            max_speed=max_speed,
            present=np.ones(n, dtype=bool),
            is_cv=np.concatenate([[False], spec.is_cv, np.zeros(n_emv2 + n_x, dtype=bool)]),
            is_emv=is_emv,
            obstacle=obstacle,
        )
        self._move_t, self._move_kind = np.full(n, np.nan), [""] * n
        self._read_state()

    def _read_state(self) -> None:
        """Refresh the snapshot from this step's subscription results (one API call)."""
        snap = self._snap
        results = self.api.vehicle.getAllSubscriptionResults()
        pos_v, spd_v, acc_v, lane_v = self._vars[:4]
        lat_v = self._vars[4] if len(self._vars) > 4 else None
        lat = snap.lat
        y_off = self.config.lanes * self.config.lane_width  # lane 0's right edge is at -y_off
        x, y, speed, accel, lane, present = (
            snap.x,
            snap.y,
            snap.speed,
            snap.accel,
            snap.lane,
            snap.present,
        )
        for row, vid in enumerate(self._ids):
            res = results.get(vid)
            if res is None:
                present[row] = False
                continue
            px, py = res[pos_v]
            x[row] = px
            y[row] = py + y_off
            speed[row] = res[spd_v]
            accel[row] = res[acc_v]
            lane[row] = res[lane_v]
            if lat_v is not None:
                lat[row] = res[lat_v]
        snap.time = self.api.simulation.getTime() - self._t0
        if self._signal is not None:
            snap.signal, snap.signal_left = self._signal.read()
            snap.preempted = self._signal.preempted
        self._y_hist.append(y.copy())
        collisions = self.api.simulation.getCollisions()
        snap.collisions = [(c.collider, c.victim) for c in collisions]
        for c in collisions:
            if (c.collider, c.victim) not in self._logged_pairs:
                self._logged_pairs.add((c.collider, c.victim))
                self.collision_log.append(
                    collision_record(self.api, c, snap.time, self._collision_context(c))
                )
        for collider, victim in snap.collisions:
            warnings.warn(
                f"collision at t={snap.time:.1f}s: {collider} hit {victim}",
                CollisionWarning,
                stacklevel=3,
            )

    def _collision_context(self, c) -> dict:
        """Per side of collision ``c``: its lateral move over the last LATERAL_WINDOW
        seconds (m, > 0 left), the lateral gap between the two bodies (m, < 0: they
        overlap) and, for a CV, its last lateral or lane command."""
        snap, out = self._snap, {}
        rows = {vid: self._ids.index(vid) for vid in (c.collider, c.victim) if vid in self._ids}
        if len(rows) < 2:  # a vehicle that is not ours (none so far): nothing to add
            return out
        a, b = rows[c.collider], rows[c.victim]
        gap = abs(snap.y[a] - snap.y[b]) - (snap.width[a] + snap.width[b]) / 2
        old, out["lateral_gap"] = self._y_hist[0], round(float(gap), 3)
        for role, row in (("collider", a), ("victim", b)):
            side: dict = {"moved_lat": round(float(snap.y[row] - old[row]), 3)}
            if self._move_kind[row]:
                side["command"] = {"kind": self._move_kind[row],
                                   "t": round(float(self._move_t[row]), 2)}  # fmt: skip
            out[role] = side
        return out

    @property
    def cv_rows(self) -> np.ndarray:
        """Snapshot rows of this episode's CVs, in agent-slot order."""
        return self._cv_rows

    @property
    def snapshot(self) -> Snapshot:
        """The state after the last reset / step."""
        if self._snap is None:
            raise SumoError("no episode is running; call reset() first")
        return self._snap

    def step(
        self,
        accel: np.ndarray | None = None,
        lane_cmd: np.ndarray | None = None,
        active: np.ndarray | None = None,
        lat_cmd: np.ndarray | None = None,
    ) -> Snapshot:
        """Apply CV commands (one row per CV, see ``cv_rows``) and advance one step.

        :param accel: [m/s^2] acceleration commands, clipped to [-cv_decel, cv_accel]
        :param lane_cmd: lane commands in [-1, 1]
        :param active: bool mask of CVs whose command is applied (default: all present)
        :param lat_cmd: lateral offset commands in [-1, 1] (sublane model only)
        """
        snap = self.snapshot
        try:
            if self.cv_mode == "controlled" and accel is not None and len(self._cv_rows):
                self._apply(snap, accel, lane_cmd, active, lat_cmd)
            rows = tuple(self._emv_rows)
            if self._siren is not None:
                self._siren.step(self.api, self._ids, snap, rows)
            if self._signal is not None and self.config.preempt_distance > 0:
                self._signal.preempt(float(snap.x[0]), bool(snap.present[0]))
            for driver, row in zip(self._emv_drivers, rows, strict=False):  # [] w/o "gap"
                if snap.present[row]:
                    driver.step(self.api, self._ids[row], snap, row)
            self.api.simulation.step()
            self._read_state()
            self._lead_swap(snap)
        except self._errors as err:
            self._die()
            raise SumoError(
                f"SUMO died during the episode at t={snap.time:.1f}s ({err}); "
                "call reset() to start a fresh simulation"
            ) from err
        return snap

    @property
    def emv_rows(self) -> tuple[int, ...]:
        """Snapshot row of each EMV, the first one first: ``(0,)`` with one EMV; with two
        ``(0, r)`` until the first leaves the segment, ``(r, 0)`` after."""
        return tuple(self._emv_rows)

    def _lead_swap(self, snap: Snapshot) -> None:
        """Row 0 is the EMV that matters now: once the first EMV has left the segment (or
        the network), the second one takes row 0 and the first its row, in the snapshot
        and in every per-row list, so that observations, rewards, V2X and the siren follow
        the EMV still to come. ``swapped_now`` is True for the step it happens."""
        self.swapped_now = False
        if self._swapped or len(self._emv_rows) < 2:
            return
        r = self._emv_rows[1]
        if not (snap.x[0] >= self.config.road_length or not snap.present[0]):
            return
        for arr in (snap.x, snap.y, snap.speed, snap.accel, snap.lane, snap.lat, snap.present,
                    self._move_t, *self._y_hist):  # fmt: skip
            arr[[0, r]] = arr[[r, 0]]
        self._move_kind[0], self._move_kind[r] = self._move_kind[r], self._move_kind[0]
        self._ids[0], self._ids[r] = self._ids[r], self._ids[0]
        self._emv_rows = [r, 0]  # the drivers stay in EMV order, as emv_rows
        self._swapped = self.swapped_now = True

    def _human_driver(self, vid: str) -> None:
        """Per-vehicle lane-change parameters of a human driver just added (TraCI sets
        SL2015's parameters per vehicle, not per type)."""
        if self.config.hv_speed_gain is not None:
            self.api.vehicle.setParameter(
                vid, "laneChangeModel.lcSpeedGain", str(self.config.hv_speed_gain)
            )

    def _apply(
        self,
        snap: Snapshot,
        accel: np.ndarray,
        lane_cmd: np.ndarray | None,
        active: np.ndarray | None,
        lat_cmd: np.ndarray | None = None,
    ) -> None:
        # A plain loop: with at most a few dozen CVs it beats ~15 tiny NumPy calls.
        cfg = self.config
        room = (cfg.lane_width - cfg.vehicle_width) / 2  # lateral offset range
        lo, hi, dt, lanes = -cfg.cv_decel, cfg.cv_accel, cfg.step_length, cfg.lanes
        veh = self.api.vehicle
        ids, present, speed, vmax, lane = (
            self._ids,
            snap.present,
            snap.speed,
            snap.max_speed,
            snap.lane,
        )
        acc_list = np.asarray(accel, dtype=float).tolist()
        lane_list = None if lane_cmd is None else np.asarray(lane_cmd, dtype=float).tolist()
        act_list = None if active is None else np.asarray(active, dtype=bool).tolist()
        lateral = lat_cmd is not None and cfg.uses_sublanes
        lat_list = np.asarray(lat_cmd, dtype=float).tolist() if lateral else None
        safe = cfg.cv_safety
        caps = None
        if safe:  # each vehicle's lateral band over the collision window counts
            hist = np.stack(self._y_hist)
            caps = speed_caps(snap.x, snap.y, speed, snap.length, snap.width, present,
                              self._cv_rows, cfg.cv_decel, dt, cfg.min_gap,
                              hist.min(axis=0), hist.max(axis=0))  # fmt: skip
            # CVs behind the EMV on its turn side stay there once it is in its turn lane;
            # before, they must pass to make room for it to get there (held behind it, an
            # EMV in the wrong lane waited at the stop line for the CVs it held)
            driver = self._emv_drivers[0] if self._emv_drivers else None
            if driver is not None and driver.in_turn_lanes(snap, 0):
                holds = turn_holds(
                    snap.x,
                    snap.y,
                    speed,
                    snap.length,
                    present,
                    self._cv_rows,
                    0,
                    driver.turn,
                    cfg.road_length,
                    cfg.cv_decel,
                    dt,
                    cfg.min_gap,
                    TURN_DISTANCE,
                )
                caps = np.minimum(caps, holds)  # fmt: skip
            caps = caps.tolist()
        for k, row in enumerate(self._cv_rows.tolist()):
            if not present[row] or (act_list is not None and not act_list[k]):
                continue
            a = acc_list[k]
            if a == a:  # NaN = no speed command for this CV this step
                target = speed[row] + min(max(a, lo), hi) * dt
                if caps is not None and target > caps[k]:
                    target = caps[k]  # the safety layer (sim.safety.speed_caps)
                veh.setSpeed(ids[row], min(max(target, 0.0), vmax[row]))
            cmd = lane_list[k] if lane_list is not None else 0.0  # NaN: no lane change
            if cmd > LANE_COMMAND_THRESHOLD or cmd < -LANE_COMMAND_THRESHOLD:
                target_lane = int(lane[row]) + (1 if cmd > 0 else -1)
                if 0 <= target_lane < lanes:
                    veh.changeLane(ids[row], target_lane, dt)
                    self._move_t[row], self._move_kind[row] = snap.time, "lane"
                continue  # a lane change this step takes precedence over a lateral move
            if lat_list is not None and lat_list[k] == lat_list[k]:  # NaN keeps the offset
                err = min(max(lat_list[k], -1.0), 1.0) * room - snap.lat[row]
                clamped = False
                if abs(err) > LATERAL_DEADBAND and safe:  # (sim.safety.lateral_room)
                    free = lateral_room(snap.x, snap.y, snap.length, snap.width, present,
                                        row, err, cfg.min_gap_lat)  # fmt: skip
                    if abs(err) > free:
                        err, clamped = math.copysign(free, err), True
                # a clamped move is sent even when short: SUMO would otherwise go on with
                # the last request's (sim.emv_driver says the same of the EMV's)
                if abs(err) > LATERAL_DEADBAND or clamped:
                    veh.changeSublane(ids[row], err)
                    self._move_t[row], self._move_kind[row] = snap.time, "lateral"

    def _die(self) -> None:
        """Forget a SUMO that failed so the next reset starts a fresh one."""
        conn, self._conn, self._snap = self._conn, None, None
        if conn is not None:
            conn.close()


def interpolate_crossing(t0: float, x0: float, t1: float, x1: float, line: float) -> float:
    """Time at which a front bumper moving from ``x0`` (t0) to ``x1`` (t1) passes ``line``."""
    if x1 == x0:
        return t1
    frac = (line - x0) / (x1 - x0)
    return t0 + (t1 - t0) * min(max(frac, 0.0), 1.0) if math.isfinite(frac) else t1
