"""Named scenario presets: the one place a scenario family is defined.

A preset is a flat mapping of env options (``EnvConfig.from_kwargs`` keys: scenario and
env fields side by side); ``EnvConfig.from_kwargs(scenario="congested", lanes=3)`` starts
from the preset and lets every other option override it. ``--scenario NAME`` on the CLIs
does the same.

``paper``
    The paper's scenario (Appendix B) and the field defaults: background traffic slow by
    *desire* (N(4.5, 1) m/s), an empty road beyond the segment, lane-based corridor, HVs
    that ignore the siren, exact knowledge of the EMV. A constant "full throttle" policy
    removes most of the avoidable delay there (``reports/benchmark.md``): it is kept for
    the paper's tables, not as a benchmark.
``congested`` (= ``congested-medium``), ``congested-light``, ``congested-heavy``
    Traffic slowed by traffic: every background vehicle wants the speed limit, the
    vehicles start as a queue over the segment and the 300 m downstream edge (same
    density), and a 200 m bottleneck edge after it (speed limit ``bottleneck_speed``)
    keeps the queue congested for the whole episode, so no vehicle leaves the segment
    faster than the traffic ahead lets it. Sublane model (0.25 m), vehicles 1.8 m wide,
    an EMV that steers into the freest lateral gap, human drivers that move to their lane
    edge on hearing the siren with probability 0.5, CVs that know the EMV from its V2X
    broadcasts only. The three density levels differ in density (vehicles per km and
    lane: 65-72.5 / 78-85 / 86-93, i.e. 26-29 / 31-34 / 34-37 vehicles on the default
    200 m x 2 lanes; ``density`` scales the count with ``lanes`` and ``road_length``) and
    bottleneck speed (the congested branch of the fundamental diagram; measured speeds and
    densities in ``docs/scenarios.md``).
``congested-incident``
    ``congested`` (medium) on three lanes with an incident: two stopped vehicles at the
    centre of one lane, drawn per episode, their front 120-170 m into the segment. Traffic
    merges past them (human drivers change lanes on their own; CVs keep theirs, as on
    ``congested``), every CV knows the incident's lane and position over V2X. The rule's
    corridor (between the leftmost lane and the rest) runs into the incident when the
    leftmost lane is the closed one; the ``informed`` baseline moves it to the open lanes.
``congested-2emv``
    ``congested`` (medium) with a second EMV (say a fire engine after an ambulance) 5-25 s
    behind the first, each in a lane drawn per episode. The rule's CVs return to their
    lane centre once the first EMV has passed them, closing the corridor in front of the
    second (SUMO's own rescue lane does the same, sumo #9494); the ``informed`` baseline
    reacts to the second EMV's V2X messages (the ``follower`` observation field) instead.
    ``t_emv`` is the pair's mean; each EMV's and the maximum are in the metrics.
``congested-junction``
    ``congested`` (medium) on three lanes whose segment ends at the stop line of a
    signalised junction (netconvert's own program), red for 10-40 s more at the start so a
    queue stands at it; the EMV goes straight on, left or right (drawn per episode, known to
    CVs over V2X, the signal over V2I: the ``junction`` observation field). A right turn
    leaves from the rightmost lane only, where the rule's corridor does not lead; the
    ``informed`` baseline opens it there, ``preempt`` gives the EMV's approach green.
``congested-mix``
    ``congested`` (medium) on three lanes, each episode one of the three variants above,
    drawn uniformly (``mixture``), with every variant's observation field in every episode
    (zeros where the episode lacks the variant: ``observe_variants``): one model for all
    three. A model trained on it runs on each variant's own preset with the same fields.
"""

from __future__ import annotations

from typing import Any

from sb3_corridor.sim.config import ConfigError

_CONGESTED: dict[str, Any] = {
    "traffic": "jam",
    "lanes": 2,
    "road_length": 200.0,
    "upstream_length": 100.0,
    "downstream_length": 300.0,
    "bottleneck_length": 200.0,
    "speed_mean": 4.5,
    "speed_std": 0.5,
    "speed_range": [3.0, 6.0],
    "position_noise": 1.0,
    "sublane": True,
    "lateral_resolution": 0.25,
    "vehicle_width": 1.8,
    "min_gap_lat": 0.3,
    # the human drivers keep SUMO's own 0.6 m: at 0.3 m SL2015 lets them pass a CV at the
    # far edge of their lane, bodies overlapping (reports/findings.md, "Phantom collisions")
    "hv_min_gap_lat": 0.6,
    "emv_lateral": "gap",
    "hv_compliance": 0.5,
    "siren_range": 25.0,
    "siren_reaction_time": 1.0,
    "v2x": True,
    "v2x_range": 300.0,
    "v2x_latency": 0.1,
    "v2x_loss": 0.0,
    "max_vehicles": 72,  # fits 3 lanes or a 400 m segment at the heavy level
}

