"""Training throughput against the trainer's torch threads, per algorithm.

On a machine with few cores the simulation processes (one per env) and torch's intra-op
threads in the trainer compete for the same cores. An algorithm that runs a small update
between every two env steps (QMIX: one gradient step per vector step) can lose more to
that contention than it gains from a second thread; MAPPO, which updates once per rollout
while the simulations wait, may not. This benchmark measures it instead of guessing: each
(algorithm, threads) pair trains ``python -m sb3_corridor.train --algo A --scenario paper
--preset paper -n N --num-threads T`` in a fresh process (no periodic evaluation) and reads
SB3's logged ``time/total_timesteps`` and ``time/fps``.

``agent_steps_per_s`` is the rate over the second half of the run (after QMIX's random
``learning_starts`` phase and the process start-up); ``ratio`` divides it by the rate at
torch's default thread count (``threads`` 0) of the same algorithm.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from typing import Any

_ROW = re.compile(r"\|\s+(total_timesteps|fps)\s+\|\s+([0-9.e+]+)\s+\|")


def steady_rate(log: str) -> float:
    """Agent-steps per second over the second half of SB3's ``time/`` reports.

    SB3 logs ``time_elapsed`` in whole seconds but ``fps`` = steps / elapsed from the
    float clock, so each report's elapsed time is recovered as ``total_timesteps / fps``
    (a fresh run starts at 0 steps).
    """
    rows = _ROW.findall(log)
    steps = [float(v) for k, v in rows if k == "total_timesteps"]
    fps = [float(v) for k, v in rows if k == "fps"]
    pairs = [(s, s / f) for s, f in zip(steps, fps, strict=False) if f > 0]
    if len(pairs) < 2:
        raise RuntimeError("the training log holds fewer than 2 SB3 time/ reports")
    (s0, t0), (s1, t1) = pairs[(len(pairs) - 1) // 2], pairs[-1]
    if t1 <= t0:
        s0, t0 = pairs[0]
    return (s1 - s0) / max(t1 - t0, 1e-9)


def train_rate(algo: str, threads: int, timesteps: int) -> float:
    """Steady agent-steps/s of a short paper-preset run of ``algo`` with ``threads``."""
    with tempfile.TemporaryDirectory() as folder:
        cmd = [
            sys.executable, "-m", "sb3_corridor.train", "--algo", algo, "--scenario", "paper",
            "--preset", "paper", "-n", str(timesteps), "--eval-freq", str(10 * timesteps),
            "--save-freq", str(10 * timesteps), "--no-progress", "-v", "1", "-f", folder,
        ]  # fmt: skip
        if threads:
            cmd += ["--num-threads", str(threads)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
    return steady_rate(res.stdout)


def run(
    algos: tuple[str, ...] = ("mappo", "qmix"),
    threads: tuple[int, ...] = (0, 1),
    timesteps: int = 30_000,
) -> dict[str, Any]:
    """Measure every (algorithm, threads) pair; returns the rows."""
    rows = []
    for algo in algos:
        rates = {t: train_rate(algo, t, timesteps) for t in threads}
        base = rates.get(0)
        for t, rate in rates.items():
            rows.append(
                {
                    "algo": algo,
                    "threads": t or "torch default",
                    "agent_steps_per_s": round(rate, 1),
                    "ratio": round(rate / base, 2) if base else None,
                }
            )
    return {"timesteps": timesteps, "rows": rows}


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text table of :func:`run`'s result."""
    lines = [f"{'algo':>8} {'threads':>14} {'agent-steps/s':>14} {'ratio':>6}"]
    for r in result["rows"]:
        lines.append(
            f"{r['algo']:>8} {r['threads']!s:>14} {r['agent_steps_per_s']:>14} {r['ratio']!s:>6}"
        )
    return "\n".join(lines)
