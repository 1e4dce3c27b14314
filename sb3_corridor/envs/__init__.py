"""PettingZoo / Gymnasium environments of the corridor scenario."""

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.envs.observation import ObservationLayout

__all__ = ["CorridorParallelEnv", "EnvConfig", "ObservationLayout"]
