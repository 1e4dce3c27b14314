"""The torch device a run trains on: ``--device auto|cpu|cuda[:N]``, as SB3's ``device``.

SB3 resolves ``"auto"`` to CUDA when a GPU is present; a named ``cuda`` that is absent
fails deep inside the first update with a long traceback. :func:`resolve_device` says it
in one line, before the simulations start, and is the one place the name is checked.
"""

from __future__ import annotations

import re

from sb3_corridor.sim.config import ConfigError

DEVICES = ("auto", "cpu", "cuda")  # and cuda:<index>
_PATTERN = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def check_device_name(name: object) -> str:
    """``name`` if it is a device this package knows (no torch import: safe in argparse)."""
    if not isinstance(name, str) or not _PATTERN.match(name):
        raise ConfigError(f"device must be auto, cpu, cuda or cuda:<index>, got {name!r}")
    return name


def resolve_device(name: str) -> str:
    """The concrete device of ``name`` (``auto``: ``cuda`` where torch sees a GPU, else
    ``cpu``); a ``ConfigError`` for CUDA on a machine (or torch build) without it."""
    import torch

    check_device_name(name)
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(
                f"device: {name} asked for, but torch sees no CUDA GPU (torch "
                f"{torch.__version__}); use --device cpu or auto"
            )
        index = int(name.split(":")[1]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(
                f"device: {name} asked for, but torch sees {torch.cuda.device_count()} GPU(s)"
            )
    return name
