"""Load held: many evaluation episodes through one worker, its memory and what is left.

The evaluation runner reuses one env and one policy per worker for every episode of a
task (``evaluation.runner._worker_episode``), so a leak per episode (a SUMO route file,
a libsumo handle, a torch graph kept alive, a growing log) adds up over a benchmark's
thousands of episodes. This runs ``episodes`` episodes of one policy through a pool of
one spawned worker, exactly as ``evaluate --jobs 1`` from a training process does, and
asks the worker for its resident memory after the first episode (libsumo, torch and the
policy loaded: the baseline) and at ten points after; then it closes the pool and counts
the processes left behind: children of this process, and SUMO processes (``sumo*``)
that were not running before it started.

    python -m sb3_corridor.benchmark soak --episodes 1000 --scenario congested --policy heuristic
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation import runner
from sb3_corridor.progress import progress_bar

SEED_ROOT = 7_000_000  # episode seeds: apart from the benchmark's and training's
POINTS = 10  # memory read this many times after the first episode


def worker_rss_mb() -> float:
    """Resident memory of the calling process [MB] (Linux ``/proc``; psutil elsewhere)."""
    statm = Path("/proc/self/statm")
    if statm.exists():
        return int(statm.read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    import psutil  # not a dependency on Linux, where /proc answers

    return psutil.Process().memory_info().rss / 2**20


def _processes() -> list[tuple[int, int, str]]:
    """(pid, parent pid, command name) of every process (Linux ``/proc``)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # ended while listed
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        ppid = int(text[text.rindex(")") + 2 :].split()[1])
        out.append((int(stat.parent.name), ppid, name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except OSError:
        return ""


def left_behind(before: set[int]) -> dict[str, list[int]]:
    """This process's live children, and SUMO processes not in ``before`` (pids).
    multiprocessing's resource tracker is not counted: it ends with this process."""
    procs = _processes()
    me = os.getpid()
    children = (p for p, pp, _ in procs if pp == me)
    return {
        "children": sorted(p for p in children if "resource_tracker" not in _cmdline(p)),
        "sumo": sorted(p for p, _, n in procs if n.startswith("sumo") and p not in before),
    }


def soak_config(
    policy: str, scenario: str | None, cv_rate: float, allow_pickle: bool = False
) -> EnvConfig:
    """The checked env config of a soak (``ValueError`` / ``ConfigError``, one line):
    the policy exists and fits the scenario (``congested`` by default)."""
    runner.check_policy(policy, allow_pickle)
    config = EnvConfig.from_kwargs(scenario=scenario or "congested", cv_rate=cv_rate)
    runner.runner_config(policy, config, allow_pickle=allow_pickle)  # a model that fits
    return config


def run(
    episodes: int = 1000, scenario: str = "congested", policy: str = "heuristic",
    cv_rate: float = 1.0, progress: bool = True, allow_pickle: bool = False,
    config: EnvConfig | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Run ``episodes`` episodes of ``policy`` on ``scenario`` through one worker; returns
    the memory curve (episode, MB), the growth from the first episode to the last, the
    wall time per episode at the start and the end, and the processes left behind.
    ``config``: the :func:`soak_config` of these arguments when the caller checked them."""
    if config is None:
        config = soak_config(policy, scenario, cv_rate, allow_pickle)
    config_json = json.dumps(config.to_dict())
    sumo_before = {p for p, _, n in _processes() if n.startswith("sumo")}
    marks = sorted({1, *(round(episodes * k / POINTS) for k in range(1, POINTS + 1))} - {0})
    curve: list[tuple[int, float]] = []
    times: list[float] = []
    bar = progress_bar(total=episodes, desc="episodes", unit="ep", enabled=progress)
    try:
        with runner.worker_pool(1) as pool:  # BrokenProcessPool: a finding, not retried
            for i in range(episodes):
                t = time.perf_counter()
                pool.submit(
                    runner._worker_episode, policy, config_json, SEED_ROOT + i, allow_pickle
                ).result()
                times.append(time.perf_counter() - t)
                bar.update()
                if i + 1 in marks:  # the same worker: a pool of one
                    curve.append((i + 1, pool.submit(worker_rss_mb).result()))
                    bar.set_postfix_str(f"worker {curve[-1][1]:.0f} MB")
    finally:
        bar.close()
    time.sleep(0.5)  # the pool's shutdown has joined its worker; give the kernel a moment
    left = left_behind(sumo_before)
    head = max(1, min(50, episodes // 10))
    start = times[1 : head + 1] or times  # the first episode loads libsumo and the policy
    return {
        "policy": policy,
        "scenario": scenario,
        "cv_rate": cv_rate,
        "episodes": episodes,
        "rss_mb": [{"episode": e, "mb": round(mb, 1)} for e, mb in curve],
        "growth_mb": round(curve[-1][1] - curve[0][1], 1),
        "s_per_episode_first": round(sum(start) / len(start), 3),
        "s_per_episode_last": round(sum(times[-head:]) / len(times[-head:]), 3),
        "left_behind": left,
    }


def format_rows(result: dict[str, Any]) -> str:
    """The memory curve and the verdict lines."""
    lines = [
        f"soak: {result['episodes']} episodes of {result['policy']} on {result['scenario']} "
        f"at {result['cv_rate']:.0%} CV through one worker",
        f"{'episode':>8}  {'worker RSS [MB]':>15}",
        *(f"{p['episode']:>8}  {p['mb']:>15.1f}" for p in result["rss_mb"]),
        f"growth after the first episode: {result['growth_mb']:+.1f} MB",
        f"s / episode: {result['s_per_episode_first']:.3f} (start) -> "
        f"{result['s_per_episode_last']:.3f} (end)",
        f"left behind: {len(result['left_behind']['children'])} child processes, "
        f"{len(result['left_behind']['sumo'])} SUMO processes",
    ]
    return "\n".join(lines)
