"""``python -m sb3_corridor.benchmark {env} [--json FILE]``."""

from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_corridor.benchmark", description=__doc__)
    parser.add_argument("target", choices=["env"], help="what to benchmark")
    parser.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    parser.add_argument(
        "--min-steps",
        type=int,
        default=3000,
        help="steps measured per configuration (default 3000)",
    )
    args = parser.parse_args(argv)
    if args.min_steps < 1:
        parser.error("--min-steps must be >= 1")
    from sb3_corridor.benchmark import env as bench_env

    result = bench_env.run(min_steps=args.min_steps)
    print(bench_env.format_rows(result))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
