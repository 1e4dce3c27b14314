"""Non-learning reference policies, by name.

=============  ===========================================================================
name           what it is
=============  ===========================================================================
``nocontrol``  every vehicle, CVs included, follows SUMO (Krauss + LC2013 / SL2015) and
               nobody reacts to the siren: the worst case
``siren``      every background vehicle is a human driver (CVs included) who complies with
               the siren with probability ``hv_compliance`` (``sim.siren``)
``bluelight``  SUMO's own rescue-lane device (``device.bluelight``) on the EMV, sublane
               model on; all vehicles follow SUMO and every one reacts (no compliance draw)
``throttle``   every CV commands full acceleration and keeps its lane and offset: the
               anti-gaming sentinel (on ``paper`` it removes most of the delay by
               outrunning the EMV; a benchmark where it does well is broken)
``heuristic``  rule-based CVs (:mod:`sb3_corridor.baselines.heuristic`): lane-based
               corridor, or a rescue lane with lateral moves under the sublane model
``informed``   the rule rescue lane that knows the scenario's variant: with an incident
               its corridor avoids the closed lane (``envs.maneuvers.corridor_boundary``);
               with two EMVs a CV the first has passed waits for the second; elsewhere it
               is ``heuristic``. The headroom of a variant is informed minus heuristic
``preempt``    signal pre-emption at a junction: the EMV's approach is given green once
               the EMV is within ``PREEMPT_DISTANCE`` of the stop line (``sim.signal``);
               the CVs follow ``heuristic`` (junction scenarios only)
``yield-always`` every CV holds the ``maneuver`` mode's "normal yield" towards the rule's
               corridor (between the leftmost lane and the rest) from the first step,
               whether an EMV comes or not: the corridor's constant sentinel (sublane
               scenarios only). A learned policy that equals it has learned a constant
``empty``      the EMV alone on the road: the physical floor of T_EMV
=============  ===========================================================================

HVs comply with the siren (``hv_compliance``) under every policy except ``nocontrol``
and ``bluelight``; learned policies run like ``heuristic`` and ``throttle``.

A baseline is a change to the environment configuration plus (optionally) an action rule;
the evaluation runs it through the same ``CorridorParallelEnv`` as a learned policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_corridor.baselines.heuristic import CorridorHeuristic, needs_lateral
from sb3_corridor.envs.actions import STRATEGIES
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import RescueLanePolicy
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ConfigError, ScenarioConfig

ActFn = Callable[[np.ndarray, ObservationLayout, ScenarioConfig], np.ndarray]


@dataclass(frozen=True)
class Baseline:
    """A named reference policy.

    :param name: registry key
    :param description: one line for tables and ``--help``
    :param overrides: env-config changes, computed from the user's config
    :param act: action rule on a batch of observations; ``None`` sends no command
    """

    name: str
    description: str
    overrides: Callable[[EnvConfig], dict[str, Any]]
    act: ActFn | None = None

    def env_config(self, config: EnvConfig) -> EnvConfig:
        """The configuration this baseline runs on, derived from ``config``."""
        changes = self.overrides(config)
        return config.replace(**changes) if changes else config


def _throttle(obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig) -> np.ndarray:
    """Full acceleration, no lane change (``control`` action mode)."""
    out = np.zeros((len(obs), 2), dtype=np.float32)
    out[:, 0] = scenario.cv_accel
    return out


def _yield_always(
    obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
) -> np.ndarray:
    """``maneuver`` mode: normal yield, corridor along the leftmost lane's right edge, no
    refinement, in every state (``envs.actions``)."""
    out = np.zeros((len(obs), 4), dtype=np.float32)
    out[:, 0] = STRATEGIES.index("normal_yield")
    out[:, 1] = max(scenario.lanes - 2, 0)
    return out


def _yield_always_overrides(config: EnvConfig) -> dict[str, Any]:
    if not config.scenario.uses_sublanes:
        raise ConfigError(
            "policy: yield-always needs the sublane model (a congested scenario): its "
            "manoeuvre is a lateral move to the lane's edge"
        )
    return {"action_mode": "maneuver"}


def _heuristic_overrides(config: EnvConfig) -> dict[str, Any]:
    return {"action_mode": "lateral"} if needs_lateral(config.scenario) else {}


PREEMPT_DISTANCE = 150.0  # [m] the ``preempt`` baseline's detection distance


def _preempt_overrides(config: EnvConfig) -> dict[str, Any]:
    if not config.scenario.junction:
        raise ConfigError("policy: preempt needs a junction (e.g. --scenario congested-junction)")
    return {**_heuristic_overrides(config), "preempt_distance": PREEMPT_DISTANCE}


BASELINES: dict[str, Baseline] = {
    b.name: b
    for b in (
        Baseline(
            "nocontrol",
            "all vehicles follow SUMO, nobody reacts to the siren",
            lambda c: {"cv_mode": "sumo", "hv_compliance": 0.0},
        ),
        Baseline(
            "siren",
            "every driver is human and complies with the siren with prob. hv_compliance",
            lambda c: {"cv_mode": "sumo"},
        ),
        Baseline(
            "bluelight",
            "SUMO device.bluelight rescue lane (sublane model), everyone reacts",
            lambda c: {"cv_mode": "sumo", "bluelight": True, "hv_compliance": 0.0},
        ),
        Baseline(
            "throttle",
            "every CV at full acceleration in its lane (anti-gaming sentinel)",
            lambda c: {"action_mode": "control"},
            _throttle,
        ),
        Baseline(
            "heuristic",
            "rule-based CVs: lane-based corridor, or a rescue lane with sublanes",
            _heuristic_overrides,
            CorridorHeuristic().act,
        ),
        Baseline(
            "informed",
            "the rule rescue lane that knows the variant (a closed lane, a second EMV)",
            _heuristic_overrides,
            CorridorHeuristic(rescue_lane=RescueLanePolicy(informed=True)).act,
        ),
        Baseline(
            "preempt",
            "the rule's CVs, and the EMV's approach given green once it is 150 m away",
            _preempt_overrides,
            CorridorHeuristic().act,
        ),
        Baseline(
            "yield-always",
            "every CV at the rule's rescue-lane edge from the first step (constant sentinel)",
            _yield_always_overrides,
            _yield_always,
        ),
        # keep the slot count of the user's scenario so observation shapes match
        Baseline(
            "empty",
            "EMV alone on the road: physical floor",
            lambda c: {"vehicles": (0, 0), "n_agent_slots": c.agent_slots},
        ),
    )
}


def split_options(policy: str) -> tuple[str, dict[str, Any]]:
    """``"heuristic{reaction_distance: 300}"`` -> ``("heuristic", {"reaction_distance":
    300})``; anything else (a name without options, a model path that happens to hold a
    brace) -> ``(policy, {})``. ``ValueError`` for a malformed mapping after a baseline's
    name."""
    name, brace, rest = policy.partition("{")
    if not brace or name.strip() not in BASELINES:
        return policy, {}
    return name.strip(), options_mapping(policy, brace + rest, "heuristic{reaction_distance: 300}")


def options_mapping(policy: str, text: str, example: str) -> dict[str, Any]:
    """The YAML mapping ``text`` (``{...}``) after a policy's name; ``ValueError`` naming
    ``policy`` and an ``example`` when it is not one (also a model's, ``saved.model_spec``)."""
    import yaml

    try:
        options = yaml.safe_load(text)
    except yaml.YAMLError:
        options = None
    if not isinstance(options, dict):
        raise ValueError(f"policy: {policy!r}: write the options as a mapping, e.g. '{example}'")
    return options


def is_baseline(policy: str) -> bool:
    """Whether ``policy`` names a baseline (with options or without)."""
    return split_options(policy)[0] in BASELINES


def get_baseline(name: str) -> Baseline:
    """Look up a baseline; unknown names raise ``KeyError`` listing the known ones.

    ``heuristic`` takes options: ``"heuristic{reaction_distance: 300, slow_distance:
    60}"`` is the rule with those constants (``CorridorHeuristic.with_options``; a bad
    option raises ``ValueError``)."""
    base, options = split_options(name)
    try:
        baseline = BASELINES[base]
    except KeyError:
        raise KeyError(f"unknown baseline {base!r}; choose from {', '.join(BASELINES)}") from None
    if not options:
        return baseline
    if base != "heuristic":
        raise ValueError(f"policy: only heuristic takes options, not {base!r}")
    rule = CorridorHeuristic.with_options(**options)
    return Baseline(name, baseline.description, baseline.overrides, rule.act)
