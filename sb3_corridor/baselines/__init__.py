"""Non-learning reference policies: nocontrol, bluelight, heuristic, empty."""

from sb3_corridor.baselines.heuristic import HeuristicPolicy
from sb3_corridor.baselines.registry import BASELINES, Baseline, get_baseline

__all__ = ["BASELINES", "Baseline", "HeuristicPolicy", "get_baseline"]
