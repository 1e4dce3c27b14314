"""``python -m sb3_corridor.diagnose``: diagnostics of trained models (no training).

``yield-signal MODEL``: does a MAAC (yield / no-yield) model's own critic give its actor a
signal? See :mod:`sb3_corridor.evaluation.yield_signal`.

``traffic``: the density, speed and flow each scenario produces on the segment
(:mod:`sb3_corridor.evaluation.traffic_state`), i.e. its point on the fundamental diagram.

``returns RUN``: the return of the baselines (on a variant also the informed rule) and the
run's best model under the run's own training reward, with each reward term
(:mod:`sb3_corridor.evaluation.returns`): does the reward rank the policies as T_EMV does?

``plans MODEL [MODEL ...]``: what a hierarchical model's planner puts its probability on
(yield / hold / accelerate, each corridor lane), by the EMV's distance, on the episodes
evaluation plays (:mod:`sb3_corridor.evaluation.plans`): is a corridor side learned, or
is the argmax a coin?

``training RUN [RUN ...]``: the update statistics a run logged (explained variance of the
critic, approx. KL, clip fraction, entropy, actor / critic gradient norms), mean over the
last quarter of its updates (:func:`sb3_corridor.results.training_logs.update_statistics`).

Examples::

    python -m sb3_corridor.diagnose yield-signal logs/compare/maac/quick_1/final_model.zip \\
        --rollouts 100 --vehicles 9-12 --cv-rate 0.67-1.0
    python -m sb3_corridor.diagnose traffic --episodes 50
    python -m sb3_corridor.diagnose training logs/mappo/quick_1 logs/mappo/quick_2
    python -m sb3_corridor.diagnose plans logs/mappo/congested-quick_1/best_model.zip \
        --episodes 10
    python -m sb3_corridor.diagnose plans RUN/best_model.zip --env-kwargs incident_lane:2 \
        --cv-rate 1.0 --episodes 10          # one case of congested-incident
    python -m sb3_corridor.diagnose returns logs/mappo/congested-quick_1 --vehicles 30 \
        --cv-rate 0.67 --episodes 10
"""

from __future__ import annotations

import argparse
import json
import sys

from sb3_corridor.cli_args import add_allow_pickle, output_file, seed, size_threads
from sb3_corridor.sim.config import ConfigError


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.diagnose",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "target",
        choices=["yield-signal", "traffic", "training", "returns", "plans"],
        help="what to diagnose",
    )
    p.add_argument(
        "model",
        nargs="*",
        help="yield-signal: saved model .zip (MAAC); training: run folders; returns: one "
        "run; plans: saved hierarchical models (.zip or pretrained:<name>)",
    )
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["paper", "congested-light", "congested", "congested-heavy"],
        help="traffic: named scenarios measured (default: paper and the congested levels)",
    )
    p.add_argument(
        "--episodes", type=int, default=50, help="traffic, returns, plans: episodes each (50)"
    )
    p.add_argument("--rollouts", type=int, default=50, help="rollouts collected (default 50)")
    p.add_argument(
        "--vehicles",
        help="background vehicles, N or LO-HI (yield-signal: default 9-12; returns: the run's)",
    )
    p.add_argument(
        "--cv-rate",
        help="CV penetration, value or LO-HI (yield-signal: default 0.67-1.0; returns: the run's)",
    )
    p.add_argument("--n-envs", type=int, default=2, help="simulations, one process each (2)")
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="plans: env options over the model's scenario, e.g. incident_lane:0 (one case of "
        "a variant)",
    )
    p.add_argument(
        "--corridor",
        type=int,
        metavar="LANE",
        help="plans: play with the planner's corridor lane fixed to LANE (the best constant "
        "side against the learned one)",
    )
    p.add_argument("--seed", type=seed, default=0, help="env seed (default 0)")
    p.add_argument("--json", type=output_file, metavar="FILE", help="also write the result as JSON")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_allow_pickle(p)
    args = p.parse_args(argv)
    size_threads(p)
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.evaluation import yield_signal  # imports torch: after the sizing

    if args.rollouts < 1:
        p.error(f"--rollouts must be >= 1, got {args.rollouts}")
    if args.n_envs < 1:
        p.error(f"--n-envs must be >= 1, got {args.n_envs}")
    if args.target == "traffic":
        return _traffic(p, args)
    if args.target == "training":
        return _training(p, args)
    if args.target == "returns":
        return _returns(p, args)
    if args.target == "plans":
        return _plans(p, args)
    if len(args.model) != 1:
        p.error("yield-signal: one model (.zip) is required")
    args.model = args.model[0]
    try:
        config = EnvConfig.from_kwargs(
            vehicles=args.vehicles or "9-12", cv_rate=args.cv_rate or "0.67-1.0"
        )
        summary = yield_signal.measure(
            args.model,
            config,
            args.rollouts,
            args.n_envs,
            args.seed,
            not args.no_progress,
            allow_pickle=args.allow_pickle,
        )
    except (ConfigError, ValueError) as err:  # a missing file is a ValueError (model_class)
        p.error(str(err))
    print(yield_signal.format_summary(summary))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2)
    return 0


