"""Summary statistics of per-episode metrics (mean, std, Student-t 95 % CI)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from scipy import stats


def summarize(values: Iterable[float | None]) -> dict[str, Any]:
    """``{"mean", "std", "ci95": [lo, hi], "n"}`` of the non-``None`` values.

    ``std`` is the sample standard deviation (ddof=1); the CI is the t-interval of the
    mean. With no value every statistic is ``None``; with one, std and CI are ``None``.
    """
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = int(arr.size)
    if n == 0:
        return {"mean": None, "std": None, "ci95": None, "n": 0}
    mean = float(arr.mean())
    if n == 1:
        return {"mean": mean, "std": None, "ci95": None, "n": 1}
    std = float(arr.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n))
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": n}


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The fixed evaluation seed list derived from ``seed``.

    Episode i's seed depends only on (seed, i), so a longer run extends a shorter one and
    different ``seed`` values give independent lists.
    """
    return [int(np.random.SeedSequence([seed, i]).generate_state(1)[0]) for i in range(episodes)]


def delay_removed(
    t: float | None, t_nocontrol: float | None, t_floor: float | None
) -> float | None:
    """Share of the avoidable delay removed, (T_nocontrol - T) / (T_nocontrol - T_floor),
    on the same episodes; ``None`` when undefined (a missing time, or no avoidable delay).
    The one definition every table and report uses."""
    if None in (t, t_nocontrol, t_floor) or t_nocontrol - t_floor <= 1e-9:
        return None
    return (t_nocontrol - t) / (t_nocontrol - t_floor)


def paired_difference(
    a: list[dict[str, Any]], b: list[dict[str, Any]], key: str = "t_emv"
) -> dict[str, Any]:
    """``key`` of policy a minus that of policy b, episode by episode on the seeds both ran.

    ``a`` and ``b`` are the runner's ``per_episode`` lists. Pairing removes the spread the
    two policies share (an episode with many slow vehicles is slow for both), so two
    policies whose separate 95 % CIs overlap may still differ. Returns :func:`summarize`'s
    statistics of the differences plus ``lower`` / ``higher``: the episodes where a's value
    is below / above b's. Episodes where either value is missing (EMV unfinished) are left
    out.
    """
    by_seed = {e["seed"]: e.get(key) for e in b}
    diffs = []
    for e in a:
        x, y = e.get(key), by_seed.get(e["seed"])
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y):
            diffs.append(x - y)
    out = summarize(diffs)
    out["lower"] = sum(d < -1e-9 for d in diffs)
    out["higher"] = sum(d > 1e-9 for d in diffs)
    return out
