from sb3_corridor.algos.maac.maac import MAAC, ActiveRecurrentRolloutBuffer

__all__ = ["MAAC", "ActiveRecurrentRolloutBuffer"]
