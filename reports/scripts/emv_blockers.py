"""What holds the EMV up under a saved model: T_EMV over evaluation episodes, the
model's strategy shares as played, and on every step the EMV is slower than 3 m/s, the
nearest vehicle ahead in its path (a CV or a human, and its speed). ``--band off`` plays
the CVs' safety layer without its 1.5 s lateral band (``sim.safety.speed_caps`` on the
current positions only), ``--no-safety`` without the layer. Issue 40, item 7.

    python reports/scripts/emv_blockers.py MODEL.zip [--cv-rate 0.67] [--episodes 10] \\
        [--band off | --no-safety]
"""

from __future__ import annotations

import argparse
import collections
import warnings

import numpy as np

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner
from sb3_corridor.evaluation.stats import episode_seeds
from sb3_corridor.sim import simulation

SLOW = 3.0  # [m/s] the EMV counts as held up below this
AHEAD, LATERAL = 15.0, 0.3  # [m] how far ahead / how close laterally a blocker is looked for


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model")
    p.add_argument("--cv-rate", type=float, default=0.67)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--band", choices=("on", "off"), default="on")
    p.add_argument("--no-safety", action="store_true")
    args = p.parse_args()
    warnings.simplefilter("ignore")
    if args.band == "off":  # the positional arguments before y_lo / y_hi
        caps = simulation.speed_caps
        simulation.speed_caps = lambda *a, **k: caps(*a[:10])
    runner = _PolicyRunner(args.model)
    extra = {"cv_safety": False} if args.no_safety else {}
    config = runner.env_config(
        EnvConfig.from_kwargs(scenario="congested", cv_rate=args.cv_rate, **extra)
    )
    env = CorridorParallelEnv(config)
    strategies, blockers, times = collections.Counter(), collections.Counter(), []
    try:
        for seed in episode_seeds(1, args.episodes):
            obs, _ = env.reset(seed=seed)
            runner.reset()
            while env.agents:
                actions = runner.actions(env, obs)
                strategies.update(round(float(a[0])) for a in actions.values())
                obs, *_ = env.step(actions)
                snap = env.simulation.snapshot
                if snap.present[0] and snap.x[0] > 0 and snap.speed[0] < SLOW:
                    gap = snap.x - snap.length - snap.x[0]
                    lateral = np.abs(snap.y - snap.y[0]) - (snap.width + snap.width[0]) / 2
                    near = snap.present & (gap > -0.1) & (gap < AHEAD) & (lateral < LATERAL)
                    near[0] = False
                    if near.any():
                        j = np.flatnonzero(near)[np.argmin(gap[near])]
                        kind = "CV" if snap.is_cv[j] else "human"
                        blockers[f"{kind} at {2 * int(snap.speed[j] // 2)} m/s"] += 1
                    else:
                        blockers["nothing"] += 1
            times.append(env.last_episode_metrics["t_emv"])
    finally:
        env.close()
    total = sum(strategies.values()) or 1
    print(f"T_EMV {np.mean(times):.1f} s: " + " ".join(f"{t:.1f}" for t in times))
    print("strategies played: " + ", ".join(
        f"{k} {v / total:.2f}" for k, v in sorted(strategies.items())))  # fmt: skip
    print("EMV below 3 m/s, steps by what is ahead: " + ", ".join(
        f"{k} {v}" for k, v in blockers.most_common(8)))  # fmt: skip


if __name__ == "__main__":
    main()
