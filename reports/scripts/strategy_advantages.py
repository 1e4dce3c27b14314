"""The GAE advantage of each strategy at the planner's decisions, by the EMV's distance.

A checkpoint's policy collects rollouts on its own training env (medium density, 67-100 %
CV) with its learning rate at 0, and at the end of each rollout this reads the buffer's
advantages on the decision rows (active slots whose planner decides), grouped by the
strategy drawn and by how far the EMV is behind the CV (as the CV knows it). Which
strategy the gradient favours shows as the larger mean advantage in a distance band.
Used by ``reports/findings.md`` ("Two equilibria of the strategy head"). Run from the
repository root: ``python reports/scripts/strategy_advantages.py CHECKPOINT RUN_DIR
[ROLLOUTS]`` (the run folder gives ``config.yml``; 16 rollouts, ~6,000 decision rows, take
2-4 minutes on one core).
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_corridor.algos.registry import load_model
from sb3_corridor.envs.actions import STRATEGIES
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.evaluation.returns import run_env_config

BANDS = ((-1e9, 0, "passed"), (0, 25, "0-25 m"), (25, 50, "25-50 m"), (50, 100, "50-100 m"),
         (100, 200, "100-200 m"), (200, 1e9, "> 200 m"))  # fmt: skip


class _Decisions(BaseCallback):
    """Each rollout's decision rows: strategy, advantage, EMV distance behind [m]."""

    def __init__(self, layout, road_length: float) -> None:
        super().__init__()
        self.layout, self.road_length, self.rows = layout, road_length, []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf, lay = self.model.rollout_buffer, self.layout
        obs = buf.observations.reshape(-1, buf.observations.shape[-1])
        act = buf.actions.reshape(-1, buf.actions.shape[-1])
        rows = (obs[:, lay.active][:, 0] > 0.5) & (obs[:, lay.decision][:, 0] > 0.5)
        behind = -obs[rows, lay.local.start] * self.road_length  # local[0]: (x_EMV - x) / L
        self.rows.append((np.rint(act[rows, 0]), buf.advantages.reshape(-1)[rows], behind))


def main(checkpoint: str, run: str, rollouts: int = 16) -> None:
    warnings.simplefilter("ignore")
    config = run_env_config(run, cv_rate=(0.67, 1.0), density=(78.0, 85.0))
    vec = make_vec_env(config, n_envs=1, n_cpus=0)
    model = load_model(checkpoint, env=vec)
    model.lr_schedule = lambda _: 0.0  # the policy stays the checkpoint's
    model.n_epochs = 1
    seen = _Decisions(CorridorParallelEnv(config).layout, config.scenario.road_length)
    model.learn(model.n_steps * model.n_envs * rollouts, callback=seen)
    strategy, adv, behind = (np.concatenate(col) for col in zip(*seen.rows, strict=True))
    print(f"{checkpoint}: {len(strategy)} decision rows; mean advantage ± s.e. (rows)\n")
    print("| EMV behind | " + " | ".join(STRATEGIES) + " |")
    print("|---|" + "---|" * len(STRATEGIES))
    for lo, hi, name in BANDS:
        band = (behind > lo) & (behind <= hi)
        cells = []
        for k in range(len(STRATEGIES)):
            a = adv[band & (strategy == k)]
            cells.append(f"{a.mean():+.2f} ± {a.std() / np.sqrt(len(a)):.2f} ({len(a)})"
                         if len(a) > 1 else "-")  # fmt: skip
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
