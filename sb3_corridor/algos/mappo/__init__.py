from sb3_corridor.algos.mappo.mappo import MAPPO

__all__ = ["MAPPO"]
