"""Non-learning reference policies, by name.

=============  ===========================================================================
name           what it is
=============  ===========================================================================
``nocontrol``  every vehicle, CVs included, follows SUMO (Krauss + LC2013): the worst case
``bluelight``  SUMO's own rescue-lane device (``device.bluelight``) on the EMV, sublane
               model on; all vehicles follow SUMO
``heuristic``  :class:`~sb3_corridor.baselines.heuristic.HeuristicPolicy` drives the CVs
``empty``      the EMV alone on the road: the physical floor of T_EMV
=============  ===========================================================================

A baseline is a change to the environment configuration plus (optionally) an action rule;
the evaluation runs it through the same ``CorridorParallelEnv`` as a learned policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_corridor.baselines.heuristic import HeuristicPolicy
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig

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


BASELINES: dict[str, Baseline] = {
    b.name: b
    for b in (
        Baseline(
            "nocontrol", "all vehicles follow SUMO (no coordination)", lambda c: {"cv_mode": "sumo"}
        ),
        Baseline(
            "bluelight",
            "SUMO device.bluelight rescue lane (sublane model)",
            lambda c: {"cv_mode": "sumo", "bluelight": True},
        ),
        Baseline(
            "heuristic",
            "rule-based CVs: move over when safe, else slow and hold",
            lambda c: {},
            HeuristicPolicy().act,
        ),
        # keep the slot count of the user's scenario so observation shapes match
        Baseline(
            "empty",
            "EMV alone on the road: physical floor",
            lambda c: {"vehicles": (0, 0), "n_agent_slots": c.agent_slots},
        ),
    )
}


def get_baseline(name: str) -> Baseline:
    """Look up a baseline; unknown names raise ``KeyError`` listing the known ones."""
    try:
        return BASELINES[name]
    except KeyError:
        raise KeyError(f"unknown baseline {name!r}; choose from {', '.join(BASELINES)}") from None
