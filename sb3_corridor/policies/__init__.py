"""SB3 policy building blocks for the corridor observations."""

from sb3_corridor.policies.features import LocalObservationExtractor

__all__ = ["LocalObservationExtractor"]
