"""MAPPO training throughput and the projected time of the paper's curriculum.

Runs MAPPO with ``hyperparams/mappo.yml``'s ``default`` block (hierarchical GAT policy,
4 simulations in 4 processes, 10 epochs) for ``iterations`` rollout + update cycles on the
paper's middle curriculum stage (9-12 vehicles, 33-67 % CVs, 9 agent slots), and splits
the wall time into

* ``env_s``: waiting for the simulations (``VecEnv.step``),
* ``forward_s``: the rest of rollout collection (policy forward, buffer),
* ``update_s``: ``MAPPO.train`` (the PPO epochs).

``agent_steps_per_s`` counts SB3 timesteps (one per agent slot per env step).
``projected_paper_curriculum_h`` = 10,000 episodes x the measured mean episode length
(env steps) x 9 slots / agent_steps_per_s.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_corridor.algos import MAPPO
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.training.hyperparams import load_hyperparams, split_params

PAPER_EPISODES = 10_000
SLOTS = 9


class _TimedVecEnv(VecEnvWrapper):
    """Accumulates the time spent in ``step`` and counts finished episodes."""

    def __init__(self, venv, slots: int) -> None:
        super().__init__(venv)
        self.env_s, self.steps, self.episodes, self.slots = 0.0, 0, 0, slots

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.env_s += time.perf_counter() - t
        self.steps += 1
        self.episodes += int(np.sum(out[2])) // self.slots
        return out


def run(iterations: int = 3) -> dict[str, Any]:
    """Measure ``iterations`` MAPPO iterations; returns the figures."""
    run_cfg, algo_kwargs = split_params(load_hyperparams("mappo"))
    n_envs = int(run_cfg.get("n_envs", 2))
    config = EnvConfig.from_kwargs(
        **run_cfg.get("env_kwargs", {}),
        vehicles="9-12",
        cv_rate="0.33-0.67",
        n_agent_slots=SLOTS,
        action_mode="hierarchical",
    )
    vec = _TimedVecEnv(make_vec_env(config, n_envs=n_envs, n_cpus=n_envs), SLOTS)
    try:
        model = MAPPO(run_cfg["policy"], vec, seed=0, device="cpu", **algo_kwargs)
        update = {"s": 0.0}
        train = model.train

        def timed_train() -> None:
            t = time.perf_counter()
            train()
            update["s"] += time.perf_counter() - t

        model.train = timed_train
        steps = iterations * model.n_steps * vec.num_envs
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps)
        total = time.perf_counter() - t0
    finally:
        vec.close()
    rate = model.num_timesteps / total
    episodes = max(vec.episodes, 1)
    ep_len = vec.steps * n_envs / episodes if vec.episodes else float("nan")
    projected = PAPER_EPISODES * ep_len * SLOTS / rate / 3600.0
    return {
        "agent_steps_per_s": round(rate, 1),
        "env_s": round(vec.env_s, 2),
        "forward_s": round(total - vec.env_s - update["s"], 2),
        "update_s": round(update["s"], 2),
        "total_s": round(total, 2),
        "timesteps": int(model.num_timesteps),
        "episodes": vec.episodes,
        "mean_episode_env_steps": round(ep_len, 1),
        "projected_paper_curriculum_h": round(projected, 2),
    }


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text summary of :func:`run`'s result."""
    return "\n".join(f"{k:>30}: {v}" for k, v in result.items())
