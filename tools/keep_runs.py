"""Keep the small files of a grid's training runs in the repository, so that `plot quality`
redraws their curves from a clone (issue 41: shipped models carry their run files).

    python tools/keep_runs.py logs/grids/seeds-quick-own reports/runs/seeds-quick-own
    python -m sb3_corridor.plot quality --models reports/runs/seeds-quick-own \\
        --baselines throttle heuristic yield-always --out plots/seeds-quick-own

Per run it copies ``config.yml`` (every resolved setting), ``evaluations.json`` (the
periodic validations with their wall clock), ``curriculum.json``, ``run_state.json`` and
``grid_run.json`` (tens of kB in all); ``--monitor RUN_NAME`` also the ``*monitor.csv``
files of the named runs (~0.6 MB each: the training episodes per validation, which the
curves leave at 0 without them). Models and checkpoints stay out (``pretrained/`` ships
the one model the package carries). A run without ``evaluations.json`` (not started) is
skipped and named.

Written by hand: a copy of chosen files; nothing in the grid runner keeps a subset.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

KEPT = ("config.yml", "evaluations.json", "curriculum.json", "run_state.json", "grid_run.json")


def keep(grid_out: Path, dest: Path, monitor: tuple[str, ...] = ()) -> list[Path]:
    """Copy the kept files of every run under ``grid_out/runs`` to ``dest/<run>``; the runs
    copied."""
    runs = grid_out / "runs"
    if not runs.is_dir():
        raise SystemExit(f"keep_runs: no runs folder {runs}")
    copied = []
    for run in sorted(p for p in runs.iterdir() if p.is_dir()):
        if not (run / "evaluations.json").is_file():
            print(f"skipped (no evaluations.json): {run.name}", file=sys.stderr)
            continue
        target = dest / run.name
        target.mkdir(parents=True, exist_ok=True)
        names = [n for n in KEPT if (run / n).is_file()]
        if any(run.name.startswith(m) for m in monitor):
            names += sorted(p.name for p in run.glob("*monitor.csv"))
        for name in names:
            shutil.copy2(run / name, target / name)
        copied.append(target)
    return copied


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("grid_out", type=Path, help="a grid's out folder (holding runs/)")
    parser.add_argument("dest", type=Path, help="where the runs' files go")
    parser.add_argument("--monitor", nargs="*", default=(), metavar="RUN_NAME",
                        help="runs (name prefixes) whose monitor files are kept too")  # fmt: skip
    args = parser.parse_args(argv)
    for path in keep(args.grid_out, args.dest, tuple(args.monitor)):
        print(path)


if __name__ == "__main__":
    main()
