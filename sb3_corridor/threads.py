"""Each process's thread budget, decided once at its start.

Torch's CPU build parallelises with OpenMP (libgomp): every parallel region ends at a
barrier that waits for all its threads, and idle threads spin for a while before they
sleep. When several of our processes share a few cores (two trainings, tests beside a
training, an evaluation grid, Optuna workers), each with one intra-op thread per core,
one of a region's threads is often parked by the OS, so each of the thousands of small
ops of an update waits for a time slice, and the spinning takes the cores the others
need. Measured on a 2-core machine: the fast test tier beside one training took 712 s
instead of 30 s; two ``congested --preset maneuver`` trainings side by side ran at 53
agent-steps/s each with 2 threads and ``OMP_WAIT_POLICY=PASSIVE``, 158 with torch's
defaults, 237-315 with ``ACTIVE``, and 900-1,100 with 1 thread; alone, 1 and 2 threads
both ran at 1,052 (docs/performance.md, "Shared cores"). So the default is one intra-op
thread per process, and a machine that is yours alone may opt in to more.

Every process this package starts (the command-line tools, their evaluation, Optuna and
grid workers, the test suite) calls :func:`configure` first, which sets torch's intra-op
threads, and ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` for
the processes this one starts (and for torch, when it is imported later), to the count:
a tool's ``--num-threads N`` (or a preset's ``num_threads``), else
``SB3_CORRIDOR_THREADS``: ``N``; ``auto`` = the cores this process may use (its CPU
affinity: ``taskset -c 1`` gives one) divided by the processes of ours that share them;
``off`` = leave torch's and OpenMP's own defaults alone (what ``benchmark contention
--unsized`` measures); unset = **shared**: the usable cores divided by the tools of ours
that run now, counted again before every update (:func:`adapt`).

Shared is the default because one fixed count is wrong half the time: alone on 2 cores the
paper preset trains a quarter slower on 1 thread than on 2 (1,257 against 1,729
agent-steps/s), side by side 2 threads each collapse. Each command-line tool, the test
suite and a benchmark's measurement process registers itself (:func:`register`: a file
named by its pid in :func:`registry_dir`, holding its start time, removed at exit, and
skipped once its process is gone or its pid belongs to a newer process), so a training
alone takes both cores and drops to one the moment a second tool of ours starts (at its
next rollout's end; ``callbacks.threads.ThreadShare``). Their workers (simulations,
evaluation pools, Optuna and grid workers) are sized by their tool, as before, and do not
count. Processes that are not ours are not seen: on a machine shared with others, set
``SB3_CORRIDOR_THREADS=1`` (or ``auto`` with ``taskset``). A3C-style trainers that set
``OMP_NUM_THREADS=1`` before importing torch, and rl-baselines3-zoo's ``--num-threads``,
are the models.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

ENV_VAR = "SB3_CORRIDOR_THREADS"  # the documented override of the thread count
DEFAULT_THREADS = 1  # per process where nothing says more (module docstring: measured)
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# whether this process's count follows the live tools, and the count it last decided
_STATE: dict[str, Any] = {"shared": False, "count": None}


class ThreadConfigError(ValueError):
    """A thread count that is not an integer >= 1 (the message names its source)."""


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity where the OS has one."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # no affinity API (macOS, Windows)
        return max(os.cpu_count() or 1, 1)


def _parse(value: object, source: str) -> int:
    allowed = "an integer >= 1" + (", 'auto' or 'off'" if source == ENV_VAR else "")
    try:
        n = int(str(value))
    except ValueError:
        raise ThreadConfigError(f"{source} must be {allowed}, got {value!r}") from None
    if n < 1:
        raise ThreadConfigError(f"{source} must be {allowed}, got {value!r}")
    return n


def registry_dir() -> Path:
    """Where the live tools of this user register (one empty file per pid)."""
    return Path(tempfile.gettempdir()) / f"sb3_corridor-tools-{_uid()}"


def _uid() -> str:
    return str(os.getuid()) if hasattr(os, "getuid") else "user"


def _started(pid: int | str) -> str:
    """The start time of process ``pid`` (Linux's /proc: field 22, in clock ticks since
    boot), ``""`` where unknown: an entry whose pid was reused is then told apart."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat.rsplit(")", 1)[-1].split()[19]  # after "pid (comm)": fields 3.. -> 22


