"""The return each policy earns under a run's own training reward (``diagnose returns``).

A learned policy that settles on a trivial one (``throttle``) raises the question the
brief asks first: does the reward rank the policies as the metric does? This plays
baselines and the run's model on the run's training env (its reward weights, time
penalty, scenario) at one traffic point, and reports per policy the mean episode return
of the team reward, T_EMV and each reward term's episode sum and per-step mean.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner, check_policy
from sb3_corridor.progress import progress_bar
from sb3_corridor.run_config import read_run_config


def run_env_config(run_dir: str | Path, **changes: Any) -> EnvConfig:
    """The training env of a run folder (``config.yml``'s ``env``), without its
    curriculum file and slot count, with ``changes`` (e.g. ``vehicles``, ``cv_rate``)."""
    env = dict(read_run_config(run_dir).get("env") or {})
    env.update(schedule_file=None, n_agent_slots=None)
    if "vehicles" in changes:
        env.pop("density", None)
    return EnvConfig.from_kwargs(**{**env, **changes})


def episode_returns(
    policies: list[str], config: EnvConfig, seeds: list[int], progress: bool = True,
    allow_pickle: bool = False,
) -> list[dict[str, Any]]:  # fmt: skip
    """Per policy: mean return, T_EMV, and each reward term's episode sum / step mean."""
    rows = []
    bar = progress_bar(total=len(policies) * len(seeds), desc="episodes", enabled=progress)
    for policy in policies:
        runner = _PolicyRunner(check_policy(policy, allow_pickle), allow_pickle)
        env = CorridorParallelEnv(runner.env_config(config))
        returns, t_emv, sums, steps = [], [], {}, 0
        try:
            for seed in seeds:
                obs, _ = env.reset(seed=seed)
                runner.reset()
                total = 0.0
                while env.agents:
                    obs, rewards, _, _, infos = env.step(runner.actions(env, obs))
                    if rewards:  # the team reward: the same for every slot that acted
                        agent = next(iter(rewards))
                        total += float(rewards[agent])
                        for key, value in infos[agent].get("reward_terms", {}).items():
                            sums[key] = sums.get(key, 0.0) + float(value)
                        steps += 1
                returns.append(total)
                t_emv.append(env.last_episode_metrics["t_emv"])
                bar.update()
        finally:
            env.close()
        rows.append({
            "policy": policy,
            "return": float(np.mean(returns)),
            "t_emv": float(np.mean(t_emv)),
            "term_sum": {k: v / len(seeds) for k, v in sums.items()},
            "term_step": {k: v / max(steps, 1) for k, v in sums.items()},
        })  # fmt: skip
    bar.close()
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    """Markdown: return, T_EMV, then each term as 'episode sum (per step)'."""
    terms = list(rows[0]["term_sum"]) if rows else []
    lines = ["| policy | return | T_EMV [s] | " + " | ".join(terms) + " |"]
    lines.append("|---" * (3 + len(terms)) + "|")
    for r in rows:
        cells = [f"{r['term_sum'][t]:.1f} ({r['term_step'][t]:.2f})" for t in terms]
        lines.append(
            f"| {r['policy']} | {r['return']:.1f} | {r['t_emv']:.2f} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)
