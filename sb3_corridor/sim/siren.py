"""Human drivers' response to the EMV's siren (``hv_compliance``), through TraCI.

SUMO's bluelight device makes *every* vehicle near the EMV react; field studies report
that only 16-84 % of drivers form a rescue lane correctly. So each human-driven vehicle
complies with probability ``hv_compliance`` (one draw per driver and episode, see
``sim.scenario.sample_drivers``). A complying driver hears the siren once the EMV's front
is within ``siren_range`` behind its rear bumper (or alongside), and after
``siren_reaction_time`` moves to its lane's outer edge: the leftmost lane's drivers to
the left, everyone else to the right (the rescue lane between the leftmost lane and the
rest), by switching SUMO's lateral alignment (sublane model); a driver who changes lane
meanwhile takes the new lane's side. When the EMV has passed it returns to the lane
centre (and, with a second EMV still to come, waits for its siren). Non-complying
drivers do nothing special.
"""

from __future__ import annotations

import numpy as np

from sb3_corridor.sim.config import ScenarioConfig

PASSED_MARGIN = 5.0  # [m] the EMV's rear this far past a driver's front: back to the centre


class SirenResponse:
    """Per-episode state machine of the complying human drivers.

    :param config: scenario (siren range, reaction time, lanes)
    :param rows: snapshot rows of the complying human-driven vehicles
    """

    def __init__(self, config: ScenarioConfig, rows: np.ndarray) -> None:
        self.config = config
        self.rows = np.asarray(rows, dtype=int)
        self.heard_at = np.full(len(self.rows), np.nan)
        self.stage = np.zeros(len(self.rows), dtype=np.int8)  # 0 wait, 1 at the edge, 2 done
        self.side = [""] * len(self.rows)  # the alignment set while at the edge
        self.heard_emv = np.zeros(len(self.rows), dtype=int)  # which EMV (0: the first)
        self.reacted = np.zeros(len(self.rows), dtype=bool)

    def step(self, api, ids: list[str], snap, emv_rows: tuple[int, ...] = (0,)) -> None:
        """Issue this step's alignment changes (before ``simulation.step``).

        :param emv_rows: snapshot row of each EMV, in the order they came (the rows of two
            EMVs swap when the first leaves the segment, ``sim.simulation``). A driver
            hears the nearest EMV behind it; once that one has passed, it waits for the
            next EMV that has not passed it yet, or is done.
        """
        cfg, t = self.config, snap.time
        veh = api.vehicle
        for k, row in enumerate(self.rows.tolist()):
            stage = self.stage[k]
            if stage == 2 or not snap.present[row]:
                continue
            front = snap.x[row]
            if stage == 1:
                e = emv_rows[self.heard_emv[k]]
                if snap.x[e] - snap.length[e] > front + PASSED_MARGIN:
                    veh.setLateralAlignment(ids[row], "center")
                    self.side[k] = ""
                    behind = [snap.present[r] and snap.x[r] - snap.length[r] <= front
                              for r in emv_rows]  # fmt: skip
                    self.stage[k] = 0 if any(behind) else 2
                    self.heard_at[k] = np.nan
                else:  # a driver who changed lane keeps to the edge away from the corridor
                    self._align(veh, ids[row], k, int(snap.lane[row]))
                continue
            if np.isnan(self.heard_at[k]):
                rear = front - snap.length[row]
                near = [(rear - snap.x[r], i) for i, r in enumerate(emv_rows)
                        if snap.present[r] and front > snap.x[r]
                        and rear - snap.x[r] <= cfg.siren_range]  # fmt: skip
                if not near:
                    continue
                self.heard_at[k], self.heard_emv[k] = t, min(near)[1]
            if t - self.heard_at[k] >= cfg.siren_reaction_time - 1e-9:
                self._align(veh, ids[row], k, int(snap.lane[row]))
                self.stage[k] = 1
                self.reacted[k] = True

    def _align(self, veh, vid: str, k: int, lane: int) -> None:
        """Align driver ``k`` to its lane's edge away from the corridor (if not already)."""
        cfg = self.config
        side = "left" if lane == cfg.lanes - 1 and cfg.lanes > 1 else "right"
        if side != self.side[k]:
            veh.setLateralAlignment(vid, side)
            self.side[k] = side

    @property
    def n_reacted(self) -> int:
        """Drivers that have moved to the edge so far."""
        return int(self.reacted.sum())
