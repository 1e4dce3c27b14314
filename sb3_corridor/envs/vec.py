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
  ``info["TimeLimit.truncated"] = True``;
* a simulation process that dies (a signal, a segfault of SUMO, a libsumo error) ends its
  ``ProcConcatVec`` with a ``BrokenPipeError``; here the simulations are started again
  (:class:`WorkerRestarts`: every copy, from a fresh reset) and the step returns the new
  episodes' first observations with every entry done (reward 0, ``t_emv`` NaN,
  ``info["worker_restart"]``), so the training goes on from the next episode, as RLlib's
  ``restart_failed_env_runners`` does. Past ``WorkerRestarts.limit`` restarts within
  ``window_s`` the step raises :class:`WorkerFailure` (one line naming ``--resume``).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.sim.config import ConfigError


class WorkerFailure(RuntimeError):
    """Simulation processes died more often than :class:`WorkerRestarts` allows."""


def _is_worker_death(err: BaseException) -> bool:
    """A dead simulation process (its pipe) or an error of SUMO itself (traci / libsumo)."""
    if isinstance(err, (EOFError, BrokenPipeError, ConnectionError)):
        return True
    return type(err).__module__.split(".")[0] in ("traci", "libsumo")


@dataclass
class WorkerRestarts:
    """How often the simulations may be restarted: at most ``limit`` times within any
    ``window_s`` seconds (the run setting ``worker_restarts``; ``limit`` 0: never)."""

    limit: int = 5
    window_s: float = 3600.0
    times: list[float] = field(default_factory=list)  # monotonic clock of each restart

    @classmethod
    def from_any(cls, value: Any) -> WorkerRestarts:
        """From ``None`` (the defaults) or a mapping ``{limit, window_s}``."""
        if value is None:
            return cls()
        if not isinstance(value, dict) or set(value) - {"limit", "window_s"}:
            raise ConfigError(
                f"worker_restarts: expected a mapping of limit and window_s, got {value!r}"
            )
        out = cls(**value)
        if isinstance(out.limit, bool) or not isinstance(out.limit, int) or out.limit < 0:
            raise ConfigError(f"worker_restarts.limit must be an int >= 0, got {out.limit!r}")
        if not isinstance(out.window_s, (int, float)) or not out.window_s > 0:
            raise ConfigError(f"worker_restarts.window_s must be > 0, got {out.window_s!r}")
        return out

    def allow(self) -> bool:
        """Count a restart now; whether it stays within the limit."""
        now = time.monotonic()
        self.times = [t for t in self.times if now - t < self.window_s] + [now]
        return len(self.times) <= self.limit


# what a restarted entry's info carries for the monitor's episode columns (no metrics:
# the episode was cut short)
RESTART_INFO = {"worker_restart": True, "t_emv": float("nan"), "collided": float("nan"),
                "variant": "restart"}  # fmt: skip


class CorridorVecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with working ``seed``, ``TimeLimit.truncated`` and
    simulations restarted when one dies (module doc).

    :param rebuild: makes a fresh SuperSuit vec env of the same simulations (``None``:
        none, a dead simulation ends the training as before)
    :param restarts: how often they may be restarted
    """

    def __init__(
        self,
        venv,
        slots_per_env: int = 1,
        rebuild: Callable[[], Any] | None = None,
        restarts: WorkerRestarts | None = None,
    ) -> None:
        super().__init__(venv)
        self._pending_seed: int | None = None
        self.slots_per_env = slots_per_env  # consecutive vector entries of one simulation
        self._rebuild = rebuild
        self.restarts = restarts or WorkerRestarts()
        self.restart_count = 0  # simulation restarts so far (run_state.json)
        self._base_seed: int | None = None
        self._failed: BaseException | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next ``reset`` (entry i of copy c is seeded through copy c's env)."""
        self._pending_seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        if seed is not None:
            self._pending_seed = seed
        seed, self._pending_seed = self._pending_seed, None
        if seed is not None:
            self._base_seed = seed
        try:
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        except Exception as err:  # a simulation that died between episodes: the same
            if self._rebuild is None or not _is_worker_death(err):
                raise
            observations = self._restart(err)[0]
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        try:
            super().step_async(actions)
        except Exception as err:  # only a dead simulation is kept
            if self._rebuild is None or not _is_worker_death(err):
                raise
            self._failed = err

    def step_wait(self):
        try:
            if self._failed is not None:
                raise self._failed
            observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        except Exception as err:  # only a dead simulation is restarted
            self._failed = None
            if self._rebuild is None or not _is_worker_death(err):
                raise
            return self._restart(err)
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        for i in np.flatnonzero(truncations & ~terminations):
            infos[i]["TimeLimit.truncated"] = True
        return observations, rewards, terminations | truncations, infos

    def _restart(self, err: BaseException):
        """Start every simulation again; the step's result: new episodes, all done."""
        what = f"{type(err).__name__}: {err}".rstrip(": ")
        if not self.restarts.allow():
            self.venv.close()
            raise WorkerFailure(
                f"simulation workers died {len(self.restarts.times)} times within "
                f"{self.restarts.window_s:g} s (last: {what}); the run stopped at its last "
                "checkpoint: continue it with --resume"
            ) from None
        self.restart_count += 1
        copies = self.num_envs // max(self.slots_per_env, 1)
        print(f"simulation worker died ({what}); restarting the {copies} simulations "
              f"(restart {self.restart_count})", file=sys.stderr, flush=True)  # fmt: skip
        with contextlib.suppress(Exception):  # the dead pipes of the old processes
            self.venv.close()
        self.venv = self._rebuild()
        seed = None if self._base_seed is None else self._base_seed + 7919 * self.restart_count
        observations, self.reset_infos = self.venv.reset(seed=seed)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.ones(self.num_envs, dtype=bool)
        return observations, rewards, dones, [dict(RESTART_INFO) for _ in range(self.num_envs)]


def slots_per_env(env: Any) -> int:
    """Agent slots per env copy of a (possibly wrapped) ``CorridorVecEnv``; 1 if unknown."""
    while env is not None:
        if hasattr(env, "slots_per_env"):
            return int(env.slots_per_env)
        env = getattr(env, "venv", None)
    return 1


def make_vec_env(
    config: EnvConfig | None = None,
    n_envs: int = 1,
    n_cpus: int = 0,
    restarts: WorkerRestarts | None = None,
    **kwargs: Any,
) -> CorridorVecEnv:
    """Build the flattened SB3 vector env (``n_envs * agent_slots`` entries).

    :param config: env configuration; flat ``kwargs`` override it
    :param n_envs: independent simulations
    :param n_cpus: worker processes (0: all in this process; a simulation that dies
        there takes the process with it, so nothing is restarted)
    :param restarts: how often dead worker processes are restarted (default
        :class:`WorkerRestarts`)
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

    def build():
        flat = ss.pettingzoo_env_to_vec_env_v1(CorridorParallelEnv(env.config))
        return ss.concat_vec_envs_v1(flat, n_envs, num_cpus=n_cpus, base_class="gymnasium")

    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=n_cpus, base_class="gymnasium")
    return CorridorVecEnv(
        vec, slots_per_env=env.config.agent_slots, rebuild=build if n_cpus else None,
        restarts=restarts,
    )  # fmt: skip
