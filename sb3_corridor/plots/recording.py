"""Record one evaluation episode of a policy: every vehicle's trajectory and the plans."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner, check_policy


def record_episode(
    policy: str, config: EnvConfig, seed: int, allow_pickle: bool = False
) -> dict[str, np.ndarray]:
    """Play ``policy`` (baseline name or model zip) on ``seed``; returns arrays over steps.

    Keys: ``t`` (T,), ``x``, ``y``, ``speed``, ``lane``, ``present`` (T, N + 1; column 0
    the first EMV throughout, also when a second one leads), ``is_cv``, ``length``,
    ``width``, ``obstacle``, ``is_emv`` (N + 1,), ``cv_rows`` (K,), at a junction
    ``signal`` (T,: the EMV's movement, 0 red / 1 yellow / 2 green) and ``emv_turn``
    (-1 right, 0 straight, +1 left), ``strategy`` /
    ``corridor`` (T, slots; -1 without a hierarchical policy), ``obs`` (T, slots, size)
    and the episode metrics under ``metric_<name>``.
    """
    runner = _PolicyRunner(check_policy(policy, allow_pickle), allow_pickle)
    env = CorridorParallelEnv(runner.env_config(config))
    keys = ("t", "x", "y", "speed", "lane", "present", "signal")
    frames: dict[str, list[Any]] = {k: [] for k in keys}
    plans: dict[str, list[np.ndarray]] = {"strategy": [], "corridor": [], "obs": []}
    try:
        obs, _ = env.reset(seed=seed)
        runner.reset()
        slots = env.possible_agents
        while env.agents:
            plans["obs"].append(np.stack([obs[a] for a in slots]))
            obs, _, _, _, infos = env.step(runner.actions(env, obs))
            snap = env.simulation.snapshot
            # columns by vehicle: the first EMV stays column 0 when a second one leads
            order = np.arange(len(snap.x))
            first = env.simulation.emv_rows[0]
            order[[0, first]] = order[[first, 0]]
            for key in ("x", "y", "speed", "lane", "present"):
                frames[key].append(np.array(getattr(snap, key))[order])
            frames["t"].append(snap.time)
            frames["signal"].append(snap.signal)
            for key in ("strategy", "corridor"):
                plans[key].append(np.array([infos[a].get(key, -1) for a in slots]))
        out = {k: np.asarray(v) for k, v in frames.items()}
        out.update({k: np.asarray(v) for k, v in plans.items()})
        out["is_cv"] = np.array(env.simulation.snapshot.is_cv)
        out["length"] = np.array(env.simulation.snapshot.length)
        out["width"] = np.array(env.simulation.snapshot.width)
        out["obstacle"] = np.array(env.simulation.snapshot.obstacle)
        out["is_emv"] = np.array(env.simulation.snapshot.is_emv)
        out["cv_rows"] = np.array(env.simulation.cv_rows)
        for key, value in (env.last_episode_metrics or {}).items():
            if isinstance(value, (int, float, bool)) and value is not None:
                out[f"metric_{key}"] = np.asarray(value)
        out["road_length"] = np.asarray(env.config.scenario.road_length)
        out["lanes"] = np.asarray(env.config.scenario.lanes)
        out["lane_width"] = np.asarray(env.config.scenario.lane_width)
        if env.config.scenario.junction:
            out["emv_turn"] = np.asarray(env.episode_spec.emv_turn)
        else:
            del out["signal"]
        return out
    finally:
        env.close()


def save_episode(trajectory: dict[str, np.ndarray], path: str | Path) -> Path:
    """Write a recorded episode as ``.npz``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **trajectory)
    return path


def load_episode(path: str | Path) -> dict[str, np.ndarray]:
    """Read an episode written by :func:`save_episode`."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
