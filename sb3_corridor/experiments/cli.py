"""``python -m sb3_corridor.experiments``: regenerate the paper's tables from our own runs.

Examples::

    python -m sb3_corridor.experiments penetration --models logs --episodes 100
    python -m sb3_corridor.experiments all --models logs/compare --jobs 2
    python -m sb3_corridor.experiments compute --models logs
    python -m sb3_corridor.experiments benchmark --episodes 100      # reports/benchmark.md
    python -m sb3_corridor.experiments headroom --episodes 100       # reports/headroom.md
    python -m sb3_corridor.experiments grid SPEC.yml [--dry-run]     # train + evaluate a grid

The tables run on the ``paper`` scenario (their columns are the paper's vehicle counts);
``benchmark`` (the congested family beside paper), ``headroom`` (the variants) and ``grid``
are their own tools with their own options (``experiments benchmark --help``...), and
take them before or after their name.

``--models`` is searched for run folders (``config.yml`` + ``best_model.zip``, as
``python -m sb3_corridor.train`` writes them); each is recognised as a table row
(``results.methods``) and runs of one method (seeds) are pooled. Cells are cached
under ``<out>/cells``: rerunning after an interruption evaluates only what is missing.
Reports: ``<out>/<table>.md`` + ``.json`` and the index ``<out>/README.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sb3_corridor.cli_args import add_allow_pickle, output_folder, seed, size_threads
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.stats import delay_removed, episode_seeds
from sb3_corridor.experiments.tables import BASELINE_ROWS, COMPUTE, EXPERIMENTS, TABLES, TableSpec
from sb3_corridor.results.cells import CellCache, evaluate_cell, pooled
from sb3_corridor.results.methods import METHODS, base_key, discover, rows_of, run_budget
from sb3_corridor.results.report import provenance, write
from sb3_corridor.results.training_logs import run_facts, shared_time_share
from sb3_corridor.sim.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.experiments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "experiment",
        choices=[*EXPERIMENTS, "all", *SUBTOOLS],
        help="which table(s) of the paper (on the paper scenario, with the runs trained on "
        "it); benchmark: the baselines and learned rows on the congested family and paper; "
        "headroom: the rules on the variants (closed lane, junction, two EMVs); grid: "
        "train, evaluate and report an experiment grid from a YAML spec (each: "
        "python -m sb3_corridor.experiments NAME --help)",
    )
    p.add_argument("--models", default="logs", help="folder searched for trained runs")
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (default 100)")
    p.add_argument("--seed", type=seed, default=1, help="root of the evaluation seed list")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument(
        "--out", type=output_folder, default="reports", help="report folder (default reports)"
    )
    add_allow_pickle(p)
    return p


def run_table(
    spec: TableSpec, found: dict[str, list[Path]], args: argparse.Namespace, argv: list[str]
) -> dict[str, Any]:
    """Evaluate every cell of ``spec`` (cached) and return the table result."""
    cache = CellCache(args.out)
    seeds = episode_seeds(args.seed + spec.seed_offset, args.episodes)
    keys = [*BASELINE_ROWS, *(k for m in spec.rows for k in rows_of(m, found))]
    cells = [(c, k, p) for c in spec.columns for k in keys for p in _policies(k, found)]
    rows: dict[str, dict[str, Any]] = {k: {} for k in keys}
    for column in spec.columns:
        config = EnvConfig.from_kwargs(**column.env)
        for key in keys:
            results = []
            for policy in _policies(key, found):
                n = cells.index((column, key, policy)) + 1
                print(f"[{spec.name} {n}/{len(cells)}] {key} @ {column.label}", flush=True)
                result, cached = evaluate_cell(
                    cache, policy, config, seeds, args.jobs, args.allow_pickle
                )
                if cached:
                    print("  cached", flush=True)
                results.append(result)
            rows[key][column.key] = pooled(results)
        floor = rows["empty"][column.key]["t_emv"]["mean"]
        base = rows["nocontrol"][column.key]["t_emv"]["mean"]
        for key in keys:
            cell = rows[key][column.key]
            cell["delay_removed"] = delay_removed(cell["t_emv"]["mean"], base, floor)

    if "sample_episodes" in spec.metrics:
        for key in keys:
            if key in found:
                facts = [run_facts(p)["sample_episodes"] for p in found[key]]
                facts = [f for f in facts if f is not None]
                rows[key][spec.columns[0].key]["sample_episodes"] = (
                    float(np.mean(facts)) if facts else None
                )
    return {
        "name": spec.name,
        "title": spec.title,
        "paper": spec.paper,
        "episodes": args.episodes,
        "seed": args.seed + spec.seed_offset,
        "columns": [{"key": c.key, "label": c.label, "env": c.env} for c in spec.columns],
        "metrics": list(spec.metrics),
        "rows": rows,
        "models": {k: [str(p) for p in v] for k, v in found.items()},
        "budgets": _budgets(found),
        "meta": provenance(argv),
    }


def _budgets(found: dict[str, list[Path]]) -> dict[str, float]:
    """Training budget (agent-steps) of each trained row."""
    return {k: run_budget(v[0]) for k, v in found.items()}


def _policies(key: str, found: dict[str, list[Path]]) -> list[str]:
    base = METHODS[base_key(key)].baseline
    return [base] if base else [str(p) for p in found[key]]


def run_compute(
    found: dict[str, list[Path]], argv: list[str], allow_pickle: bool = False
) -> dict[str, Any]:
    """Table VIII: inference time, training time and parameters of each trained method."""
    from sb3_corridor.experiments.compute import inference_ms, parameter_count

    rows: dict[str, dict[str, Any]] = {}
    run_dirs = [p.parent for models in found.values() for p in models]
    for key, models in found.items():
        facts = [run_facts(p) for p in models]
        hours = [f["train_h"] for f in facts if f["train_h"] is not None]
        shared = [shared_time_share(p.parent, run_dirs) for p in models]
        shared = [s for s in shared if s is not None]
        print(f"[compute] {key}: timing inference", flush=True)
        rows[key] = {
            "runs": len(models),
            "inference_ms": inference_ms(models[0], allow_pickle=allow_pickle),
            "train_h": float(np.mean(hours)) if hours else None,
            "shared_pct": 100.0 * float(np.mean(shared)) if shared else None,
            "train_episodes": float(np.mean([f["train_episodes"] for f in facts])),
            "params": parameter_count(models[0], allow_pickle),
        }
    return {
        "name": COMPUTE,
        "title": "Computational performance",
        "paper": "Table VIII",
        "columns": [{"key": "all", "label": "", "env": {}}],
        "metrics": ["inference_ms", "train_h", "shared_pct", "train_episodes", "params"],
        "rows": rows,
        "budgets": _budgets(found),
        "notes": [
            "Inference: median ms of `model.predict` for the 12 observations of one control "
            "step (18 vehicles, 12 CVs), 1 CPU thread. Training: wall time of the run folder's "
            "monitor files (periodic evaluations included), on the machine above; shared: % "
            "of that time another run of this report was training on the same machine "
            "(from the monitor files' timestamps), which slows both down. Parameters: "
            "trainable parameters of the saved policy (actor + critic / mixer)."
        ],
        "models": {k: [str(p) for p in v] for k, v in found.items()},
        "meta": provenance(argv),
    }


# the experiments that are tools of their own: name -> the module whose ``main`` runs it
SUBTOOLS = {
    "benchmark": "sb3_corridor.experiments.benchmark",
    "headroom": "sb3_corridor.experiments.headroom",
    "grid": "sb3_corridor.grid.scheduler",
}
# options of this parser that take a value: a subtool's name right after one is that value
_VALUED = {"--models", "--episodes", "--seed", "--jobs", "--out"}


def split_subtool(argv: list[str]) -> tuple[str, list[str]] | None:
    """(subtool, its arguments) when ``argv`` names one of :data:`SUBTOOLS` as the
    experiment, wherever it stands (``--episodes 10 benchmark`` as ``benchmark --episodes
    10``); ``None`` for the paper's tables."""
    for i, token in enumerate(argv):
        if token.startswith("-"):
            continue
        if i > 0 and argv[i - 1] in _VALUED:
            continue  # the value of an option (a folder named 'grid', say)
        if token in SUBTOOLS:
            return token, argv[:i] + argv[i + 1 :]
        return None  # the first positional is a table name (or a bad one: the parser says)
    return None


