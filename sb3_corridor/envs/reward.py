"""The paper's five-term team reward (Sec. III-D) and the corridor zone it relies on.

r_t = sum_k w_k r_k with, per step:

* ``emv_progress``       r1 = v_EMV / v_EMV_max                           (in [0, 1])
* ``corridor_clearance`` r2 = 1 - min(N_block, N_max) / N_max, N_max = 5  (in [0, 1])
* ``collision``          r3 = -10 if SUMO reported a collision this step, else 0
* ``traffic_efficiency`` r4 = mean CV speed / v_normal, v_normal = 4.5 m/s (0 without CVs)
* ``smoothness``         r5 = -0.1 * mean |a_CV|                           (0 without CVs)

Weights default to the paper's [5, 2, 1, 0.5, 0.2]; every raw term is reported in
``info["reward_terms"]``.

One more named term is paid **per slot** on top of the team reward (weight 0 by default,
so the paper's reward is unchanged):

* ``path_shaping``  F_i = gamma Phi_i(s') - Phi_i(s), Phi_i = -1 while CV i is in the
  EMV's path (:func:`path_potential`), 0 otherwise and once the episode terminates (at
  the time limit it keeps its value: the learner bootstraps the value of that state).

It is potential-based shaping (Ng et al. 1999): summed over an episode that terminates it
telescopes to -Phi_i(s_0) whatever the policy does (one cut at the time limit ends on
gamma^T Phi_i(s_T), which SB3's bootstrap of V(s_T) on ``TimeLimit.truncated`` carries on;
a potential forced to 0 there paid a CV still in the path +1 for the clock running out,
and the bootstrap counted it again), so it leaves the optimal policy unchanged while it
tells each CV, on the step it happens, that *it* left (+1) or entered (-gamma) the EMV's
path. A shared team reward cannot: every slot gets the same number, and with the
conjunctive payoff of a corridor a single CV's yield changes it little
(``reports/findings.md``). ``RewardConstants.shaping_gamma`` must be the algorithm's gamma:
training sets it so (``training.settings.shaping_kwargs``) unless the run names it.

The *corridor zone* is the stretch of the EMV's path from its front bumper to
``corridor_length`` (50 m) ahead, cut at the segment end; a background vehicle blocks it
when its front is ahead of the EMV's front, its rear is inside the stretch, and it is in
the path: in the EMV's lane (the paper), or, on the sublane model (``congested``), where
its width overlaps the EMV's at the EMV's lateral position. On the sublane model a rescue
lane opens inside the lanes, so lane membership would count a vehicle pressed to its lane
edge as blocking and r2 would not pay for the corridor at all; without sublanes every
vehicle is at its lane centre and the two tests agree. An incident's stopped vehicles block
it too (the reward's count; the episode metrics' leave them out, :func:`stopped_blockers`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from sb3_corridor.envs._kernels import step_statistics as _step_statistics
from sb3_corridor.sim.config import ConfigError, ScenarioConfig
from sb3_corridor.sim.simulation import Snapshot

TERMS = ("emv_progress", "corridor_clearance", "collision", "traffic_efficiency", "smoothness")
SLOT_TERMS = ("path_shaping",)  # per-slot terms, added to the team reward of each slot
ALL_TERMS = TERMS + SLOT_TERMS


@dataclass(frozen=True)
class RewardWeights:
    """Weight of each named reward term (paper default [5, 2, 1, 0.5, 0.2]; the per-slot
    ``path_shaping`` 0)."""

    emv_progress: float = 5.0
    corridor_clearance: float = 2.0
    collision: float = 1.0
    traffic_efficiency: float = 0.5
    smoothness: float = 0.2
    path_shaping: float = 0.0

    @classmethod
    def from_any(cls, value: Any) -> RewardWeights:
        """Build from ``None``, a ``RewardWeights``, a dict of term names, or a sequence of
        the 5 team weights (the paper's) or of all 6."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = set(value) - set(ALL_TERMS)
            if unknown:
                raise ConfigError(
                    f"reward_weights: unknown term(s) {sorted(unknown)}; known: {list(ALL_TERMS)}"
                )
            value = [value.get(term, getattr(cls, term)) for term in ALL_TERMS]
        try:
            values = [float(v) for v in value]
        except (TypeError, ValueError):
            raise ConfigError(
                f"reward_weights: expected 5 numbers or a dict, got {value!r}"
            ) from None
        if len(values) not in (len(TERMS), len(ALL_TERMS)):
            raise ConfigError(
                f"reward_weights: expected {len(TERMS)} weights {list(TERMS)} (or "
                f"{len(ALL_TERMS)} with {list(SLOT_TERMS)}), got {len(values)}"
            )
        return cls(*values)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class RewardConstants:
    """Normalisers of the reward terms (paper values; the fields after
    ``smoothness_scale`` are ours, their defaults leave the paper's reward as it was).

    :param corridor_margin: [m] lateral clearance added on each side of the EMV's width
        when ``corridor_clearance`` tests "in its path" on the sublane model. 0: the bodies
        overlap (the paper's reading); the EMV's own driver (``sim.emv_driver``) needs the
        scenario's ``min_gap_lat`` (0.3 m on ``congested``), so a vehicle 0.1 m clear of
        the EMV's body still stops it but did not count as blocking
    :param shaping_gamma: discount of the ``path_shaping`` potential; the algorithm's gamma
    """

    corridor_length: float = 50.0  # [m] corridor zone ahead of the EMV
    corridor_capacity: int = 5  # N_max
    collision_penalty: float = -10.0
    normal_speed: float = 4.5  # [m/s] v_normal
    smoothness_scale: float = 0.1
    corridor_margin: float = 0.0
    shaping_gamma: float = 0.99

    @classmethod
    def from_any(cls, value: Any) -> RewardConstants:
        """Build from ``None``, a ``RewardConstants`` or a dict of some of its fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        names = list(cls.__dataclass_fields__)
        if not isinstance(value, dict):
            raise ConfigError(f"reward_constants: expected a mapping of {names}, got {value!r}")
        unknown = set(value) - set(names)
        if unknown:
            raise ConfigError(
                f"reward_constants: unknown field(s) {sorted(unknown)}; known: {names}"
            )
        allowed = {  # (test, what is allowed)
            "corridor_length": (lambda v: v > 0, "a number > 0 [m]"),
            "corridor_capacity": (lambda v: v >= 1 and float(v).is_integer(), "an int >= 1"),
            "collision_penalty": (lambda v: v <= 0, "a number <= 0"),
            "normal_speed": (lambda v: v > 0, "a number > 0 [m/s]"),
            "smoothness_scale": (lambda v: v >= 0, "a number >= 0"),
            "corridor_margin": (lambda v: v >= 0, "a number >= 0 [m]"),
            "shaping_gamma": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
        }
        for key, v in value.items():
            test, what = allowed[key]
            number = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
            if not (number and test(v)):
                raise ConfigError(f"reward_constants: {key} must be {what}, got {v!r}")
        value = dict(value)
        if "corridor_capacity" in value:
            value["corridor_capacity"] = int(value["corridor_capacity"])
        return cls(**value)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


class StepStatistics(NamedTuple):
    """Per-step quantities shared by the reward and the episode metrics."""

    n_block: int  # background vehicles inside the corridor zone
    n_cv: int  # CVs still in the network
    mean_cv_speed: float  # [m/s] 0 without CVs
    mean_cv_abs_accel: float  # [m/s^2] 0 without CVs
    background_lag: float = 0.0  # sum of max(0, 1 - v / v_free) over background vehicles


def step_statistics(
    snap: Snapshot, scenario: ScenarioConfig, cv_rows: np.ndarray, corridor_length: float
) -> StepStatistics:
    """Corridor-zone occupancy, CV speed / acceleration means and the background
    vehicles' lag behind their free-flow speed, of one snapshot."""
    n_block, n_cv, v_sum, a_sum, lag = _step_statistics(
        snap.x, snap.length, snap.lane, snap.present, snap.speed, snap.accel,
        cv_rows, scenario.road_length, corridor_length, snap.free_speed,
        snap.y, snap.width, scenario.uses_sublanes,
    )  # fmt: skip
    if n_cv == 0:
        return StepStatistics(n_block, 0, 0.0, 0.0, lag)
    return StepStatistics(n_block, n_cv, v_sum / n_cv, a_sum / n_cv, lag)


def _zone_mask(
    snap: Snapshot, scenario: ScenarioConfig, corridor_length: float, margin: float
) -> np.ndarray:
    """Rows in the corridor zone and the EMV's path (the module doc's test), the EMV's
    own row excluded: on the sublane model the bodies overlap with ``margin`` [m] on each
    side of the EMV, without sublanes the vehicle is in the EMV's lane."""
    x_e = snap.x[0]
    end = min(x_e + corridor_length, scenario.road_length)
    inside = snap.present & (snap.x > x_e) & (snap.x - snap.length < end)
    if scenario.uses_sublanes:
        half = 0.5 * (snap.width + snap.width[0]) + margin
        inside &= np.abs(snap.y - snap.y[0]) < half
    else:
        inside &= snap.lane == snap.lane[0]
    inside[0] = False
    return inside


def corridor_blockers(
    snap: Snapshot, scenario: ScenarioConfig, corridor_length: float, margin: float
) -> int:
    """Background vehicles in the corridor zone with ``margin`` [m] of lateral clearance
    on each side of the EMV (sublane model; ``step_statistics``'s count is ``margin`` 0,
    and that count also feeds the episode metrics, which stay as they are). An
    incident's stopped vehicles are not counted here (:func:`stopped_blockers`)."""
    zone = _zone_mask(snap, scenario, corridor_length, margin)
    return int(np.count_nonzero(zone & (snap.free_speed > 0)))


def stopped_blockers(
    snap: Snapshot, scenario: ScenarioConfig, corridor_length: float, margin: float
) -> int:
    """An incident's stopped vehicles (free speed 0) in the corridor zone and the EMV's
    path. The episode metrics leave them out (no CV can clear them: ``T_corridor`` would
    wait for nothing), the reward counts them: a corridor that runs into the closed lane
    is blocked, and read as clear it paid ``corridor_clearance`` in full for the wrong
    side (issue 40, cause 4)."""
    zone = _zone_mask(snap, scenario, corridor_length, margin)
    return int(np.count_nonzero(zone & (snap.free_speed <= 0)))


def path_potential(snap: Snapshot, scenario: ScenarioConfig, rows: np.ndarray) -> np.ndarray:
    """Phi of ``path_shaping`` for the CVs in snapshot ``rows``: -1 where the CV is in the
    EMV's path by the EMV driver's own test (``sim.emv_driver.GapSeekingDriver``): its
    front ahead of the EMV's rear, its rear within ``emv_lookahead`` ahead of the EMV's
    front, and its body widened by ``min_gap_lat`` overlapping the EMV's at the EMV's
    lateral position; 0 elsewhere and for CVs gone. Without sublanes every vehicle keeps
    its lane centre, so this is "ahead in the EMV's lane" there."""
    rows = np.asarray(rows, dtype=int)
    x_e, len_e = snap.x[0], snap.length[0]
    x, rear = snap.x[rows], snap.x[rows] - snap.length[rows]
    ahead = (x > x_e - len_e) & (rear < x_e + scenario.emv_lookahead)
    if scenario.uses_sublanes:
        half = 0.5 * (snap.width[rows] + snap.width[0]) + scenario.min_gap_lat
        in_path = np.abs(snap.y[rows] - snap.y[0]) < half
    else:
        in_path = snap.lane[rows] == snap.lane[0]
    blocking = snap.present[rows] & snap.present[0] & ahead & in_path
    return -blocking.astype(float)


def reward_terms(
    snap: Snapshot, scenario: ScenarioConfig, consts: RewardConstants, stats: StepStatistics
) -> dict[str, float]:
    """The five raw team reward terms for the state after one step."""
    cap = consts.corridor_capacity
    n_block = stats.n_block
    margin = consts.corridor_margin if scenario.uses_sublanes else 0.0
    if margin > 0:
        n_block = corridor_blockers(snap, scenario, consts.corridor_length, margin)
    if scenario.incident_vehicles:
        n_block += stopped_blockers(snap, scenario, consts.corridor_length, margin)
    return {
        "emv_progress": float(snap.speed[0]) / scenario.emv_speed,
        "corridor_clearance": 1.0 - min(n_block, cap) / cap,
        "collision": consts.collision_penalty if snap.collisions else 0.0,
        "traffic_efficiency": stats.mean_cv_speed / consts.normal_speed,
        "smoothness": -consts.smoothness_scale * stats.mean_cv_abs_accel,
    }


CV_MEAN_TERMS = ("traffic_efficiency", "smoothness")  # team terms that are means over CVs


def own_cv_terms(
    snap: Snapshot, rows: np.ndarray, consts: RewardConstants
) -> dict[str, np.ndarray]:
    """Per CV row, its own value of each of :data:`CV_MEAN_TERMS` (``EnvConfig``'s
    ``cv_term_credit: own``): speed / ``normal_speed`` and ``-smoothness_scale |a|``.
    Their mean over the present rows is the team term of :func:`reward_terms`."""
    rows = np.asarray(rows, dtype=int)
    return {
        "traffic_efficiency": snap.speed[rows] / consts.normal_speed,
        "smoothness": -consts.smoothness_scale * np.abs(snap.accel[rows]),
    }


def team_reward(terms: dict[str, float], weights: RewardWeights) -> float:
    """Weighted sum of the named terms."""
    return float(sum(getattr(weights, name) * terms[name] for name in TERMS))
