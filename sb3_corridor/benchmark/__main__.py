"""``python -m sb3_corridor.benchmark {env,layers,policy,train} [--json FILE]``: speed figures."""

from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m sb3_corridor.benchmark", description=__doc__)
    parser.add_argument(
        "target", choices=["env", "layers", "policy", "train"], help="what to benchmark"
    )
    parser.add_argument("--json", metavar="FILE", help="also write the result as JSON")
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
        help="train: MAPPO rollout + update iterations measured (default 3)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.min_steps < 1:
        parser.error(f"--min-steps must be >= 1, got {args.min_steps}")
    if args.min_time <= 0:
        parser.error(f"--min-time must be > 0, got {args.min_time}")
    if args.calls < 1:
        parser.error(f"--calls must be >= 1, got {args.calls}")
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.target == "env":
        from sb3_corridor.benchmark import env as bench

        result = bench.run(min_steps=args.min_steps)
    elif args.target == "layers":
        from sb3_corridor.benchmark import layers as bench

        result = bench.run(min_time=args.min_time)
    elif args.target == "policy":
        from sb3_corridor.benchmark import policy as bench

        result = bench.run(calls=args.calls)
    else:
        from sb3_corridor.benchmark import train as bench

        result = bench.run(iterations=args.iterations)
    print(bench.format_rows(result))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
