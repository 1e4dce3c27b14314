"""PettingZoo -> SuperSuit -> SB3 ``VecEnv``: one vector entry per agent slot, shared policy.

``pettingzoo_env_to_vec_env_v1`` turns the K agent slots of one env into K vector entries
(parameter sharing); ``concat_vec_envs_v1`` stacks ``n_envs`` copies, each copy in its
own process when ``n_cpus`` > 0. libsumo allows one simulation per process, so with the
libsumo backend several copies need one process each (``n_cpus == n_envs``).
"""

from __future__ import annotations

from typing import Any

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.sim.config import ConfigError


def make_vec_env(config: EnvConfig | None = None, n_envs: int = 1, n_cpus: int = 0, **kwargs: Any):
    """Build the flattened SB3 vector env (``n_envs * agent_slots`` entries).

    :param config: env configuration; flat ``kwargs`` override it
    :param n_envs: independent simulations
    :param n_cpus: worker processes (0: all in this process)
    """
    import supersuit as ss

    if n_envs < 1:
        raise ConfigError(f"n_envs must be an int >= 1, got {n_envs!r}")
    env = CorridorParallelEnv(config, **kwargs)
    if env.config.backend == "libsumo" and n_envs > 1 and n_cpus < n_envs:
        raise ConfigError(
            f"n_cpus must equal n_envs={n_envs} with the libsumo backend (one simulation per "
            f"process), got n_cpus={n_cpus}; or use backend='traci'"
        )
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=n_cpus, base_class="stable_baselines3")
