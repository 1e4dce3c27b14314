"""Multi-agent algorithms on SB3: MAPPO (PPO subclass)."""

from sb3_corridor.algos.mappo import MAPPO

__all__ = ["MAPPO"]
