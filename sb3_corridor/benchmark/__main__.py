"""``python -m sb3_corridor.benchmark {env,layers,policy,train,threads,contention,soak}
[--json FILE]``: speed, and load held (``soak``: memory and processes left after many
evaluation episodes through one worker)."""

from __future__ import annotations

import argparse
import json
import sys

from sb3_corridor.algos import ALGORITHM_NAMES
from sb3_corridor.cli_args import add_allow_pickle, output_file, size_threads


def check_scenario(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--scenario``: ``paper`` or ``congested`` for the env target; a ``congested``
    scenario preset for ``train --preset``; nothing else takes it (one line, exit 2)."""
    from sb3_corridor.envs.scenarios import SCENARIOS

    if args.scenario is None:
        return
    if args.target == "soak":
        if args.scenario not in SCENARIOS:
            names = ", ".join(SCENARIOS)
            parser.error(f"--scenario: unknown {args.scenario!r}; choose from {names}")
        return
    if args.target == "env":
        if args.scenario not in ("paper", "congested"):
            parser.error(f"--scenario for env must be paper or congested, got {args.scenario!r}")
    elif args.target == "train" and args.preset:
        congested = [n for n in SCENARIOS if n.startswith("congested")]
        if args.scenario not in congested:
            parser.error(
                f"--scenario for train --preset must be one of {', '.join(congested)}, "
                f"got {args.scenario!r}"
            )
    else:
        parser.error("--scenario applies to the env target and to train --preset only")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m sb3_corridor.benchmark", description=__doc__)
    parser.add_argument(
        "target",
        choices=["env", "layers", "policy", "train", "threads", "contention", "soak"],
        help="what to benchmark",
    )
    parser.add_argument(
        "--json", type=output_file, metavar="FILE", help="also write the result as JSON"
    )
    parser.add_argument(
        "--scenario",
        default=None,
        help="env: the scenario family measured (paper, the default: 6 / 12 / 18 vehicles; "
        "congested: its three density levels); train --preset: the congested scenario "
        "preset trained on (default congested; e.g. congested-mix, congested-incident)",
    )
    parser.add_argument(
        "--min-steps", type=int, default=3000,
        help="env: steps measured per configuration (default 3000)",
    )  # fmt: skip
    parser.add_argument(
        "--min-time", type=float, default=0.3,
        help="layers: seconds measured per point (default 0.3)",
    )  # fmt: skip
    parser.add_argument(
        "--calls", type=int, default=200,
        help="policy: timed calls per policy, median reported (default 200)",
    )  # fmt: skip
    parser.add_argument(
        "--iterations", type=int, default=3,
        help="train, contention: MAPPO rollout + update iterations measured (default 3)",
    )  # fmt: skip
    parser.add_argument(
        "--unsized", action="store_true",
        help="contention: also measure the training pair with SB3_CORRIDOR_THREADS=off "
        "(torch's and OpenMP's default threads), the behaviour before the sizing",
    )  # fmt: skip
    parser.add_argument(
        "--preset", metavar="NAME",
        help="train, contention: train with a --scenario congested preset's settings (e.g. "
        "quick, maneuver) instead of the paper preset's",
    )  # fmt: skip
    parser.add_argument(
        "--unsized-tests", action="store_true",
        help="contention --unsized: the fast tier beside a training unsized too (slow: "
        "it took 712 s instead of 30 s once)",
    )  # fmt: skip
    parser.add_argument(
        "--fixed", type=int, nargs="+", default=[], metavar="N",
        help="contention: also measure with each fixed thread count (SB3_CORRIDOR_THREADS=N), "
        "beside the default (the cores shared by the live tools)",
    )  # fmt: skip
    parser.add_argument(
        "--no-tests", action="store_true",
        help="contention: skip the fast test tier alone / beside a training",
    )  # fmt: skip
    parser.add_argument(
        "--compare", metavar="REF",
        help="train: also measure git revision REF of this checkout, alternating with the "
        "current code, each in a fresh process; prints both and the ratio",
    )  # fmt: skip
    parser.add_argument(
        "--rounds", type=int, default=None,
        help="train --compare: alternating measurements per side (default 2)",
    )  # fmt: skip
    parser.add_argument(
        "--markdown", type=output_file, metavar="FILE", nargs="+",
        help="train --compare, contention: also write the speed table (Markdown) to each "
        "FILE; a FILE holding the markers <!-- benchmark-train --> ... "
        "<!-- /benchmark-train --> (README.md; <!-- benchmark-contention --> for contention) "
        "gets only that block replaced",
    )  # fmt: skip
    parser.add_argument(
        "--algos", nargs="+", default=["mappo", "qmix"], choices=ALGORITHM_NAMES,
        help="threads: algorithms measured (default mappo qmix)",
    )  # fmt: skip
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[0, 1],
        help="threads: trainer torch thread counts, 0 = no --num-threads: the package's "
        "default (the cores shared by the live tools; default 0 1)",
    )  # fmt: skip
    parser.add_argument(
        "-n", "--n-timesteps", type=int, default=30_000,
        help="threads: agent-steps trained per measurement (default 30000)",
    )  # fmt: skip
    parser.add_argument(
        "--episodes", type=int, default=None,
        help="soak: evaluation episodes through the one worker (default 1000)",
    )  # fmt: skip
    parser.add_argument(
        "--policy", default=None,
        help="soak: the policy played: a baseline, a saved .zip or pretrained:<name> "
        "(default heuristic)",
    )  # fmt: skip
    parser.add_argument(
        "--cv-rate", type=float, default=None,
        help="soak: the share of CVs (default 1.0)",
    )  # fmt: skip
    add_allow_pickle(parser)
    args = parser.parse_args(argv)
    # not counted among the live tools: the measurements run in processes of their own,
    # which are (a benchmark of the layers or the env in this process is not a training)
    size_threads(parser, tool=False)
    if args.min_steps < 1:
        parser.error(f"--min-steps must be >= 1, got {args.min_steps}")
    if args.min_time <= 0:
        parser.error(f"--min-time must be > 0, got {args.min_time}")
    if any(n < 1 for n in args.fixed):
        parser.error(f"--fixed: thread counts must be >= 1, got {args.fixed}")
    if args.calls < 1:
        parser.error(f"--calls must be >= 1, got {args.calls}")
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.rounds is not None and args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    contention_only = args.unsized or args.no_tests or args.unsized_tests or args.fixed
    if args.target != "contention" and contention_only:
        parser.error(
            "--unsized, --unsized-tests, --fixed and --no-tests apply to the contention target"
        )
    if args.preset and args.target not in ("train", "contention"):
        parser.error("--preset applies to the train and contention targets only")
    if args.preset and args.compare:
        parser.error("--preset and --compare do not combine (--compare measures the paper preset)")
    check_scenario(parser, args)
    if args.unsized_tests and not args.unsized:
        parser.error("--unsized-tests needs --unsized")
    if args.target != "train" and args.compare:
        parser.error("--compare applies to the train target only")
    if args.markdown and args.target not in ("train", "contention"):
        parser.error("--markdown applies to the train and contention targets only")
    if args.markdown and args.target == "train" and not args.compare:
        parser.error("--markdown needs --compare REF (the table is before / after)")
    if args.rounds is not None and not args.compare:
        parser.error("--rounds needs --compare REF")
    soak_only = (args.episodes, args.policy, args.cv_rate)
    if args.target != "soak" and any(v is not None for v in soak_only):
        parser.error("--episodes, --policy and --cv-rate apply to the soak target only")
    episodes = 1000 if args.episodes is None else args.episodes
    policy = args.policy or "heuristic"
    cv_rate = 1.0 if args.cv_rate is None else args.cv_rate
    if episodes < 1:
        parser.error(f"--episodes must be >= 1, got {episodes}")
    if not 0.0 <= cv_rate <= 1.0:
        parser.error(f"--cv-rate must be in [0, 1], got {cv_rate}")
    if args.n_timesteps < 1:
        parser.error(f"--n-timesteps must be >= 1, got {args.n_timesteps}")
    if any(t < 0 for t in args.threads):
        parser.error(f"--threads must be >= 0, got {args.threads}")
    if args.target == "env":
        from sb3_corridor.benchmark import env as bench

        result = bench.run(min_steps=args.min_steps, scenario=args.scenario or "paper")
    elif args.target == "layers":
        from sb3_corridor.benchmark import layers as bench

        result = bench.run(min_time=args.min_time)
    elif args.target == "policy":
        from sb3_corridor.benchmark import policy as bench

        result = bench.run(calls=args.calls)
    elif args.target == "train":
        from sb3_corridor.benchmark import train as bench

        if args.compare:
            try:
                rounds = 2 if args.rounds is None else args.rounds
                result = bench.run(args.iterations, compare=args.compare, rounds=rounds)
            except (ValueError, RuntimeError) as exc:  # git, or a side's measurement failed
                parser.exit(2, f"error: {exc}\n")
        else:
            result = bench.run(
                iterations=args.iterations,
                preset=args.preset,
                scenario=args.scenario or "congested",
            )
        if args.markdown:
            command = "python -m sb3_corridor.benchmark " + " ".join(argv or sys.argv[1:])
            table = bench.markdown(result, command)
            for path in args.markdown:
                bench.write_table(path, table)
    elif args.target == "contention":
        from sb3_corridor.benchmark import contention as bench

        try:
            result = bench.run(
                args.iterations, not args.no_tests, args.unsized, args.unsized_tests, args.preset,
                fixed=tuple(args.fixed),
            )  # fmt: skip
        except RuntimeError as exc:  # a measurement process failed
            parser.exit(2, f"error: {exc}\n")
        if args.markdown:
            from sb3_corridor.benchmark.train import write_table

            command = "python -m sb3_corridor.benchmark " + " ".join(argv or sys.argv[1:])
            for path in args.markdown:
                write_table(path, bench.markdown(result, command), "benchmark-contention")
    elif args.target == "soak":
        from concurrent.futures.process import BrokenProcessPool

        from sb3_corridor.benchmark import soak as bench
        from sb3_corridor.sim.config import ConfigError

        scenario = args.scenario or "congested"
        try:  # checked here, so that a bad --policy is one line before any worker starts
            config = bench.soak_config(policy, scenario, cv_rate, args.allow_pickle)
        except (ConfigError, ValueError) as exc:
            parser.error(str(exc))
        try:
            result = bench.run(episodes, scenario, policy, cv_rate,
                               allow_pickle=args.allow_pickle, config=config)  # fmt: skip
        except BrokenProcessPool:  # what a soak looks for: not re-run on a fresh worker
            parser.exit(1, "error: the soak's worker died (a crash or the OOM killer)\n")
    else:
        from sb3_corridor.benchmark import threads as bench

        result = bench.run(tuple(args.algos), tuple(args.threads), args.n_timesteps)
    print(bench.format_rows(result))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
