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
the one model the package carries). A run that has not reached its budget
(``run_state.json`` below the config's ``n_timesteps``: stopped, to be resumed) is skipped
and named, unless ``--unfinished``.

Written by hand: a copy of chosen files; nothing in the grid runner keeps a subset.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import yaml

KEPT = ("config.yml", "evaluations.json", "curriculum.json", "run_state.json", "grid_run.json")


def finished(run: Path) -> bool:
    """Whether the run reached its budget (its checkpoint state against its config)."""
    state, config = run / "run_state.json", run / "config.yml"
    if not (state.is_file() and config.is_file()):
        return False
    budget = float((yaml.safe_load(config.read_text()) or {}).get("n_timesteps", "inf"))
    return float(json.loads(state.read_text()).get("timesteps", 0)) >= budget


def keep(
    grid_out: Path, dest: Path, monitor: tuple[str, ...] = (), unfinished: bool = False
) -> list[Path]:
    """Copy the kept files of every finished run (any run with ``unfinished``) under
    ``grid_out/runs`` to ``dest/<run>``; the runs copied."""
    runs = grid_out / "runs"
    if not runs.is_dir():
        raise SystemExit(f"keep_runs: no runs folder {runs}")
    copied = []
    for run in sorted(p for p in runs.iterdir() if p.is_dir()):
        if not (run / "evaluations.json").is_file() or not (unfinished or finished(run)):
            print(f"skipped (not finished): {run.name}", file=sys.stderr)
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
    parser.add_argument("--unfinished", action="store_true",
                        help="keep runs that stopped before their budget too")  # fmt: skip
    args = parser.parse_args(argv)
    for path in keep(args.grid_out, args.dest, tuple(args.monitor), args.unfinished):
        print(path)


if __name__ == "__main__":
    main()
