"""What a hierarchical model's planner chooses, as probabilities, by distance to the EMV.

Evaluation plays the argmax of each head, which hides how decided the planner is: a
corridor head at P(lane 0) = 0.49 and one at 0.51 give opposite corridors and T_EMV that
differ by 10 s, while neither has learned a side. This plays a model's episodes exactly as
evaluation does (deterministic actions, ``evaluation.runner``) and records, on every
planner decision step and for every active CV, the strategy head's probabilities (yield =
aggressive + normal yield, and the aggressive part of it on its own: a platoon that
stops at its lane edges holds the EMV up behind the humans it boxes in; hold,
accelerate) and the corridor head's, grouped by how far
behind the CV the EMV is (as the CV knows it: V2X; "unknown" where it has not heard of
it). ``acts``: the share of those rows on which the corridor lane changes what the CV does
under the ``maneuver`` mode (it is not in lane 0; ``CorridorPolicy``'s ``corridor_credit``).

With ``corridor`` the model plays with its corridor entry fixed to that lane (the planner
fixed to one side, everything else its own): T_EMV and the mean per-slot return under the
env's reward (the team reward, the time penalty and ``path_shaping``: what training
maximised) show which side the reward prefers and by how much.

It is hand-written because SB3's evaluation reports returns only, not what a hybrid
policy's discrete heads put their mass on.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from sb3_corridor.envs.actions import ACCELERATE, AGGRESSIVE_YIELD, HOLD, NORMAL_YIELD
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.envs.maneuvers import LocalView
from sb3_corridor.evaluation.runner import _PolicyRunner
from sb3_corridor.progress import progress_bar

# [m] EMV distance behind the CV: passed, then 0-10, 10-25, 25-50, 50-100, 100-200, beyond
BINS = (-np.inf, 0.0, 10.0, 25.0, 50.0, 100.0, 200.0, np.inf)
BIN_NAMES = ("passed", "0-10 m", "10-25 m", "25-50 m", "50-100 m", "100-200 m", "> 200 m")


def measure(
    model: str, config: EnvConfig | None, seeds: list[int], progress: bool = True,
    allow_pickle: bool = False, corridor: int | None = None,
) -> dict[str, Any]:  # fmt: skip
    """T_EMV and per-slot return of each episode and the planner's mean probabilities per
    distance group.

    :param config: the scenario (``None``: the one the model was trained on)
    :param corridor: play with the corridor entry fixed to this lane (``None``: the model's)
    :raises ValueError: not a hierarchical (planner) model, or no such lane
    """
    runner = _PolicyRunner(model, allow_pickle)
    policy = getattr(runner._model, "policy", None)
    if not getattr(policy, "hierarchical", False):
        raise ValueError(f"plans: {model} has no planner (a hierarchical CorridorPolicy)")
    config = runner._saved.env_config(config)
    lanes = config.scenario.lanes
    if corridor is not None and not 0 <= corridor < lanes:
        raise ValueError(f"corridor: lane {corridor} is not one of the {lanes} lanes")
    policy.fixed_corridor = corridor  # the controller refines for the fixed lane
    env = CorridorParallelEnv(config)
    groups: dict[str, list[np.ndarray]] = {name: [] for name in (*BIN_NAMES, "unknown")}
    t_emv, returns = [], []
    bar = progress_bar(total=len(seeds), desc="episodes", enabled=progress)
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            runner.reset()
            ret: dict[str, float] = {}
            while env.agents:
                _record(policy, env, obs, config, groups)
                actions = runner.actions(env, obs)
                obs, rewards, *_ = env.step(actions)
                for agent, r in rewards.items():
                    ret[agent] = ret.get(agent, 0.0) + float(r)
            t_emv.append(float(env.last_episode_metrics["t_emv"]))
            returns.append(float(np.mean(list(ret.values()))) if ret else 0.0)
            bar.update(1)
    finally:
        bar.close()
        env.close()
    rows = []
    for name, parts in groups.items():
        if not parts:
            continue
        data = np.concatenate(parts)
        rows.append({
            "emv_behind": name,
            "rows": len(data),
            "p_yield": float(data[:, 0].mean()),
            "p_aggressive": float(data[:, -1].mean()),
            "p_hold": float(data[:, 1].mean()),
            "p_accelerate": float(data[:, 2].mean()),
            "p_corridor": [float(v) for v in data[:, 4 : 4 + lanes].mean(0)],
            "argmax_lane0": float((data[:, 4 : 4 + lanes].argmax(1) == 0).mean()),
            "acts": float(data[:, 3].mean()),
        })  # fmt: skip
    return {"model": model, "corridor": corridor, "t_emv": t_emv, "slot_return": returns,
            "lanes": lanes, "rows": rows}  # fmt: skip


def _record(policy, env, obs: dict, config: EnvConfig, groups: dict) -> None:
    """Add this step's decision rows (probabilities, acts flag) to their distance group."""
    batch = np.stack([obs[a] for a in env.possible_agents]).astype(np.float32)
    lay = env.layout
    active = batch[:, lay.active][:, 0] > 0.5
    decides = active & (batch[:, lay.decision][:, 0] > 0.5)
    if not decides.any():
        return
    rows = batch[decides]
    with torch.no_grad():
        dist, _ = policy._actor(torch.as_tensor(rows, device=policy.device))
        strategy = dist.strategy.probs.cpu().numpy()
        corridor = dist.corridor.probs.cpu().numpy()
    view = LocalView.decode(rows, lay, config.scenario)
    data = np.column_stack([
        strategy[:, AGGRESSIVE_YIELD] + strategy[:, NORMAL_YIELD],
        strategy[:, HOLD],
        strategy[:, ACCELERATE],
        view.lane >= 1,
        corridor,
        strategy[:, AGGRESSIVE_YIELD],
    ])  # fmt: skip
    which = np.digitize(view.emv_behind, BINS[1:-1])
    for i, name in enumerate(BIN_NAMES):
        chosen = view.emv_known & (which == i)
        if chosen.any():
            groups[name].append(data[chosen])
    if (~view.emv_known).any():
        groups["unknown"].append(data[~view.emv_known])


def format_summary(summary: dict[str, Any]) -> str:
    """A Markdown table of one model's planner probabilities per distance group."""
    t = summary["t_emv"]
    lanes = summary["lanes"]
    head = " | ".join(f"P(lane {c})" for c in range(lanes))
    fixed = summary.get("corridor")
    how = "as evaluation plays it" if fixed is None else f"its corridor fixed to lane {fixed}"
    ret = summary.get("slot_return") or [float("nan")]
    lines = [
        f"{summary['model']}: T_EMV {np.mean(t):.2f} s, mean per-slot return "
        f"{np.mean(ret):.1f}, over {len(t)} episodes (deterministic, {how})",
        "",
        f"| EMV behind | rows | P(yield) | of it aggressive | P(hold) | P(accelerate) | {head} "
        "| argmax lane 0 | corridor acts |",
        "|---" * (8 + lanes) + "|",
    ]
    for r in summary["rows"]:
        corridor = " | ".join(f"{p:.2f}" for p in r["p_corridor"])
        lines.append(
            f"| {r['emv_behind']} | {r['rows']} | {r['p_yield']:.2f} | {r['p_aggressive']:.2f} | "
            f"{r['p_hold']:.2f} | "
            f"{r['p_accelerate']:.2f} | {corridor} | {100 * r['argmax_lane0']:.0f} % | "
            f"{100 * r['acts']:.0f} % |"
        )
    return "\n".join(lines)
