"""The one place that imports SUMO's Python APIs (libsumo / traci).

Two backends share one interface (the TraCI domain API):

* ``"auto"`` (default): libsumo for the first simulation of a process, traci for any
  further one alive at the same time (with one warning line per process), so two
  environments in one process work without a choice (PettingZoo's ``parallel_seed_test``).
* ``"libsumo"``: SUMO linked into this process. Fast (no socket), but SUMO
  allows exactly **one** libsumo simulation per process, so parallel environments must
  live in subprocesses (SuperSuit ``num_cpus`` > 0, or the evaluation process pool).
* ``"traci"``: SUMO runs as a child process and is driven over a socket. Slower, but
  several simulations may share a process and the SUMO process can be observed or
  killed from outside (used by the crash tests).

The backend is chosen at run time by the simulation that owns it, never at import time
(unlike the ``LIBSUMO_AS_TRACI`` switch of sumo-rl), and importing this module does not
require ``SUMO_HOME``: it is derived from the installed ``eclipse-sumo`` wheel.
"""

from __future__ import annotations

import itertools
import os
import sys
import threading
from dataclasses import dataclass
from types import ModuleType
from typing import Any

BACKENDS = ("auto", "libsumo", "traci")
_AUTO_WARNED = False

_LIBSUMO_LOCK = threading.Lock()
_LIBSUMO_OWNER: object | None = None
_TRACI_LABELS = itertools.count()


class SumoError(RuntimeError):
    """SUMO failed or died: raised instead of hanging or returning stale state."""


class BackendBusyError(SumoError):
    """A second libsumo simulation was requested in a process that already runs one."""


def sumo_home() -> str:
    """Return SUMO's home folder: the installed ``eclipse-sumo`` wheel, else ``$SUMO_HOME``.

    The wheel wins because importing ``libsumo`` points ``$SUMO_HOME`` at the data-only
    ``sumo_data`` package, which has no binaries.
    """
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError:
        home = os.environ.get("SUMO_HOME")
        if not home:
            raise SumoError(
                "SUMO not found: install the 'eclipse-sumo' wheel (pip install eclipse-sumo) "
                "or set SUMO_HOME to a SUMO installation"
            ) from None
        return home
    return sumo.SUMO_HOME


def sumo_binary(name: str) -> str:
    """Absolute path of a SUMO executable (``sumo``, ``netconvert``...) from the wheel."""
    path = os.path.join(sumo_home(), "bin", name)
    if not os.path.exists(path):
        raise SumoError(
            f"SUMO executable {name!r} not found at {path}; install the 'eclipse-sumo' wheel "
            "(pip install eclipse-sumo) or set SUMO_HOME to a SUMO installation"
        )
    return path


def traci_constants() -> ModuleType:
    """TraCI variable ids (pure Python; valid for both backends)."""
    import traci.constants as tc

    return tc


def traci_errors() -> tuple[type[BaseException], ...]:
    """Exception types either backend raises when SUMO fails."""
    import traci.exceptions as te

    errors: list[type[BaseException]] = [te.TraCIException, te.FatalTraCIError]
    try:
        import libsumo

        errors.append(libsumo.TraCIException)
        fatal = getattr(libsumo, "FatalTraCIError", None)
        if fatal is not None:
            errors.append(fatal)
    except ImportError:  # libsumo wheel missing: traci only
        pass
    return tuple(errors)


@dataclass
class SumoConnection:
    """A started SUMO simulation: ``api`` exposes ``simulation``, ``vehicle``... domains.

    :param api: the libsumo module or a ``traci.Connection``
    :param backend: ``"libsumo"`` or ``"traci"``
    :param process: the SUMO child process (traci only), for crash diagnosis
    """

    api: Any
    backend: str
    process: Any = None

    def close(self) -> None:
        """Stop SUMO and release the process-wide libsumo slot."""
        global _LIBSUMO_OWNER
        try:
            self.api.close()
        except Exception:
            pass
        finally:
            if self.backend == "libsumo":
                with _LIBSUMO_LOCK:
                    if _LIBSUMO_OWNER is self:
                        _LIBSUMO_OWNER = None
            elif self.process is not None and self.process.poll() is None:
                self.process.kill()
                self.process.wait()


def _resolve(backend: str) -> str:
    """The backend ``"auto"`` stands for now: libsumo while its slot is free (read under
    ``_LIBSUMO_LOCK``, which the caller holds)."""
    global _AUTO_WARNED
    if backend != "auto":
        return backend
    if _LIBSUMO_OWNER is None:
        return "libsumo"
    if not _AUTO_WARNED:
        _AUTO_WARNED = True
        print(
            "sb3_corridor: libsumo already runs a simulation in this process; further ones "
            "use traci (slower; backend='traci' or subprocesses avoid this note)",
            file=sys.stderr,
        )
    return "traci"


def start_sumo(args: list[str], backend: str = "auto") -> SumoConnection:
    """Start SUMO with command-line ``args`` (without the binary) on ``backend``.

    :raises BackendBusyError: ``"libsumo"`` asked while it already runs a simulation in
        this process (``"auto"`` falls back to traci instead)
    :raises ValueError: unknown backend name
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    cmd = [sumo_binary("sumo"), *args]
    with _LIBSUMO_LOCK:  # one decision and one start: two threads never both take libsumo
        return _start_locked(cmd, _resolve(backend))


def _start_locked(cmd: list[str], backend: str) -> SumoConnection:
    """Start SUMO on a resolved backend; the caller holds ``_LIBSUMO_LOCK``."""
    global _LIBSUMO_OWNER
    if backend == "libsumo":
        import libsumo

        if _LIBSUMO_OWNER is not None:
            raise BackendBusyError(
                "libsumo allows one simulation per process and one is already running here: "
                "close the other environment, run environments in subprocesses "
                "(e.g. SuperSuit num_cpus>0), or use backend='traci'"
            )
        libsumo.start(cmd)
        _LIBSUMO_OWNER = SumoConnection(api=libsumo, backend="libsumo")
        return _LIBSUMO_OWNER
    import traci

    label = f"sb3_corridor_{os.getpid()}_{next(_TRACI_LABELS)}"
    traci.start(cmd, label=label)
    api = traci.getConnection(label)
    return SumoConnection(api=api, backend="traci", process=getattr(api, "_process", None))
