"""Progress bars that suit their output: live on a terminal, a line every few seconds in
a log file (``make run > log``), none when switched off."""

from __future__ import annotations

import sys
from typing import Any

from tqdm.auto import tqdm

LOG_INTERVAL = 10.0  # [s] between updates when the output is not a terminal


def progress_bar(*args: Any, enabled: bool = True, **kwargs: Any) -> tqdm:
    """``tqdm(*args, **kwargs)``, disabled unless ``enabled``; at most one update every
    ``LOG_INTERVAL`` seconds when stderr is not a terminal."""
    if not sys.stderr.isatty():
        kwargs["mininterval"] = max(kwargs.get("mininterval", 0.1), LOG_INTERVAL)
    return tqdm(*args, disable=not enabled, **kwargs)
