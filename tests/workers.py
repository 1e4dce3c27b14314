"""Find and kill a real simulation worker of a running tool (the slow tier's crash tests:
training, a grid's run and an Optuna trial survive it, ``envs.vec``)."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable

import psutil


def simulation_workers(root_pid: int) -> list[psutil.Process]:
    """The SUMO workers under ``root_pid``: the childless processes a trainer started, two
    or more under one parent (SuperSuit's vec env forks them from the train CLI; a tune
    trial or a grid run, spawned itself, spawns them), multiprocessing's resource tracker
    left out. (An evaluation pool looks the same: kill while the run trains.)"""
    by_parent: dict[int, list[psutil.Process]] = {}
    with contextlib.suppress(psutil.Error):
        for proc in psutil.Process(root_pid).children(recursive=True):
            with contextlib.suppress(psutil.Error):  # one that has just ended
                if proc.children() or "resource_tracker" in " ".join(proc.cmdline()):
                    continue
                by_parent.setdefault(proc.ppid(), []).append(proc)
    return max(by_parent.values(), key=len, default=[])


def kill_a_simulation_worker(
    root_pid: int, ready: Callable[[], bool] = lambda: True, timeout: float = 300
) -> list[psutil.Process]:
    """SIGKILL one of at least two simulation workers under ``root_pid`` once ``ready()``
    (e.g. the run's first checkpoint exists: under way and not yet done); returns the
    workers seen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        workers = simulation_workers(root_pid)
        if len(workers) >= 2 and ready():
            os.kill(workers[0].pid, signal.SIGKILL)
            return workers
        time.sleep(0.2)
    raise AssertionError(f"no two simulation workers ready under pid {root_pid} in {timeout} s")
