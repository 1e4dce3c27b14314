"""A rule-based corridor policy, as a traffic engineer would write it.

It reads only each CV's own 19-d local observation (``envs.observation``), like a CV
that hears the EMV's V2X beacon and sees its four neighbours: a CV **ahead of the EMV, in
the EMV's lane, within** ``reaction_distance`` yields (``envs.maneuvers``: moves one lane
over as soon as the adjacent gap is safe, until then slows and holds); every other CV
keeps going at the normal traffic speed and never changes lane.

It is a fixed rule over the same two maneuvers as the env's ``yield`` action mode, i.e.
what a learned yield / no-yield policy (MAAC) can at least rediscover.

With the sublane model (the ``congested`` scenario) the rule forms a **rescue lane**
instead (:class:`RescueLanePolicy`, ``lateral`` action mode): a CV whose V2X information
puts the EMV behind it within ``reaction_distance`` moves to the edge of its lane away
from the corridor (the leftmost lane's CVs to the left edge, all others to the right) and
keeps following the traffic (full acceleration command, SUMO's car following caps it);
one still boxed in (not at its edge) when the EMV is within ``slow_distance`` slows
towards ``hold_speed``; once the EMV is ``resume_margin`` ahead it returns to the lane
centre. A CV without EMV information drives on. (That rule lives in
``envs.maneuvers``, next to the yield maneuvers: the residual action modes add to it.)
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from sb3_corridor.envs.maneuvers import LocalView, Maneuvers, RescueLanePolicy, in_yield_range
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig


@dataclass(frozen=True)
class HeuristicPolicy:
    """Move over when safe, else slow and hold; everyone else keeps going.

    :param reaction_distance: [m] react when the EMV is at most this far behind
    :param maneuvers: gap acceptance and speed rules
    """

    reaction_distance: float = 100.0
    maneuvers: Maneuvers = field(default_factory=Maneuvers)

    def act(
        self, obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
    ) -> np.ndarray:
        """Actions (n, 2) = [accel, lane] for a batch of observations (n, size)."""
        view = LocalView.decode(obs, layout, scenario)
        return self.maneuvers.commands(view, self.wants_yield(view, scenario), scenario)

    def wants_yield(self, view: LocalView, scenario: ScenarioConfig) -> np.ndarray:
        """Whether each CV yields under this rule: ahead of the EMV in its lane, close."""
        return in_yield_range(view, scenario, self.reaction_distance)


@dataclass(frozen=True)
class CorridorHeuristic:
    """The rule heuristic of a scenario: the rescue lane with sublanes, else lane-based."""

    lane_based: HeuristicPolicy = field(default_factory=HeuristicPolicy)
    rescue_lane: RescueLanePolicy = field(default_factory=RescueLanePolicy)

    def act(
        self, obs: np.ndarray, layout: ObservationLayout, scenario: ScenarioConfig
    ) -> np.ndarray:
        """Actions of the rule that fits ``scenario`` (see ``needs_lateral``)."""
        rule = self.rescue_lane if needs_lateral(scenario) else self.lane_based
        return rule.act(obs, layout, scenario)

    @classmethod
    def with_options(cls, **options: Any) -> CorridorHeuristic:
        """The heuristic with some constants changed: each option is a field of
        :class:`RescueLanePolicy` or :class:`HeuristicPolicy` (``reaction_distance`` sets
        both); ``ValueError`` naming the option for an unknown name or a non-number."""
        rules = {"rescue_lane": RescueLanePolicy(), "lane_based": HeuristicPolicy()}
        names = {
            key: {f.name for f in fields(rule) if f.name != "maneuvers"}
            for key, rule in rules.items()
        }
        known = sorted(names["rescue_lane"] | names["lane_based"])
        values = {}
        for option, value in options.items():
            if option not in known:
                raise ValueError(
                    f"policy: heuristic has no option {option!r}; options: {', '.join(known)}"
                )
            values[option] = _number(option, value)
        return cls(
            **{
                key: replace(rule, **{k: v for k, v in values.items() if k in names[key]})
                for key, rule in rules.items()
            }
        )


def _number(option: str, value: Any) -> float:
    """A finite number from an option value (YAML reads ``1e3`` as text: accepted too)."""
    try:
        number = float(value) if not isinstance(value, bool) else float("nan")
    except (TypeError, ValueError):
        number = float("nan")
    if not np.isfinite(number):
        raise ValueError(
            f"policy: heuristic option {option} must be a finite number, got {value!r}"
        )
    return number


def needs_lateral(scenario: ScenarioConfig) -> bool:
    """Whether the heuristic forms a rescue lane (``lateral`` action mode) here."""
    return scenario.sublane
