"""The EMV's lateral driver (``emv_lateral="gap"``): steer into the freest path ahead.

SUMO's ``latAlignment="arbitrary"`` alone keeps an EMV at the centre of its lane; it does
not look for a rescue lane between two lanes. This driver does, every step: for each
lateral position the EMV's body could take on the road (a grid at the sublane
resolution) it measures the free distance ahead (to the rear of the nearest vehicle whose
body, widened by ``min_gap_lat`` on both sides, overlaps the EMV's there; capped at
``emv_lookahead``) and steers (``changeSublane``) to the position with the longest one,
preferring the nearest of those within ``TIE_MARGIN`` of the best. A cleared lane (the
paper's corridor) and a rescue lane between lanes are both found; SUMO keeps the lateral
move safe.
"""

from __future__ import annotations

import numpy as np

from sb3_corridor.sim.config import ScenarioConfig

TIE_MARGIN = 1.0  # [m] free distances this close to the best count as equally good
DEADBAND = 0.05  # [m] lateral errors below this are not corrected


class GapSeekingDriver:
    """Chooses the EMV's lateral target each step.

    :param config: scenario (road width, widths, lateral gap, lookahead)
    :param emv_width: [m]
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        w = config.emv_width
        road = config.lanes * config.lane_width
        step = min(config.lateral_resolution, 0.25)
        self.candidates = np.arange(w / 2 + 0.05, road - w / 2 - 0.05 + 1e-9, step)
        self.target = float("nan")

    def free_distance(self, snap, widths: np.ndarray) -> np.ndarray:
        """Free distance ahead [m] of every candidate lateral centre."""
        cfg = self.config
        x_e = snap.x[0]
        rear = snap.x - snap.length
        others = snap.present.copy()
        others[0] = False
        ahead = others & (snap.x > x_e - snap.length[0]) & (rear < x_e + cfg.emv_lookahead)
        if not ahead.any():
            return np.full(len(self.candidates), cfg.emv_lookahead)
        dist = np.maximum(rear[ahead] - x_e, 0.0)
        half = (widths[ahead] + cfg.emv_width) / 2 + cfg.min_gap_lat
        overlap = np.abs(self.candidates[:, None] - snap.y[ahead][None, :]) < half[None, :]
        return np.where(overlap, dist[None, :], cfg.emv_lookahead).min(axis=1)

    def step(self, api, emv_id: str, snap, widths: np.ndarray) -> None:
        """Steer the EMV towards the freest lateral position (before ``simulation.step``)."""
        free = self.free_distance(snap, widths)
        y = snap.y[0]
        good = free >= free.max() - TIE_MARGIN
        choice = self.candidates[good][np.argmin(np.abs(self.candidates[good] - y))]
        self.target = float(choice)
        if abs(choice - y) > DEADBAND:
            api.vehicle.changeSublane(emv_id, float(choice - y))
