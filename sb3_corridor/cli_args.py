"""Argument types shared by the command-line tools: a bad value is one argparse error
line naming the flag (``argument --seed: ...``), before anything starts."""

from __future__ import annotations

import argparse
import math
import os

MAX_SEED = 2**32 - 1  # numpy / SB3 seeds; the seed lists derived from a root stay below


def seed(text: str) -> int:
    """``--seed``: an integer in [0, 2**32 - 1)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= value < MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed must be in [0, 2**32 - 1), got {value}")
    return value


def positive_number(text: str) -> float:
    """A finite number > 0 (e.g. ``-n 1e6``; ``inf`` and ``nan`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def add_allow_pickle(parser: argparse.ArgumentParser) -> None:
    """``--allow-pickle``: the explicit opt-in to SB3's own model loader.

    Without it every tool loads models weights only (``algos.safe_load``) and refuses a
    file that only unpickling could read.
    """
    parser.add_argument(
        "--allow-pickle",
        action="store_true",
        help="load saved models with SB3's own loader, which runs code stored in the "
        "file (default: weights only; a file that needs more is refused). Only for "
        "models from a source you trust",
    )


def device(text: str) -> str:
    """``--device``: ``auto``, ``cpu``, ``cuda`` or ``cuda:<index>`` (whether the GPU is
    there is checked when the run starts, after the thread sizing: ``sb3_corridor.device``)."""
    from sb3_corridor.device import check_device_name
    from sb3_corridor.sim.config import ConfigError

    try:
        return check_device_name(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("device: ")) from None


def add_device(parser: argparse.ArgumentParser) -> None:
    """``--device``: the torch device of the training, as SB3's ``device`` argument."""
    parser.add_argument(
        "--device",
        type=device,
        metavar="{auto,cpu,cuda}",
        help="torch device of the policy and its updates, as SB3: auto (CUDA when torch "
        "sees a GPU, else cpu), cpu, cuda or cuda:N (default: the yml's device, else cpu; "
        "the simulations always run on the CPU: docs/performance.md, 'GPU')",
    )


def positive_int(text: str) -> int:
    """An integer >= 1 (``--episodes``, ``--jobs``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def output_file(text: str) -> str:
    """A file the tool will write at the end (``--json``): its folder must exist and be
    writable now, not after an hour of work."""
    folder = os.path.dirname(os.path.abspath(text)) or "."
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, expected a file name")
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"the folder of {text!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise argparse.ArgumentTypeError(f"the folder of {text!r} is not writable")
    return text


def output_folder(text: str) -> str:
    """A folder the tool writes into (``--out``; created if missing): it must not be a
    file, and its nearest existing parent must be writable."""
    path = os.path.abspath(text)
    if os.path.exists(path) and not os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"{text!r} is a file, expected a folder")
    parent = path
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise argparse.ArgumentTypeError(
            f"cannot create or write {text!r} ({parent} is not writable)"
        )
    return text


def size_threads(
    parser: argparse.ArgumentParser, requested: int | None = None, tool: bool = True
) -> None:
    """Size this tool's threads for the cores it may use (:mod:`sb3_corridor.threads`),
    before it imports torch, and count it among the live tools (``tool=False``: a tool
    that only waits for the processes it starts, e.g. a benchmark's); a bad
    ``SB3_CORRIDOR_THREADS`` is one argparse error line."""
    from sb3_corridor.threads import ThreadConfigError, configure

    try:
        configure(requested, tool=tool)
    except ThreadConfigError as err:
        parser.error(str(err))
