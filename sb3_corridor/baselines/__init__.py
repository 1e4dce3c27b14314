"""Non-learning reference policies: nocontrol, siren, bluelight, throttle, heuristic, empty."""

from sb3_corridor.baselines.heuristic import HeuristicPolicy, RescueLanePolicy
from sb3_corridor.baselines.registry import BASELINES, Baseline, get_baseline, is_baseline

__all__ = [
    "BASELINES",
    "Baseline",
    "HeuristicPolicy",
    "RescueLanePolicy",
    "get_baseline",
    "is_baseline",
]
