"""Progress bars: quiet in a log, off when asked."""

from __future__ import annotations

import io
import sys

from sb3_corridor.progress import LOG_INTERVAL, progress_bar


def test_a_bar_into_a_log_updates_at_most_every_few_seconds(monkeypatch):
    log = io.StringIO()  # not a terminal
    monkeypatch.setattr(sys, "stderr", log)
    bar = progress_bar(total=1000, desc="episodes", file=log)
    assert bar.mininterval >= LOG_INTERVAL
    for _ in range(1000):
        bar.update(1)
    bar.close()
    assert log.getvalue().count("\r") <= 3  # start, (maybe one update), end
    off = progress_bar(total=10, enabled=False, file=log)
    assert off.disable
