"""Solo against side by side: does each process keep its share of shared cores?

Two workloads, each measured alone and then beside another process, in fresh processes:

* ``training``: :func:`sb3_corridor.benchmark.train.measure` (MAPPO at the paper
  preset's hyperparameters, 4 SUMO processes; or ``preset``: a ``--scenario congested``
  preset's, e.g. ``maneuver``) once alone, then two copies started together.
  ``ratio`` = a copy's rate beside the other / the solo rate; a fair share of
  2 cores between two trainings is 0.5, and the target is >= 0.4 for each copy.
* ``tests`` (in a checkout with ``tests/``): the fast tier (``pytest -m "not slow"``)
  alone, then beside one training copy (started first, stopped when the tests end).
  ``ratio`` = beside / alone wall time; the target is <= 2.

The processes run as the tools run themselves (:mod:`sb3_corridor.threads`);
``fixed=(1, 2)`` also measures them with each fixed count (``SB3_CORRIDOR_THREADS=N``),
the settings the shared default is compared with; ``unsized=True`` with
``SB3_CORRIDOR_THREADS=off`` (torch's and OpenMP's defaults: one spinning intra-op
thread per core), the behaviour before that module, and ``unsized_tests`` the fast tier
that way too (it took 712 s beside a training once: off by default).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from sb3_corridor.benchmark.train import measurement_result, start_measurement
from sb3_corridor.threads import ENV_VAR

LONG_ITERATIONS = 1000  # the training beside the tests: stopped when they end


def _tree() -> Path:
    return Path(__file__).resolve().parents[2]  # the tree holding this sb3_corridor


SHARED, OFF = "shared", "off"  # the thread settings besides a fixed count ("1", "2", ...)
LABELS = {SHARED: "shared (the default: the cores / the live tools)", OFF: "off (library defaults)"}


def _env(setting: str | bool) -> dict[str, str]:
    """The child's ``SB3_CORRIDOR_THREADS`` for a setting (``True``: off, ``False``: the
    shared default, whatever this process's environment says)."""
    setting = {True: OFF, False: SHARED}.get(setting, setting)  # type: ignore[arg-type]
    return {ENV_VAR: "" if setting == SHARED else str(setting)}


def label(setting: str) -> str:
    """A setting's row label."""
    return LABELS.get(setting) or f"fixed {setting} ({ENV_VAR}={setting})"


def training(
    iterations: int, unsized: bool | str = False, preset: str | None = None
) -> dict[str, Any]:
    """Rates of one training alone and of two side by side (``unsized``: the thread
    setting, :func:`_env`)."""
    root, env = _tree(), _env(unsized)
    solo = measurement_result(start_measurement(root, iterations, env, preset), root)
    pair = [start_measurement(root, iterations, env, preset) for _ in range(2)]
    both = [measurement_result(p, root) for p in pair]
    rate = solo["agent_steps_per_s"]
    return {
        "solo_agent_steps_per_s": rate,
        "side_by_side_agent_steps_per_s": [r["agent_steps_per_s"] for r in both],
        "ratios": [round(r["agent_steps_per_s"] / rate, 2) for r in both],
    }


