"""The traffic state a scenario produces: density, speed and flow on the segment.

Measured under ``nocontrol`` (nobody reacts to the EMV) on the part of the segment ahead
of the EMV (the whole segment while it is upstream): density k = vehicles there / (its
length x lanes) [veh/km/lane], space-mean speed v [m/s] and flow q = k v [veh/h/lane],
time-averaged over each episode's steps, then over episodes. This is where a scenario's
point lies on the fundamental diagram: the ``congested`` levels must sit on its congested
branch (speed falling as density rises), the ``paper`` scenario's low speed comes from its
drivers' desire at a low density instead.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from sb3_corridor.baselines import get_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.stats import episode_seeds
from sb3_corridor.sim.simulation import CollisionWarning

MIN_REGION = 20.0  # [m] shorter stretches ahead of the EMV are not sampled (noisy)


def measure(config: EnvConfig, episodes: int, seed: int = 1) -> dict[str, float]:
    """Mean density, speed and flow ahead of the EMV over ``episodes`` episodes."""
    env = CorridorParallelEnv(get_baseline("nocontrol").env_config(config))
    cfg = env.config.scenario
    k_ep, v_ep = [], []
    try:
        for s in episode_seeds(seed, episodes):
            env.reset(seed=s)
            ks, vs = [], []
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", CollisionWarning)
                while env.agents:
                    env.step({})
                    snap = env.simulation.snapshot
                    start = min(max(float(snap.x[0]), 0.0), cfg.road_length)
                    region = cfg.road_length - start
                    if region < MIN_REGION:
                        continue
                    x = snap.x[1:]
                    ahead = snap.present[1:] & (x > start) & (x <= cfg.road_length)
                    ks.append(ahead.sum() / (region / 1000.0) / cfg.lanes)
                    if ahead.any():
                        vs.append(float(snap.speed[1:][ahead].mean()))
            if ks:
                k_ep.append(float(np.mean(ks)))
            if vs:
                v_ep.append(float(np.mean(vs)))
    finally:
        env.close()
    k, v = float(np.mean(k_ep)), float(np.mean(v_ep))
    return {"density": k, "speed": v, "flow": k * v * 3.6, "episodes": episodes}


def measure_scenarios(names: list[str], episodes: int, seed: int = 1) -> list[dict[str, Any]]:
    """:func:`measure` for each named scenario, with its configured density and bottleneck."""
    rows = []
    for name in names:
        config = EnvConfig.from_kwargs(scenario=name)
        scen = config.scenario
        rows.append(
            {
                "scenario": name,
                "vehicles": list(scen.vehicles),
                "density_set": None if scen.density is None else list(scen.density),
                "bottleneck_speed": scen.bottleneck_speed if scen.bottleneck_length else None,
                **measure(config, episodes, seed),
            }
        )
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    """A Markdown table of :func:`measure_scenarios`' rows."""
    lines = [
        "| scenario | vehicles | density set [veh/km/lane] | bottleneck [m/s] | "
        "density measured [veh/km/lane] | speed [m/s] | flow [veh/h/lane] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        dens = "-" if r["density_set"] is None else "{:g}-{:g}".format(*r["density_set"])
        neck = "-" if r["bottleneck_speed"] is None else f"{r['bottleneck_speed']:g}"
        lines.append(
            f"| {r['scenario']} | {r['vehicles'][0]}-{r['vehicles'][1]} | {dens} | {neck} | "
            f"{r['density']:.1f} | {r['speed']:.2f} | {r['flow']:.0f} |"
        )
    return "\n".join(lines)
