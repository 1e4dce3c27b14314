"""How far apart a model's CVs are in the corridor they choose, per case of a variant.

A hierarchical model's corridor head reads the global graph (its mean pool, and with
``corridor_context`` the variant's fields), so on one decision step every CV of an
episode has (nearly) the same distribution over the corridor's lane. Trained with
independent draws per CV, a new side is tried by one CV at a time; with
``shared_corridor`` by all of them at once. This plays a few episodes of each case
(closed lane 0 / 1 / 2 of the incident, straight / right / left at the junction, the
3-lane two EMVs) of the mixture at 100 % CV with each model, deterministically, and
prints at the decision steps: the mean probability of each corridor lane, and the
chance that independent draws of all CVs of a step pick the same lane,
``sum_c prod_i p_i(c)`` (what a joint try of another side needs under independent
draws). Used by ``reports/findings.md`` ("One corridor for the platoon"). Run from the
repository root: ``python reports/scripts/corridor_draws.py RUN_DIR [RUN_DIR ...]``
(each a run folder with ``best_model.zip`` and its ``config.yml``; a few minutes per model;
``EPISODES=3`` plays 3 episodes per variant instead of 6, as the findings' table did).
"""

from __future__ import annotations

import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from sb3_corridor.envs import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner
from sb3_corridor.saved import SavedModel

# EpisodeSpec.emv_turn (ScenarioConfig.turn): -1 right, 0 straight, +1 left
TURNS = {-1: "right turn", 0: "straight on", 1: "left turn"}
EPISODES = int(os.environ.get("EPISODES", 6))  # per variant: seeds 1..EPISODES


def case(env: CorridorParallelEnv, variant: str) -> str:
    """The episode's case: which lane is closed, where the EMV turns."""
    spec = env.episode_spec
    if spec.incident_lane >= 0:
        return f"{variant}, lane {spec.incident_lane} closed"
    if env.config.scenario.junction:
        return f"{variant}, {TURNS.get(spec.emv_turn, spec.emv_turn)}"
    return variant


def draws(path: str) -> dict[str, list[np.ndarray]]:
    """Corridor-lane probabilities (CVs, lanes) of every decision step, by case."""
    runner = _PolicyRunner(path)
    policy = runner._model.policy
    saved = SavedModel.read(path)
    out: dict[str, list[np.ndarray]] = defaultdict(list)
    for variant in ("incident", "2emv", "junction"):
        config = saved.env_config(None, scenario="congested-mix", cv_rate=1.0,
                                  mixture=[variant])  # fmt: skip
        env = CorridorParallelEnv(config=config)
        lay = env.layout
        for seed in range(1, EPISODES + 1):
            obs, _ = env.reset(seed=seed)
            runner.reset()
            name = case(env, variant)
            while env.agents:
                batch = np.stack([obs[a] for a in env.possible_agents])
                rows = (batch[:, lay.active][:, 0] > 0.5) & (batch[:, lay.decision][:, 0] > 0.5)
                if rows.any():
                    with torch.no_grad():
                        dist, _ = policy._actor(torch.as_tensor(batch[rows]))
                    out[name].append(dist.corridor.probs.numpy())
                obs, *_ = env.step(runner.actions(env, obs))
        env.close()
    return out


def main(runs: list[str]) -> None:
    torch.set_num_threads(1)
    for run in runs:
        print(f"\n{run}")
        print("| case | decision steps | mean p(lane 0 / 1 / 2) | P(independent draws agree) |")
        print("|---|---|---|---|")
        for name, steps in sorted(draws(str(Path(run) / "best_model.zip")).items()):
            mean = np.concatenate(steps).mean(0)
            agree = np.mean([np.prod(p, axis=0).sum() for p in steps])
            lanes = " / ".join(f"{v:.3f}" for v in mean)
            print(f"| {name} | {len(steps)} | {lanes} | {agree:.3f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
