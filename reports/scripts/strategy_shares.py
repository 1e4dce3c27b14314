"""The planner's mean strategy and corridor probabilities of saved hierarchical models,
on one fixed set of observations: the decision rows of ``yield-always`` episodes (the
same rows for every model, so checkpoints of one run, or runs, compare directly; no
model drives the episodes). Issue 40, item 7: which seeds drift to the aggressive yield.

    python reports/scripts/strategy_shares.py RUN/checkpoints/model_*_steps.zip \\
        [--episodes 2] [--cv-rate 0.67]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import torch

from sb3_corridor.baselines.registry import get_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner
from sb3_corridor.evaluation.stats import episode_seeds


def decision_rows(config: EnvConfig, episodes: int) -> torch.Tensor:
    """The active CVs' observation rows on planner decision steps of ``yield-always``."""
    env = CorridorParallelEnv(config)
    lay, act = env.layout, get_baseline("yield-always").act
    rows = []
    try:
        for seed in episode_seeds(1, episodes):
            obs, _ = env.reset(seed=seed)
            while env.agents:
                batch = np.stack([obs[a] for a in env.possible_agents]).astype(np.float32)
                decides = (batch[:, lay.active][:, 0] > 0.5) & (batch[:, lay.decision][:, 0] > 0.5)
                rows.append(batch[decides])
                acts = act(batch, lay, env.config.scenario)
                agents = enumerate(env.possible_agents)
                obs, *_ = env.step({a: acts[i] for i, a in agents if a in env.agents})
    finally:
        env.close()
    return torch.as_tensor(np.concatenate(rows))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+", help="saved hierarchical models (.zip)")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--cv-rate", type=float, default=0.67)
    args = p.parse_args()
    warnings.simplefilter("ignore")
    first = _PolicyRunner(args.models[0])
    config = first.env_config(EnvConfig.from_kwargs(scenario="congested", cv_rate=args.cv_rate))
    rows = decision_rows(config, args.episodes)
    print(f"{len(rows)} decision rows of {args.episodes} yield-always episodes\n")
    print("| model | P(aggressive yield) | P(normal yield) | P(hold) | P(accelerate) "
          "| P(corridor) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for path in args.models:
        policy = _PolicyRunner(path)._model.policy
        with torch.no_grad():
            dist, _ = policy._actor(rows)
        s = dist.strategy.probs.mean(0).numpy()
        c = " / ".join(f"{v:.2f}" for v in dist.corridor.probs.mean(0).numpy())
        print(f"| {path} | {s[0]:.2f} | {s[1]:.2f} | {s[2]:.2f} | {s[3]:.2f} | {c} |")


if __name__ == "__main__":
    main()
