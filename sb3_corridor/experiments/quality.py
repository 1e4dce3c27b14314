"""Time to quality: each run's periodic evaluations as delay removed, beside the baselines.

For every training run under a folder (a folder with ``evaluations.json``), the
baselines (``nocontrol`` for the 0 % line, ``throttle``, ``heuristic``...) are evaluated
on the run's own evaluation cell (its ``eval_env`` and seeds, ``training.run``), through
the cell cache, so each evaluation's T_EMV becomes the share of the avoidable delay
removed on exactly the episodes the baselines ran. ``time_to`` reads the wall clock (and
agent-steps) at which a run first reached a level, e.g. 90 % of the rule's share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.stats import delay_removed
from sb3_corridor.results.cells import CellCache, evaluate_cell
from sb3_corridor.results.training_logs import learning_curve


def run_folders(models: str | Path) -> list[Path]:
    """Every run folder (holding ``evaluations.json`` and ``config.yml``) under ``models``."""
    root = Path(models)
    if not root.is_dir():
        raise FileNotFoundError(f"models: no folder {str(root)!r}")
    return sorted(
        p.parent for p in root.rglob("evaluations.json") if (p.parent / "config.yml").is_file()
    )


def eval_cell(run_dir: Path) -> tuple[EnvConfig, list[int]]:
    """The env config and seeds of a run's periodic evaluation, as its ``config.yml``
    resolves them (``training.settings``)."""
    from sb3_corridor.training.settings import RunSettings

    evaluation = RunSettings.from_config(run_dir).evaluation
    return evaluation.config, list(evaluation.seeds)


def group_name(run_dir: Path, root: Path) -> str:
    """``algo/preset`` of a run folder ``.../<algo>/<preset>_<N>`` (its seeds pooled)."""
    rel = run_dir.relative_to(root) if run_dir != root else Path(run_dir.name)
    head, _, tail = rel.name.rpartition("_")
    name = head if tail.isdigit() else rel.name
    return str(rel.parent / name) if rel.parent != Path(".") else name


def quality(
    models: str | Path, baselines: tuple[str, ...] = ("throttle", "heuristic"), jobs: int = 1
) -> dict[str, Any]:
    """Every run's curve as delay removed, with the baselines of its evaluation cell.

    :returns: ``{"runs": [{"group", "run", "timesteps", "wall_s", "removed", "t_emv",
        "baselines": {name: removed}}]}``
    """
    root = Path(models)
    cache = CellCache(root)
    runs = []
    for run_dir in run_folders(root):
        config, seeds = eval_cell(run_dir)
        t = {
            p: evaluate_cell(cache, p, config, seeds, jobs)[0]["t_emv"]["mean"]
            for p in ("nocontrol", *baselines)
        }
        floor = config.scenario.emv_floor_time
        curve = learning_curve(run_dir)
        runs.append(
            {
                "group": group_name(run_dir, root),
                "run": str(run_dir),
                "timesteps": curve["timesteps"],
                "wall_s": curve["wall_s"],
                "t_emv": curve["t_emv"],
                "collision_rate": curve["collision_rate"],
                "removed": [delay_removed(x, t["nocontrol"], floor) for x in curve["t_emv"]],
                "baselines": {p: delay_removed(t[p], t["nocontrol"], floor) for p in baselines},
                "episodes": len(seeds),
            }
        )
    if not runs:
        raise FileNotFoundError(f"models: no run with evaluations.json under {str(root)!r}")
    return {"runs": runs}


def time_to(run: dict[str, Any], level: float) -> tuple[float, int] | None:
    """(wall seconds, agent-steps) of the run's first evaluation at >= ``level`` delay
    removed with no collision; ``None`` if it never got there."""
    for wall, steps, removed, collided in zip(
        run["wall_s"], run["timesteps"], run["removed"], run["collision_rate"], strict=True
    ):
        if removed is not None and removed >= level and not collided:
            return wall, steps
    return None


def format_quality(result: dict[str, Any], reference: str = "heuristic", share: float = 0.9) -> str:
    """Markdown: per run, the best delay removed, every baseline's on the run's evaluation
    cell (the reference first), and the time to ``share`` x the reference's."""
    others = {b for run in result["runs"] for b in run["baselines"]} - {reference}
    names = [reference, *sorted(others)]
    lines = [
        f"| run | evaluations | best removed | {' | '.join(names)} | time to {share:.0%} of "
        f"{reference} [min] | agent-steps then |",
        "|---" * (len(names) + 5) + "|",
    ]
    for run in result["runs"]:
        ref = run["baselines"].get(reference)
        best = max((r for r in run["removed"] if r is not None), default=None)
        hit = time_to(run, share * ref) if ref is not None else None
        fmt = lambda v: "n/a" if v is None else f"{100 * v:.0f} %"  # noqa: E731
        when = f"{hit[0] / 60:.1f}" if hit else "not reached"
        steps = f"{hit[1]:,}" if hit else ""
        cells = " | ".join(fmt(run["baselines"].get(b)) for b in names)
        lines.append(
            f"| {run['run']} | {len(run['removed'])} | {fmt(best)} | {cells} | {when} | {steps} |"
        )
    return "\n".join(lines)
