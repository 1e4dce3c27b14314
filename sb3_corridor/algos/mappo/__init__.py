from sb3_corridor.algos.buffers import GroupedRolloutBuffer
from sb3_corridor.algos.mappo.mappo import MAPPO

__all__ = ["MAPPO", "GroupedRolloutBuffer"]