# segment vehicles (2 lanes x 200 m) and bottleneck speed of each congestion level
DENSITY_LEVELS: dict[str, dict[str, Any]] = {
    "light": {"density": "65-72.5", "bottleneck_speed": 6.5, "speed_mean": 6.5,
              "speed_range": [5.0, 8.0]},
    "medium": {"density": "78-85", "bottleneck_speed": 5.0, "speed_mean": 5.0,
               "speed_range": [3.5, 6.5]},
    "heavy": {"density": "86-93", "bottleneck_speed": 3.5, "speed_mean": 3.5,
              "speed_range": [2.0, 5.0]},
}  # fmt: skip

# the paper's traffic levels (Sec. IV-A): background vehicles on the 200 m segment, and
# the CV share its curriculum stage of that level draws (Sec. III-E); the curriculum
# (envs.curriculum.PAPER_STAGES), the tables (experiments.tables) and the example
# presets zoo_configs/{simple,medium,complex}.yml (checked by a test) follow it
PAPER_LEVELS: dict[str, tuple[tuple[int, int], tuple[float, float]]] = {
    "light": ((6, 9), (0.67, 1.0)),
    "medium": ((9, 12), (0.33, 0.67)),
    "heavy": ((12, 18), (0.0, 0.33)),
}


def paper_vehicles(level: str) -> str:
    """The ``vehicles`` option of a paper traffic level, e.g. ``"9-12"``."""
    lo, hi = PAPER_LEVELS[level][0]
    return f"{lo}-{hi}"


# congested-incident: two stopped vehicles close one of three lanes 120-170 m into the
# segment (lane drawn per episode); every CV knows where over V2X (``incident`` field)
INCIDENT: dict[str, Any] = {"lanes": 3, "incident_vehicles": 2, "incident_lane": None,
                            "incident_position": [120.0, 170.0]}  # fmt: skip

# congested-2emv: a second EMV 5-25 s behind the first (both in lanes drawn per episode).
# The queue goes on 150 m upstream of the segment, ahead of the first EMV (at -165 m), so
# that the segment is still congested when the second comes (a closed queue's tail
# recedes at ~5 m/s); the upstream edge holds the second's start (12 m/s x 25 s behind)
SECOND_EMV: dict[str, Any] = {"emv_count": 2, "emv_headway": [5.0, 25.0],
                              "queue_upstream": 150.0, "emv_depart_pos": -165.0,
                              "upstream_length": 500.0}  # fmt: skip

# congested-junction: the segment's end is the stop line of a signalised junction (a
# cross street, SUMO's own program), red for 10-40 s more at t=0; the EMV goes straight,
# left or right (drawn per episode, known over V2X), background traffic straight on
JUNCTION: dict[str, Any] = {"lanes": 3, "junction": True, "signal_red": [10.0, 40.0]}

# what each name of ``EnvConfig.mixture`` changes on the mixture's own scenario
MIXTURE_VARIANTS: dict[str, dict[str, Any]] = {
    "plain": {},
    "incident": INCIDENT,
    "2emv": SECOND_EMV,
    "junction": JUNCTION,
}

# congested-mix: each episode one of the three variants, on three lanes
# (the second EMV's upstream queue on three lanes needs 92 vehicle rows and 90 CV slots)
MIXTURE: dict[str, Any] = {"lanes": 3, "mixture": ("incident", "2emv", "junction"),
                           "max_vehicles": 96}  # fmt: skip

SCENARIOS: dict[str, dict[str, Any]] = {
    "paper": {},
    "congested": {**_CONGESTED, **DENSITY_LEVELS["medium"]},
    **{f"congested-{k}": {**_CONGESTED, **v} for k, v in DENSITY_LEVELS.items()},
    "congested-incident": {**_CONGESTED, **DENSITY_LEVELS["medium"], **INCIDENT},
    "congested-2emv": {**_CONGESTED, **DENSITY_LEVELS["medium"], **SECOND_EMV},
    "congested-junction": {**_CONGESTED, **DENSITY_LEVELS["medium"], **JUNCTION},
    "congested-mix": {**_CONGESTED, **DENSITY_LEVELS["medium"], **MIXTURE},
}
# the scenario a tool uses when none is named (train, tune, evaluate, plot episode): the
# benchmark, where a learned policy has to form a rescue lane (a constant throttle does not
# do it); `paper` is kept for the paper's tables and named where it is meant
DEFAULT_SCENARIO = "congested"
# the scenario whose options are the env's own defaults (EnvConfig()): no preset applies
BASE_SCENARIO = "paper"


def scenario_options(name: str) -> dict[str, Any]:
    """The env options of preset ``name`` (a copy); unknown names are a ``ConfigError``."""
    try:
        return dict(SCENARIOS[name])
    except (KeyError, TypeError):
        raise ConfigError(f"scenario must be one of {', '.join(SCENARIOS)}, got {name!r}") from None
