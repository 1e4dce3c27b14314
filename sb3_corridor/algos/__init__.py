"""Multi-agent algorithms on SB3: MAPPO (PPO), MAAC (recurrent actor-critic), QMIX, TRPO."""

from sb3_corridor.algos.maac import MAAC
from sb3_corridor.algos.mappo import MAPPO
from sb3_corridor.algos.qmix import QMIX
from sb3_corridor.algos.trpo import TRPO

__all__ = ["MAAC", "MAPPO", "QMIX", "TRPO"]