def main(argv: list[str] | None = None) -> int:
    import importlib

    argv = sys.argv[1:] if argv is None else argv
    sub = split_subtool(argv)
    if sub is not None:
        return importlib.import_module(SUBTOOLS[sub[0]]).main(sub[1])
    parser = build_parser()
    if "--scenario" in argv or any(a.startswith("--scenario=") for a in argv):
        parser.error(
            "scenario: the paper's tables run on 'paper' only (their columns are the paper's "
            "vehicle counts); congested and its variants: python -m "
            "sb3_corridor.experiments benchmark, or headroom --scenario NAME"
        )
    args = parser.parse_args(argv)
    size_threads(parser)
    for name in ("episodes", "jobs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    try:
        found = discover(args.models)
    except FileNotFoundError as err:
        parser.error(str(err))
    if not found:
        print(f"warning: no trained runs under {args.models}; only baselines are evaluated")
    else:
        summary = ", ".join(f"{k} x{len(v)}" for k, v in sorted(found.items()))
        print(f"runs found under {args.models}: {summary}")
    from sb3_corridor.algos.registry import check_model  # imports torch: after the sizing

    try:  # every model file is checked before any cell starts (one line if refused)
        for paths in found.values():
            for path in paths:
                check_model(path, args.allow_pickle)
    except ValueError as err:
        parser.error(str(err))
    names = EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    try:
        for name in names:
            table = run_compute(found, argv, args.allow_pickle) if name == COMPUTE else None
            if table is None:
                table = run_table(TABLES[name], found, args, argv)
            md, _ = write(table, args.out)
            print(f"wrote {md}")
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
