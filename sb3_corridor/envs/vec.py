"""PettingZoo -> SuperSuit -> SB3 ``VecEnv``: one vector entry per agent slot, shared policy.

``pettingzoo_env_to_vec_env_v1`` turns the K agent slots of one env into K vector entries
(parameter sharing); ``concat_vec_envs_v1`` stacks ``n_envs`` copies, each copy in its
own process when ``n_cpus`` > 0. libsumo allows one simulation per process, so with the
libsumo backend several copies need one process each (``n_cpus == n_envs``).

:class:`CorridorVecEnv` closes two gaps of SuperSuit 3.11's SB3 wrapper:

* its ``ConcatVecEnv`` has no ``seed()``, so ``PPO(..., seed=S)`` raises; here ``seed``
  is stored and applied at the next ``reset`` (SB3's own VecEnv contract; copy i gets
  ``S + i``);
* it sets ``terminal_observation`` but never ``TimeLimit.truncated``, so SB3 would not
  bootstrap the value at time-limit ends; here truncated-but-not-terminated entries get
  ``info["TimeLimit.truncated"] = True``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.sim.config import ConfigError


class CorridorVecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with working ``seed`` and ``TimeLimit.truncated``."""

    def __init__(self, venv, slots_per_env: int = 1) -> None:
        super().__init__(venv)
        self._pending_seed: int | None = None
        self.slots_per_env = slots_per_env  # consecutive vector entries of one simulation

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next ``reset`` (entry i of copy c is seeded through copy c's env)."""
        self._pending_seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        if seed is not None:
            self._pending_seed = seed
        seed, self._pending_seed = self._pending_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations

    def step_wait(self):
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        for i in np.flatnonzero(truncations & ~terminations):
            infos[i]["TimeLimit.truncated"] = True
        return observations, rewards, terminations | truncations, infos


def slots_per_env(env: Any) -> int:
    """Agent slots per env copy of a (possibly wrapped) ``CorridorVecEnv``; 1 if unknown."""
    while env is not None:
        if hasattr(env, "slots_per_env"):
            return int(env.slots_per_env)
        env = getattr(env, "venv", None)
    return 1


def make_vec_env(
    config: EnvConfig | None = None, n_envs: int = 1, n_cpus: int = 0, **kwargs: Any
) -> CorridorVecEnv:
    """Build the flattened SB3 vector env (``n_envs * agent_slots`` entries).

    :param config: env configuration; flat ``kwargs`` override it
    :param n_envs: independent simulations
    :param n_cpus: worker processes (0: all in this process)
    """
    import supersuit as ss

    if not isinstance(n_envs, int) or n_envs < 1:
        raise ConfigError(f"n_envs must be an int >= 1, got {n_envs!r}")
    env = CorridorParallelEnv(config, **kwargs)
    if env.config.backend == "libsumo" and n_envs > 1 and n_cpus < n_envs:
        raise ConfigError(
            f"n_cpus must equal n_envs={n_envs} with the libsumo backend (one simulation per "
            f"process), got n_cpus={n_cpus}; or use backend='traci'"
        )
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=n_cpus, base_class="gymnasium")
    return CorridorVecEnv(vec, slots_per_env=env.config.agent_slots)
