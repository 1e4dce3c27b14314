"""Each process sizes its threads for the cores it may use (``sb3_corridor.threads``)."""

from __future__ import annotations

import os
import subprocess
import sys

import psutil
import pytest
import torch

from sb3_corridor import threads

VARS = (threads.ENV_VAR, "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@pytest.fixture
def clean(monkeypatch, tmp_path):
    """No override set, an empty registry of live tools; torch's thread count, the
    environment and this process's shared state restored afterwards."""
    for var in VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(threads, "registry_dir", lambda: tmp_path / "tools")
    monkeypatch.setitem(threads._STATE, "shared", False)
    before = torch.get_num_threads()
    yield monkeypatch
    torch.set_num_threads(before)


def _live(tmp_path, *pids):
    folder = tmp_path / "tools"
    folder.mkdir(exist_ok=True)
    for pid in pids:
        (folder / str(pid)).touch()


DEAD_PID = 4_194_303  # above Linux's default pid_max (2**22): never a live process here


def test_the_default_splits_the_cores_between_the_live_tools(clean, tmp_path):
    clean.setattr(threads, "usable_cores", lambda: 8)
    assert threads.decide() == 8  # alone (nothing registered: this one counts as 1)
    # another live process than this one and pid 1 (the parent is pid 1 under nohup)
    other = next(p for p in psutil.pids() if p not in (os.getpid(), 1))
    _live(tmp_path, os.getpid(), other)
    assert threads.decide() == 4
    _live(tmp_path, 1, DEAD_PID)  # the dead one is not counted, and its entry goes
    assert threads.decide() == 2
    assert not (tmp_path / "tools" / str(DEAD_PID)).exists()
    assert threads.decide(share=3) == threads.DEFAULT_THREADS == 1  # a tool's worker


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="start times from /proc")
def test_a_reused_pid_is_not_a_live_tool(clean, tmp_path):
    """An entry whose pid now belongs to a process started at another time is stale."""
    clean.setattr(threads, "usable_cores", lambda: 8)
    threads.register()
    assert (tmp_path / "tools" / str(os.getpid())).read_text() == threads._started(os.getpid())
    _live(tmp_path, os.getppid())  # the parent, alive
    assert threads.live_tools() == 2
    (tmp_path / "tools" / str(os.getppid())).write_text("1")  # not the parent's start time
    assert threads.live_tools() == 1 and threads.decide() == 8
    assert not (tmp_path / "tools" / str(os.getppid())).exists()


def test_a_tool_registers_and_follows_the_others(clean, tmp_path):
    clean.setattr(threads, "usable_cores", lambda: 2)
    assert threads.configure(tool=True) == 2 and torch.get_num_threads() == 2
    assert (tmp_path / "tools" / str(os.getpid())).exists()
    _live(tmp_path, os.getppid())  # a second tool starts
    assert threads.adapt() == 1 and torch.get_num_threads() == 1
    assert os.environ["OMP_NUM_THREADS"] == "1"
    (tmp_path / "tools" / str(os.getppid())).unlink()  # and ends
    assert threads.adapt() == 2 and torch.get_num_threads() == 2


def test_a_fixed_count_does_not_follow(clean, tmp_path):
    clean.setattr(threads, "usable_cores", lambda: 2)
    assert threads.configure(2, tool=True) == 2
    _live(tmp_path, os.getppid())
    assert threads.adapt() is None and torch.get_num_threads() == 2
    clean.setenv(threads.ENV_VAR, "auto")
    assert threads.configure(tool=True) == 2 and threads.adapt() is None


def test_auto_is_the_usable_cores_divided_by_the_share(clean):
    clean.setattr(threads, "usable_cores", lambda: 8)
    clean.setenv(threads.ENV_VAR, "auto")
    assert threads.decide() == 8
    assert threads.decide(share=3) == 2
    assert threads.decide(share=16) == 1  # never 0
    assert threads.decide(requested=5, share=4) == 5  # an explicit count wins