def _alive(pid: int, started: str = "") -> bool:
    """Whether the tool registered as ``pid`` (at ``started``) still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists, another user's (cannot be: the folder is per user) or unknown
    return not started or _started(pid) in ("", started)


def register() -> None:
    """Count this process as a live tool of ours until it exits (idempotent)."""
    folder = registry_dir()
    entry = folder / str(os.getpid())
    if entry.exists():
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        entry.write_text(_started(os.getpid()))
    except OSError:
        return  # an unwritable temp folder: this process is not counted, nothing fails
    atexit.register(_unregister, entry)


def _unregister(entry: Path) -> None:
    with contextlib.suppress(OSError):
        entry.unlink()


def live_tools() -> int:
    """Tools of ours running now (this one included once registered), at least 1; the
    entries of processes that are gone are removed."""
    count = 0
    try:
        entries = list(registry_dir().iterdir())
    except OSError:
        return 1
    for entry in entries:
        if not entry.name.isdigit():
            continue
        try:
            started = entry.read_text().strip()
        except OSError:
            started = ""
        if _alive(int(entry.name), started):
            count += 1
        else:
            _unregister(entry)
    return max(count, 1)


def decide(requested: int | None = None, share: int = 1) -> int:
    """The thread count of this process.

    :param requested: an explicit count (a ``--num-threads`` flag); wins over the rest
    :param share: processes of ours that will run on the same cores at once (e.g. the
        workers of an evaluation pool); with ``SB3_CORRIDOR_THREADS=auto`` each gets
        ``usable_cores() // share``, at least 1; unset, a worker (``share`` > 1) gets 1
        and a tool the cores divided by the live tools (:func:`live_tools`)
    :raises ThreadConfigError: ``requested`` or ``SB3_CORRIDOR_THREADS`` is not >= 1
    """
    if requested is not None:
        return _parse(requested, "--num-threads")
    value = os.environ.get(ENV_VAR, "").strip()
    if value.lower() == "auto":
        return max(usable_cores() // max(int(share), 1), 1)
    if value and not sizing_off():
        return _parse(value, ENV_VAR)
    if share > 1:
        return DEFAULT_THREADS
    return max(usable_cores() // live_tools(), 1)


def sizing_off() -> bool:
    """``SB3_CORRIDOR_THREADS=off``: leave every thread setting at its library's default."""
    return os.environ.get(ENV_VAR, "").strip().lower() == "off"


def _shared_default(requested: int | None, share: int) -> bool:
    """Whether the count comes from the live tools (nothing set, a tool, not a worker)."""
    return requested is None and share <= 1 and not os.environ.get(ENV_VAR, "").strip()


def configure(requested: int | None = None, share: int = 1, tool: bool = False) -> int | None:
    """Size this process's threads (module docstring); returns the thread count, or
    ``None`` when sizing is off and no count was requested.

    Call it before torch is imported where possible (a command-line tool's ``main``, a
    worker's initializer), so that OpenMP starts with the count. Idempotent.

    :param tool: this process is a tool of ours (a command's main process, the test
        suite): it registers, so that the others count it, before it counts them
    """
    if tool:
        register()
    _STATE["shared"] = (tool or registry_dir().joinpath(str(os.getpid())).exists()) and (
        _shared_default(requested, share)
    )
    if requested is None and sizing_off():
        return None
    n = decide(requested, share)
    _STATE["count"] = n
    _apply(n)
    return n


def _apply(n: int) -> None:
    for var in _THREAD_VARS:  # read by the processes this one starts, and by torch's import
        os.environ[var] = str(n)
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)


def adapt() -> int | None:
    """Re-count the live tools and resize torch's threads where this process's count is
    the shared default (``None`` elsewhere: an explicit, ``auto`` or worker count stays).
    Cheap (one folder listing): called before every update."""
    if not _STATE["shared"]:
        return None
    n = max(usable_cores() // live_tools(), 1)
    _STATE["count"] = n
    _apply(n)
    return n


def intended(default: int) -> int:
    """The count this process should compute on: the shared default's last decision
    (:func:`adapt`), else ``default`` (e.g. the count a block that narrowed it for a
    while found before: MAPPO's rollouts restore this, not their start's count, so that
    an :func:`adapt` during the rollout is kept)."""
    return int(_STATE["count"]) if _STATE["shared"] and _STATE["count"] else default
