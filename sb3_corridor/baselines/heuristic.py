"""A rule-based corridor policy, as a traffic engineer would write it.

It reads only each CV's own 19-d local observation (``envs.observation``), like a CV
that hears the EMV's V2X beacon and sees its four neighbours: a CV **ahead of the EMV, in
the EMV's lane, within** ``reaction_distance`` yields (``envs.maneuvers``: moves one lane
over as soon as the adjacent gap is safe, until then slows and holds); every other CV
keeps going at the normal traffic speed and never changes lane.

It is a fixed rule over the same two maneuvers as the env's ``yield`` action mode, i.e.
what a learned yield / no-yield policy (MAAC) can at least rediscover.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sb3_corridor.envs.maneuvers import LocalView, Maneuvers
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
        return (
            view.active
            & view.in_emv_lane
            & (view.emv_behind > 0)
            & (view.emv_behind <= self.reaction_distance)
            & (scenario.lanes > 1)
        )
