"""Constant manoeuvre plans under a run's own training reward: each (strategy, corridor
lane) held by every CV for whole episodes, its mean return (the team reward of one slot,
as ``diagnose returns``), T_EMV and collisions. Does the reward rank the constants as
T_EMV does, with and without the CVs' safety layer? (Issue 40, item 7.)

    python reports/scripts/constant_maneuvers.py RUN [--episodes 5] [--cv-rate 0.67] \\
        [--density 78 85] [--no-safety]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from sb3_corridor.envs.actions import STRATEGIES
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.returns import run_env_config
from sb3_corridor.evaluation.stats import episode_seeds

PLANS = ((0, 0), (1, 0), (1, 1), (3, 0))  # (strategy, corridor lane)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a training run folder (its config.yml's env and reward)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--cv-rate", type=float, default=0.67)
    p.add_argument("--density", type=float, nargs=2, default=(78.0, 85.0))
    p.add_argument("--no-safety", action="store_true", help="cv_safety off")
    args = p.parse_args()
    warnings.simplefilter("ignore")
    config = run_env_config(args.run, cv_rate=args.cv_rate, density=tuple(args.density),
                            cv_safety=not args.no_safety)  # fmt: skip
    env = CorridorParallelEnv(config)
    print("| strategy | corridor | return | T_EMV [s] | per episode | collisions |")
    print("|---|---|---|---|---|---|")
    try:
        for strategy, lane in PLANS:
            returns, times, hits = [], [], 0
            for seed in episode_seeds(1, args.episodes):
                env.reset(seed=seed)
                total = 0.0
                plan = np.array([strategy, lane, 0.0, 0.0], dtype=np.float32)
                while env.agents:
                    _, rewards, *_ = env.step({a: plan for a in env.agents})
                    if rewards:
                        total += float(next(iter(rewards.values())))
                returns.append(total)
                times.append(env.last_episode_metrics["t_emv"])
                hits += len(env.simulation.collision_log)
            each = " ".join(f"{t:.1f}" for t in times)
            print(f"| {STRATEGIES[strategy]} | {lane} | {np.mean(returns):.0f} | "
                  f"{np.mean(times):.1f} | {each} | {hits} |")  # fmt: skip
    finally:
        env.close()


if __name__ == "__main__":
    main()
