"""Argument types shared by the command-line tools: a bad value is one argparse error
line naming the flag (``argument --seed: ...``), before anything starts."""

from __future__ import annotations

import argparse
import math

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


def positive_int(text: str) -> int:
    """An integer >= 1 (``--episodes``, ``--jobs``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value
