"""Processes that share a folder: a grid's out folder is held by one grid at a time, and a
cell of a shared cache is evaluated once (issue 42, item 3)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.grid.scheduler import hold_folder
from sb3_corridor.results import cells
from sb3_corridor.results.cells import CellCache, cell_key

from .test_grid_runner import TINY, _grid, _spec

HOLD = """import sys, time
from pathlib import Path
from sb3_corridor.grid.scheduler import hold_folder
lock = hold_folder(Path(sys.argv[1]), "first.yml")
assert not isinstance(lock, str), lock
print("held", flush=True)
time.sleep(120)
"""

CLAIM = """import json, sys, time
from sb3_corridor.results.cells import CellCache
cache = CellCache(sys.argv[1])
with cache.claim(sys.argv[2]):
    print("claimed", flush=True)
    time.sleep(2)
    cache.put(sys.argv[2], {"policy": "theirs"})
"""


def _start(code: str, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    first = proc.stdout.readline().strip()  # blocks until the child holds the lock
    assert first in ("held", "claimed"), proc.stderr.read()[-2000:]
    return proc


@pytest.mark.slow  # a second process holds the folder
def test_a_second_grid_on_a_held_folder_refuses_in_one_line_and_a_killed_holder_frees_it(
    tmp_path, capsys
):
    spec = _spec(tmp_path, TINY)
    out = tmp_path / "out"
    out.mkdir()
    holder = _start(HOLD, str(out))
    try:
        capsys.readouterr()
        assert _grid(str(spec), "--no-progress") == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"out: {out} is in use by grid first.yml")
        assert f"(pid {holder.pid}, since " in err[0] and "another --out" in err[0]
        assert not (out / "runs").exists()  # refused before anything ran
    finally:
        os.kill(holder.pid, signal.SIGKILL)  # no release: the kernel drops its flock
        holder.wait()
    lock = hold_folder(out, str(spec))
    assert not isinstance(lock, str), lock  # a killed grid leaves no stale lock
    assert json.loads((out / "grid.owner").read_text())["pid"] == os.getpid()
    lock.release()


@pytest.mark.slow  # a second process evaluates the cell
def test_a_cell_another_process_is_evaluating_is_waited_for_not_evaluated_again(
    tmp_path, capsys, monkeypatch
):
    config = EnvConfig.from_kwargs(scenario="congested", cv_rate=1.0)
    key = cell_key("nocontrol", config, [5, 6])
    holder = _start(CLAIM, str(tmp_path), key)

    def evaluated(*_args, **_kwargs):
        raise AssertionError("the cell was evaluated a second time")

    monkeypatch.setattr(cells, "evaluate_policies", evaluated)
    result, cached = cells.evaluate_cell(CellCache(tmp_path), "nocontrol", config, [5, 6], 1)
    holder.wait(timeout=60)
    assert (result, cached) == ({"policy": "theirs"}, True)
    assert "another process is evaluating it" in capsys.readouterr().err
    assert not list((tmp_path / "cells").glob("*.tmp"))


def test_writers_of_one_cell_never_share_a_temporary_file(tmp_path, monkeypatch):
    cache = CellCache(tmp_path)
    seen: list[str] = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (seen.append(Path(a).name), real(a, b)))
    cache.put("k", {"a": 1})
    monkeypatch.setattr(os, "getpid", lambda: 12345)
    cache.put("k", {"a": 2})
    assert seen[0] != seen[1] and "12345" in seen[1]
    assert cache.get("k") == {"a": 2}


def test_the_grid_holds_its_folder_while_it_runs(tmp_path, monkeypatch):
    """``run`` takes the folder before training and gives it back at the end."""
    from sb3_corridor.grid import scheduler

    states: list[bool] = []

    def fake_run(spec, *_args):
        states.append((spec.out / "grid.owner").exists())
        return 0

    monkeypatch.setattr(scheduler, "_run_locked", fake_run)
    spec = _spec(tmp_path, TINY)
    assert _grid(str(spec), "--no-progress") == 0 and states == [True]
    lock = hold_folder(tmp_path / "out", "again")  # released: this process may take it
    assert not isinstance(lock, str)
    lock.release()
    assert yaml.safe_load((tmp_path / "out" / "grid.owner").read_text())["spec"] == "again"