def test_the_cores_are_the_affinity_not_the_machine(clean):
    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no CPU affinity API on this OS")
    clean.setattr(os, "sched_getaffinity", lambda pid: {3, 5})
    assert threads.usable_cores() == 2


def test_the_environment_variable_overrides(clean):
    clean.setattr(threads, "usable_cores", lambda: 8)
    clean.setenv(threads.ENV_VAR, "3")
    assert threads.decide(share=2) == 3
    assert threads.decide(requested=1) == 1


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_a_bad_count_names_its_source(clean, value):
    clean.setenv(threads.ENV_VAR, value)
    with pytest.raises(threads.ThreadConfigError, match=f"SB3_CORRIDOR_THREADS must .* {value!r}"):
        threads.decide()
    with pytest.raises(threads.ThreadConfigError, match="--num-threads must be an integer >= 1,"):
        threads.decide(requested=0)


def test_configure_sizes_torch_and_the_child_processes(clean):
    clean.setattr(threads, "usable_cores", lambda: 2)
    clean.setenv(threads.ENV_VAR, "auto")
    torch.set_num_threads(2)
    assert threads.configure(share=2) == 1
    assert torch.get_num_threads() == 1
    assert all(os.environ[v] == "1" for v in VARS[1:])
    assert threads.configure(3) == 3 and torch.get_num_threads() == 3  # an explicit count


def test_off_leaves_every_setting_alone(clean):
    clean.setenv(threads.ENV_VAR, "off")
    torch.set_num_threads(2)
    assert threads.configure() is None
    assert torch.get_num_threads() == 2
    assert "OMP_NUM_THREADS" not in os.environ


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="taskset is Linux's")
def test_a_fresh_process_on_one_core_sizes_itself_before_torch(tmp_path):
    """``auto`` in a process pinned to one core (``taskset -c 0``) is one torch thread,
    set before torch's import (which reads ``OMP_NUM_THREADS``)."""
    code = (
        "import os, warnings; warnings.simplefilter('error')\n"
        "from sb3_corridor.threads import configure\n"
        "n = configure()\n"
        "import torch\n"
        "print(n, torch.get_num_threads(), os.environ['OMP_NUM_THREADS'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in VARS}
    env[threads.ENV_VAR] = "auto"
    out = subprocess.run(
        ["taskset", "-c", "0", sys.executable, "-c", code],
        env=env, cwd=tmp_path, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert out.stdout.split() == ["1", "1", "1"]


@pytest.mark.slow
def test_a_second_tool_process_halves_the_first(tmp_path):
    """Two real processes: a tool registers at start, the first one sees it and drops to
    half the cores, and sees it gone once it exits."""
    env = {k: v for k, v in os.environ.items() if k not in VARS}
    env["TMPDIR"] = str(tmp_path)  # a registry of these two alone
    code = (
        "import sys, time\n"
        "from sb3_corridor import threads\n"
        "threads.usable_cores = lambda: 2\n"
        "print(threads.configure(tool=True), flush=True)\n"
        "sys.stdin.readline()\n"  # until told to count again
        "import torch\n"
        "print(threads.adapt(), torch.get_num_threads(), flush=True)\n"
        "sys.stdin.readline()\n"
        "print(threads.adapt(), flush=True)\n"
    )
    run = dict(env=env, cwd=tmp_path, text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    first = subprocess.Popen([sys.executable, "-c", code], **run)
    assert first.stdout.readline().split() == ["2"]
    second = subprocess.Popen([sys.executable, "-c", code], **run)
    assert second.stdout.readline().split() == ["1"]
    first.stdin.write("\n")
    first.stdin.flush()
    assert first.stdout.readline().split() == ["1", "1"]
    second.communicate("\n\n", timeout=60)
    first.stdin.write("\n")
    first.stdin.flush()
    assert first.stdout.readline().split() == ["2"]
    first.communicate(timeout=60)
