"""Facts read from training run folders: learning curves, sample efficiency, wall time.

Nothing here reruns anything: it reads ``evaluations.json`` (periodic evaluation on fixed
seeds), the ``*monitor.csv`` files (one row per finished episode of one agent slot, with
its length and the wall time since the run (re)started) and ``config.yml``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

SAMPLE_EFFICIENCY_LEVEL = 0.9


def _monitor_rows(run_dir: Path) -> list[tuple[float, int]]:
    """(absolute end time, episode length) of every slot-episode, in time order."""
    rows = []
    for path in sorted(run_dir.glob("*monitor.csv")):
        with path.open() as fh:
            header = json.loads(fh.readline().lstrip("#"))
            for row in csv.DictReader(fh):
                rows.append((header["t_start"] + float(row["t"]), int(row["l"])))
    return sorted(rows)


def _first_start(run_dir: Path) -> float | None:
    """The earliest ``t_start`` of the run's monitor files (``None`` without any)."""
    starts = []
    for path in run_dir.glob("*monitor.csv"):
        with path.open() as fh:
            starts.append(float(json.loads(fh.readline().lstrip("#"))["t_start"]))
    return min(starts) if starts else None


def slots_per_env(run_dir: Path) -> int:
    """Agent slots per simulation of a run (from its ``config.yml``)."""
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.run_config import read_run_config

    env = dict(read_run_config(run_dir).get("env") or {})
    if env.get("n_agent_slots"):
        return int(env["n_agent_slots"])
    env["schedule_file"] = None  # the run's schedule file need not exist any more
    return EnvConfig.from_kwargs(**env).agent_slots if env else 1


def learning_curve(run_dir: str | Path) -> dict[str, list[float]]:
    """``{"timesteps", "episodes", "wall_s", "t_emv", "collision_rate"}`` of the periodic
    evaluations.

    ``episodes`` is the number of training episodes (simulations) finished by each
    evaluation, from the monitor files. ``wall_s`` is the run's wall clock at each
    evaluation: the entry's own (``callbacks.evaluation``), or for runs saved before it
    was recorded, the end of the last training episode before it, from the first
    monitor file's start (a resumed run's time while killed is counted there).
    """
    run_dir = Path(run_dir)
    evals = json.loads((run_dir / "evaluations.json").read_text())
    rows = _monitor_rows(run_dir)
    cum_steps = np.cumsum([length for _, length in rows]) if rows else np.zeros(0)
    slots = slots_per_env(run_dir)
    curve: dict[str, list[float]] = {
        "timesteps": [],
        "episodes": [],
        "wall_s": [],
        "t_emv": [],
        "collision_rate": [],
    }
    start = _first_start(run_dir)
    for e in evals:
        # slot-episodes finished before this many agent-steps, per simulation
        done = int(np.searchsorted(cum_steps, e["timesteps"], side="right"))
        curve["timesteps"].append(e["timesteps"])
        curve["episodes"].append(done / slots)
        if "wall_s" in e:
            curve["wall_s"].append(float(e["wall_s"]))
        else:
            last = rows[done - 1][0] if done and start is not None else start
            curve["wall_s"].append(float(last - start) if start is not None else float("nan"))
        curve["t_emv"].append(e["t_emv"]["mean"])
        curve["collision_rate"].append(e["collision_rate"])
    return curve


def sample_episodes(run_dir: str | Path, level: float = SAMPLE_EFFICIENCY_LEVEL) -> float | None:
    """Training episodes until the evaluation first reached ``level`` of the final one.

    Performance is 1 / T_EMV (higher is better), so "90 % of final performance" is the
    first evaluation with T_EMV <= T_final / 0.9. ``None`` without evaluations.
    """
    curve = learning_curve(run_dir)
    if not curve["t_emv"]:
        return None
    target = curve["t_emv"][-1] / level
    for episodes, t in zip(curve["episodes"], curve["t_emv"], strict=True):
        if t <= target:
            return episodes
    return curve["episodes"][-1]


def training_intervals(run_dir: str | Path) -> list[tuple[float, float]]:
    """(start, end) Unix times of each (re)start of a run, from its monitor files."""
    out = []
    for path in Path(run_dir).glob("*monitor.csv"):
        with path.open() as fh:
            start = float(json.loads(fh.readline().lstrip("#"))["t_start"])
            ts = [float(row["t"]) for row in csv.DictReader(fh)]
        if ts:
            out.append((start, start + max(ts)))
    return sorted(out)


def training_hours(run_dir: str | Path) -> float | None:
    """Wall-clock training time (evaluations included) summed over (re)starts, in hours."""
    total = sum(end - start for start, end in training_intervals(run_dir))
    return total / 3600.0 if total else None


def _merged(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for start, end in sorted(intervals):
        if out and start <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out


def shared_time_share(run_dir: str | Path, others: list[str | Path]) -> float | None:
    """Share of a run's training wall time during which one of ``others`` trained too.

    Two runs on one 2-core machine slow each other down, so a wall time measured while
    another run shared the machine overstates the run's cost; this says by how much of its
    time. Only the runs in ``others`` are seen (not evaluations or runs elsewhere).
    """
    me = Path(run_dir).resolve()
    mine = training_intervals(me)
    theirs = _merged(
        [iv for o in others if Path(o).resolve() != me for iv in training_intervals(o)]
    )
    total = sum(end - start for start, end in mine)
    if not total:
        return None
    overlap = sum(max(0.0, min(e1, e2) - max(s1, s2)) for s1, e1 in mine for s2, e2 in theirs)
    return overlap / total


def run_facts(model_path: str | Path) -> dict[str, Any]:
    """Sample efficiency, hours and episodes of the run a ``best_model.zip`` belongs to."""
    run_dir = Path(model_path).parent
    curve = learning_curve(run_dir) if (run_dir / "evaluations.json").exists() else None
    rows = _monitor_rows(run_dir)
    return {
        "run": str(run_dir),
        "sample_episodes": sample_episodes(run_dir) if curve else None,
        "train_h": training_hours(run_dir),
        "train_episodes": len(rows) / slots_per_env(run_dir),
        "curve": curve,
    }


UPDATE_KEYS = (
    "train/explained_variance",
    "train/approx_kl",
    "train/clip_fraction",
    "train/entropy_loss",
    "train/actor_grad_norm",
    "train/critic_grad_norm",
)


def update_statistics(
    run_dir: str | Path, keys: tuple[str, ...] = UPDATE_KEYS, tail: float = 0.25
) -> dict[str, float | None]:
    """Mean of each logged update statistic over the last ``tail`` share of a run's
    updates (NaN entries left out), read from its tensorboard event files (``tb/``);
    ``None`` where not logged."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    series: dict[str, list[tuple[int, float]]] = {k: [] for k in keys}
    for events in sorted(Path(run_dir).glob("tb/*/events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for key in keys:
            if key in acc.Tags().get("scalars", []):
                series[key] += [(e.step, e.value) for e in acc.Scalars(key)]
    out: dict[str, float | None] = {}
    for key, points in series.items():
        values = [v for _, v in sorted(points)]
        last = np.asarray(values[-max(1, round(len(values) * tail)) :], dtype=float)
        last = last[np.isfinite(last)]  # an update without a policy step logs NaN
        out[key] = float(last.mean()) if last.size else None
    return out