def _traffic(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from sb3_corridor.envs.scenarios import SCENARIOS
    from sb3_corridor.evaluation import traffic_state

    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown:
        p.error(f"scenarios: unknown {unknown}; choose from {', '.join(SCENARIOS)}")
    rows = traffic_state.measure_scenarios(args.scenarios, args.episodes, args.seed)
    print(traffic_state.format_rows(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


def _returns(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from pathlib import Path

    from sb3_corridor.evaluation import returns
    from sb3_corridor.evaluation.stats import episode_seeds

    if len(args.model) != 1:
        p.error("returns: one run folder is required")
    run = Path(args.model[0])
    policies = ["nocontrol", "throttle", "heuristic"]
    if (run / "best_model.zip").exists():
        policies.append(str(run / "best_model.zip"))
    try:
        given = {"vehicles": args.vehicles, "cv_rate": args.cv_rate}
        config = returns.run_env_config(run, **{k: v for k, v in given.items() if v is not None})
        if config.layout.variant_size:  # a variant (or the mixture): the rule that knows it
            policies.insert(3, "informed")
        rows = returns.episode_returns(
            policies,
            config,
            episode_seeds(args.seed, args.episodes),
            not args.no_progress,
            args.allow_pickle,
        )
    except (ConfigError, ValueError) as err:
        p.error(str(err))
    print(returns.format_rows(rows))
    print(
        f"\nmean over {args.episodes} episodes (seed {args.seed}); terms: episode sum "
        "(per-step mean), unweighted; return: the weighted team reward with the time penalty"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


def _plans(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from sb3_corridor.evaluation import plans
    from sb3_corridor.evaluation.stats import episode_seeds

    if not args.model:
        p.error("plans: give one or more saved models")
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    from sb3_corridor.envs.options import parse_env_kwargs

    given = {k: v for k, v in (("vehicles", args.vehicles), ("cv_rate", args.cv_rate)) if v}
    try:
        given.update(parse_env_kwargs(args.env_kwargs))
    except ConfigError as err:
        p.error(str(err))
    out = []
    for model in args.model:
        try:
            config = None
            if given:  # over the scenario the model was trained on
                from sb3_corridor.saved import SavedModel

                config = SavedModel.read(model, args.allow_pickle).env_config(**given)
            seeds = episode_seeds(args.seed, args.episodes)
            summary = plans.measure(model, config, seeds, not args.no_progress,
                                    args.allow_pickle, args.corridor)  # fmt: skip
        except (ConfigError, ValueError, FileNotFoundError) as err:
            p.error(str(err))
        print(plans.format_summary(summary) + "\n")
        out.append(summary)
    print(f"episodes of seed {args.seed}: planner decision steps of every active CV, mean "
          "probabilities; EMV behind: as the CV knows it (V2X)")  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


def _training(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from pathlib import Path

    from sb3_corridor.results.training_logs import UPDATE_KEYS, update_statistics

    if not args.model:
        p.error("training: give one or more run folders")
    missing = [r for r in args.model if not list(Path(r).glob("tb/*/events.out.tfevents.*"))]
    if missing:
        p.error(f"training: no tensorboard logs (tb/) in {', '.join(missing)}")
    rows = {run: update_statistics(run) for run in args.model}
    names = [k.split("/", 1)[1] for k in UPDATE_KEYS]
    print("| run | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for run, stats in rows.items():
        cells = ["n/a" if stats[k] is None else f"{stats[k]:.4g}" for k in UPDATE_KEYS]
        print(f"| {run} | " + " | ".join(cells) + " |")
    print("\nmean over the last quarter of each run's updates (tensorboard logs)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
