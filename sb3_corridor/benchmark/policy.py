"""Policy inference cost per control step, and the saving of per-graph deduplication.

*Per control step*: one env with 18 vehicles / 12 CVs (all 12 slots active), the batch of
its 12 observations through the actor only (planner + every controller, no critic), as
``policy.predict(..., deterministic=True)`` would run it, on 1 CPU thread; the median of
``calls`` calls, on observations recorded from a real episode (decision and non-decision
steps alternate as in the env).

*Dedup*: a full ``forward`` (actor + critic) on ``dedup_envs`` env steps x 12 slots with
and without :mod:`sb3_corridor.policies.dedup`; ratio = without / with.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch

from sb3_corridor.envs import CorridorParallelEnv
from sb3_corridor.policies import POLICY_ALIASES, action_mode_for


def record_observations(
    action_mode: str, steps: int = 40, vehicles: int = 18, cvs: int = 12, **env_kwargs: Any
) -> tuple[np.ndarray, Any, Any]:
    """(steps, slots, size) observations of one real episode with zero actions."""
    env = CorridorParallelEnv(
        vehicles=vehicles, cv_rate=cvs / vehicles, action_mode=action_mode, **env_kwargs
    )
    try:
        obs, _ = env.reset(seed=0)
        out = []
        while len(out) < steps:
            out.append(np.stack([obs[a] for a in env.possible_agents]))
            obs, *_ = env.step({})
            if not env.agents:
                obs, _ = env.reset()
        return np.stack(out), env.observation_space("cv_0"), env.action_space("cv_0")
    finally:
        env.close()


def run(calls: int = 200, dedup_envs: int = 8) -> dict[str, Any]:
    """Median ms per control step and parameter counts per policy, plus the dedup gain."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    rows, dedup = [], []
    try:
        recorded = {mode: record_observations(mode) for mode in ("control", "hierarchical")}
        for name, cls in POLICY_ALIASES.items():
            obs, s_obs, s_act = recorded[action_mode_for(name)]
            torch.manual_seed(0)
            policy = cls(s_obs, s_act, lambda _: 3e-4).eval()
            batches = [torch.as_tensor(o) for o in obs]
            times = []
            with torch.no_grad():
                for k in range(calls + 5):
                    t = time.perf_counter()
                    policy._predict(batches[k % len(batches)], deterministic=True)
                    if k >= 5:  # warm-up
                        times.append(time.perf_counter() - t)
            counts = policy.parameter_counts()
            rows.append(
                {
                    "policy": name,
                    "median_ms": round(statistics.median(times) * 1e3, 3),
                    "params": counts["total"],
                    "actor_params": counts["actor"],
                    "critic_params": counts["critic"],
                }
            )
            big = torch.as_tensor(obs[:dedup_envs].reshape(-1, obs.shape[-1]))
            timing = {}
            for flag in (True, False):
                policy.deduplicate = flag
                with torch.no_grad():
                    policy(big)
                    t = time.perf_counter()
                    for _ in range(5):
                        policy(big)
                timing[flag] = (time.perf_counter() - t) / 5 * 1e3
            policy.deduplicate = True
            dedup.append(
                {
                    "policy": name,
                    "batch": int(big.shape[0]),
                    "with_dedup_ms": round(timing[True], 2),
                    "without_dedup_ms": round(timing[False], 2),
                    "ratio": round(timing[False] / timing[True], 2),
                }
            )
    finally:
        torch.set_num_threads(threads)
    return {"rows": rows, "dedup": dedup}


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text tables of :func:`run`'s result."""
    out = [f"{'policy':>9} {'median ms/step':>15} {'params':>8} {'actor':>8} {'critic':>8}"]
    for r in result["rows"]:
        out.append(
            f"{r['policy']:>9} {r['median_ms']:>15.2f} {r['params']:>8} "
            f"{r['actor_params']:>8} {r['critic_params']:>8}"
        )
    out.append("-- full forward (actor + critic), with vs without per-graph dedup --")
    out.append(f"{'policy':>9} {'batch':>6} {'with ms':>8} {'without ms':>11} {'ratio':>6}")
    for r in result["dedup"]:
        out.append(
            f"{r['policy']:>9} {r['batch']:>6} {r['with_dedup_ms']:>8.1f} "
            f"{r['without_dedup_ms']:>11.1f} {r['ratio']:>6.2f}"
        )
    return "\n".join(out)