def _fast_tier(root: Path, env: dict[str, str]) -> float:
    """Wall seconds of the fast test tier (raises if it fails)."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-m", "not slow", "-p", "no:cacheprovider"]
    t = time.perf_counter()
    res = subprocess.run(
        cmd, cwd=root, env={**os.environ, **env}, capture_output=True, text=True, check=False
    )
    if res.returncode:
        tail = res.stdout.strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"the fast tier failed: {tail[0]}")
    return time.perf_counter() - t


def tests(
    unsized: bool | str = False, warmup_s: float = 15.0, preset: str | None = None
) -> dict[str, Any] | None:
    """Fast-tier wall time alone and beside one training; None outside a checkout."""
    root, env = _tree(), _env(unsized)
    if not (root / "tests" / "conftest.py").is_file():
        return None
    alone = _fast_tier(root, env)
    trainer = start_measurement(root, LONG_ITERATIONS, env, preset)
    try:
        time.sleep(warmup_s)  # the training's start-up (SUMO, first reset) is not its load
        beside = _fast_tier(root, env)
    finally:
        trainer.kill()
        trainer.communicate()
    return {"alone_s": round(alone, 1), "beside_training_s": round(beside, 1),
            "ratio": round(beside / alone, 2)}  # fmt: skip


def measure_variant(
    iterations: int, with_tests: bool, unsized: bool | str, preset: str | None = None
) -> dict[str, Any]:
    """Both workloads with one thread setting (module docstring; ``unsized``: ``True`` /
    ``"off"``, ``False`` / ``"shared"``, or a fixed count as text)."""
    setting = {True: OFF, False: SHARED}.get(unsized, unsized)  # type: ignore[arg-type]
    out: dict[str, Any] = {
        "threads": label(str(setting)),
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "iterations": iterations,
        "workload": f"congested --preset {preset}" if preset else "paper preset",
        "training": training(iterations, unsized, preset),
    }
    if with_tests:
        out["tests"] = tests(unsized, preset=preset)
    return out


def run(
    iterations: int = 2,
    with_tests: bool = True,
    unsized: bool = False,
    unsized_tests: bool = False,
    preset: str | None = None,
    fixed: tuple[int, ...] = (),
) -> dict[str, Any]:
    """The default (shared) measurement, then one per ``fixed`` count (``SB3_CORRIDOR_THREADS
    =N``, tests included), and with ``unsized`` the library defaults' after them."""
    runs = [measure_variant(iterations, with_tests, SHARED, preset)]
    runs += [measure_variant(iterations, with_tests, str(n), preset) for n in fixed]
    if unsized:
        runs.append(measure_variant(iterations, with_tests and unsized_tests, True, preset))
    return {"runs": runs}


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text summary of :func:`run`'s result."""
    lines = []
    for r in result["runs"]:
        tr = r["training"]
        lines += [
            f"threads: {r['threads']}, cores: {r['cores']}",
            f"  training alone: {tr['solo_agent_steps_per_s']} agent-steps/s",
            f"  two trainings side by side: {tr['side_by_side_agent_steps_per_s']} "
            f"agent-steps/s, ratios to alone {tr['ratios']} (fair share 0.5, target >= 0.4)",
        ]
        te = r.get("tests")
        if te:
            lines.append(
                f"  fast tier: {te['alone_s']} s alone, {te['beside_training_s']} s beside a "
                f"training, ratio {te['ratio']} (target <= 2)"
            )
    return "\n".join(lines)


def markdown(result: dict[str, Any], command: str) -> str:
    """The docs table of a :func:`run` result (a row per thread setting)."""
    results = result["runs"]
    out = [
        "| threads | workload | training alone [agent-steps/s] | "
        "two side by side [agent-steps/s] | "
        "ratio to alone (target >= 0.4) | fast tier alone [s] | beside a training [s] | "
        "ratio (target <= 2) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        tr, te = r["training"], r.get("tests") or {}
        pair = " / ".join(str(v) for v in tr["side_by_side_agent_steps_per_s"])
        ratios = " / ".join(f"{v:.2f}" for v in tr["ratios"])
        out.append(
            f"| {r['threads']} | {r.get('workload', 'paper preset')} | "
            f"{tr['solo_agent_steps_per_s']} | {pair} | {ratios} | "
            f"{te.get('alone_s', 'n/a')} | {te.get('beside_training_s', 'n/a')} | "
            f"{te.get('ratio', 'n/a')} |"
        )
    out += ["", f"({results[0]['cores']} cores, {results[0]['iterations']} MAPPO iterations "
            f"per measurement; `{command}`)"]  # fmt: skip
    return "\n".join(out)
