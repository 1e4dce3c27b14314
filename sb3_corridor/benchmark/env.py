"""Environment step cost against raw libsumo stepping of the same scenario.

``raw`` runs the same episodes (same seeds, same initial vehicles, every vehicle driven by
SUMO as in ``nocontrol``) with only ``simulation.step()`` per step: the floor any Python
wrapper around SUMO pays. ``env`` is ``CorridorParallelEnv.step`` with zero acceleration
for every slot (a speed command is still sent to every CV each step, and every vehicle's
state is read back). Reset time is excluded from both (and reported apart for the env:
``reset_ms``, a SUMO reload plus the insertion of every vehicle). ratio = env step time /
raw step time.

``--scenario congested`` measures the three congestion levels instead of vehicle counts,
on the same network for both (sublane model, the downstream queue and bottleneck; the
filler vehicles are simulated in ``raw`` too, and the env's work includes the siren
response, the EMV's lateral driver and the V2X channel).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sb3_corridor.envs import CorridorParallelEnv

DEFAULT_VEHICLES = (6, 12, 18)


def _time_env(
    env: CorridorParallelEnv, seeds: list[int], min_steps: int
) -> tuple[float, int, float]:
    """(step seconds, steps, mean reset seconds) of zero-acceleration episodes."""
    zero = np.zeros(2, dtype=np.float32)
    total, steps, resets = 0.0, 0, []
    while steps < min_steps:
        for seed in seeds:
            t = time.perf_counter()
            env.reset(seed=seed)
            resets.append(time.perf_counter() - t)
            actions = dict.fromkeys(env.agents, zero)
            t = time.perf_counter()
            while env.agents:
                env.step(actions)
                steps += 1
            total += time.perf_counter() - t
    return total, steps, float(np.mean(resets))


def _time_raw(env: CorridorParallelEnv, seeds: list[int], min_steps: int) -> tuple[float, int]:
    cfg = env.config.scenario
    total, steps = 0.0, 0
    while steps < min_steps:
        for seed in seeds:
            env.reset(seed=seed)
            sim = env.simulation
            api = sim.api
            t = time.perf_counter()
            t_sim = 0.0
            while t_sim < cfg.time_limit:
                api.simulation.step()
                steps += 1
                t_sim += cfg.step_length
                if api.vehicle.getIDCount() == 0:
                    break
                if steps % 8 == 0 and api.vehicle.getPosition("emv")[0] >= cfg.road_length:
                    break
            total += time.perf_counter() - t
    return total, steps


def _configurations(scenario: str, vehicles: tuple[int, ...]) -> list[tuple[str, dict]]:
    """(label, env options) of every measured configuration."""
    if scenario == "paper":
        return [(str(n), {"vehicles": (n, n)}) for n in vehicles]
    from sb3_corridor.envs.scenarios import DENSITY_LEVELS, SCENARIOS

    # a family's density levels (congested-light/-medium/-heavy), not its variants
    levels = [f"{scenario}-{level}" for level in DENSITY_LEVELS]
    family = [name for name in levels if name in SCENARIOS] or [scenario]
    return [(name, {"scenario": name}) for name in family]


def run(
    vehicles: tuple[int, ...] = DEFAULT_VEHICLES,
    cv_rate: float = 0.67,
    min_steps: int = 3000,
    episodes: int = 5,
    scenario: str = "paper",
) -> dict[str, Any]:
    """Measure env and raw steps/s per configuration; returns ``{"rows": [...]}``."""
    rows = []
    seeds = list(range(episodes))
    for label, options in _configurations(scenario, vehicles):
        env = CorridorParallelEnv(cv_rate=cv_rate, **options)
        lo, hi = env.config.scenario.vehicles
        try:
            _time_env(env, seeds[:1], 50)  # warm-up (network build, JIT, imports)
            env_s, env_n, reset_s = _time_env(env, seeds, min_steps)
        finally:
            env.close()
        raw_env = CorridorParallelEnv(env.config.replace(cv_mode="sumo"))
        try:
            raw_s, raw_n = _time_raw(raw_env, seeds, min_steps)
        finally:
            raw_env.close()
        env_rate, raw_rate = env_n / env_s, raw_n / raw_s
        rows.append(
            {
                "config": label,
                "vehicles": lo if lo == hi else f"{lo}-{hi}",
                "cvs": round(hi * cv_rate),
                "env_steps_per_s": round(env_rate, 1),
                "raw_steps_per_s": round(raw_rate, 1),
                "ratio": round(raw_rate / env_rate, 2),
                "reset_ms": round(1000 * reset_s, 1),
            }
        )
    return {"rows": rows}


def format_rows(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`run`'s result."""
    lines = [
        f"{'config':>16} {'vehicles':>8} {'CVs':>4} {'env steps/s':>12} {'raw steps/s':>12} "
        f"{'ratio':>6} {'reset ms':>9}"
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['config']:>16} {r['vehicles']:>8} {r['cvs']:>4} {r['env_steps_per_s']:>12.0f} "
            f"{r['raw_steps_per_s']:>12.0f} {r['ratio']:>6.2f} {r['reset_ms']:>9.1f}"
        )
    return "\n".join(lines)
