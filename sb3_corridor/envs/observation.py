"""The observation encoding: one flat ``float32`` vector per agent slot.

Everything a policy may need is packed into a single ``Box`` so that SuperSuit and SB3
handle it without Dict-space special cases; :class:`ObservationLayout` gives the slices.
With ``M = max_vehicles`` padded vehicle rows (row 0 is always the EMV, rows 1.. the
background vehicles in a fixed per-episode order) the vector is, in this order:

=============  =========  ==================================================================
field          size       meaning
=============  =========  ==================================================================
``active``     1          1.0 if this slot holds a CV that is still in the network, else 0.
                          An inactive slot's whole vector is zero and its actions are ignored.
``ego_index``  1          row of the ego vehicle in the padded arrays below (float).
``local``      19         the paper's local observation o_i (Sec. III-A), normalised:
                          [dx_EMV/L, dv_EMV/v_lim, dlane_EMV,            (EMV relative to ego)
                          x/L, v/v_lim, lane/max(lanes-1, 1), a/a_scale,  (ego)
                          4 x (gap/d_nb, dv/v_lim, exists)]               (neighbours)
                          neighbours: front and back in the ego lane, nearest front and back
                          in an adjacent lane; gap is bumper to bumper; a missing neighbour is
                          [1, 0, 0].
``nodes``      M x 8      the paper's node features x_j (Sec. III-B), row-major:
                          [x/L, y/lane_width, v/v_lim, a/a_scale, lane/lanes, is_CV, is_EMV,
                          |p_j - p_EMV|/L].
``raw``        M x 5      raw quantities for edges: [x (m), y (m from the right road edge),
                          v (m/s), lane (index), length (m)].
``mask``       M          1.0 for a real vehicle row, 0.0 for padding / vehicles gone.
=============  =========  ==================================================================

The global ``state()`` is ``nodes ‖ raw ‖ mask``, identical for every agent.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.simulation import Snapshot

NODE_FEATURES = 8
RAW_FEATURES = 5
LOCAL_FEATURES = 19
RAW_X, RAW_Y, RAW_V, RAW_LANE, RAW_LENGTH = range(RAW_FEATURES)


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of the flat observation for ``max_vehicles`` padded vehicle rows."""

    max_vehicles: int

    @cached_property
    def active(self) -> slice:
        return slice(0, 1)

    @cached_property
    def ego_index(self) -> slice:
        return slice(1, 2)

    @cached_property
    def local(self) -> slice:
        return slice(2, 2 + LOCAL_FEATURES)

    @cached_property
    def nodes(self) -> slice:
        start = self.local.stop
        return slice(start, start + self.max_vehicles * NODE_FEATURES)

    @cached_property
    def raw(self) -> slice:
        start = self.nodes.stop
        return slice(start, start + self.max_vehicles * RAW_FEATURES)

    @cached_property
    def mask(self) -> slice:
        start = self.raw.stop
        return slice(start, start + self.max_vehicles)

    @cached_property
    def shared(self) -> slice:
        """The ego-independent part (``nodes ‖ raw ‖ mask``), equal to ``state()``."""
        return slice(self.nodes.start, self.mask.stop)

    @property
    def size(self) -> int:
        return self.mask.stop

    @property
    def state_size(self) -> int:
        return self.shared.stop - self.shared.start

    def unpack(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split a batch ``(..., size)`` of observations into named, reshaped fields."""
        lead = obs.shape[:-1]
        m = self.max_vehicles
        return {
            "active": obs[..., self.active][..., 0],
            "ego_index": obs[..., self.ego_index][..., 0],
            "local": obs[..., self.local],
            "nodes": obs[..., self.nodes].reshape(*lead, m, NODE_FEATURES),
            "raw": obs[..., self.raw].reshape(*lead, m, RAW_FEATURES),
            "mask": obs[..., self.mask],
        }


class ObservationEncoder:
    """Turns a :class:`Snapshot` into per-slot observations and the global state.

    :param scenario: scenario (normalisation constants)
    :param max_vehicles: padded number of vehicle rows M (EMV included)
    :param accel_scale: [m/s^2] normaliser of accelerations
    :param neighbour_range: [m] normaliser (and cap) of neighbour gaps
    """

    def __init__(self, scenario: ScenarioConfig, max_vehicles: int, accel_scale: float = 4.0,
                 neighbour_range: float = 50.0) -> None:
        self.scenario = scenario
        self.layout = ObservationLayout(max_vehicles)
        self.accel_scale = accel_scale
        self.neighbour_range = neighbour_range

    def shared(self, snap: Snapshot) -> np.ndarray:
        """The global state vector ``nodes ‖ raw ‖ mask`` (float32)."""
        cfg, m = self.scenario, self.layout.max_vehicles
        n = snap.x.shape[0]
        pres = snap.present
        nodes = np.zeros((m, NODE_FEATURES), dtype=np.float32)
        raw = np.zeros((m, RAW_FEATURES), dtype=np.float32)
        mask = np.zeros(m, dtype=np.float32)
        d_emv = np.hypot(snap.x - snap.x[0], snap.y - snap.y[0])
        nodes[:n] = np.stack(
            [
                snap.x / cfg.road_length,
                snap.y / cfg.lane_width,
                snap.speed / cfg.speed_limit,
                snap.accel / self.accel_scale,
                snap.lane / cfg.lanes,
                snap.is_cv,
                snap.is_emv,
                d_emv / cfg.road_length,
            ],
            axis=1,
        ) * pres[:, None]
        raw[:n] = np.stack([snap.x, snap.y, snap.speed, snap.lane, snap.length], axis=1) * pres[
            :, None
        ]
        mask[:n] = pres
        return np.concatenate([nodes.ravel(), raw.ravel(), mask])

    def local(self, snap: Snapshot, rows: np.ndarray) -> np.ndarray:
        """The 19-d local observations of the vehicles at snapshot ``rows``: (len(rows), 19)."""
        cfg = self.scenario
        k = len(rows)
        out = np.zeros((k, LOCAL_FEATURES), dtype=np.float32)
        if k == 0:
            return out
        x, v, lane, length = snap.x, snap.speed, snap.lane, snap.length
        xi, vi, li = x[rows, None], v[rows, None], lane[rows, None]
        out[:, 0] = (x[0] - x[rows]) / cfg.road_length
        out[:, 1] = (v[0] - v[rows]) / cfg.speed_limit
        out[:, 2] = lane[0] - lane[rows]
        out[:, 3] = x[rows] / cfg.road_length
        out[:, 4] = v[rows] / cfg.speed_limit
        out[:, 5] = lane[rows] / max(cfg.lanes - 1, 1)
        out[:, 6] = snap.accel[rows] / self.accel_scale
        # bumper gaps to every other present vehicle: (k, n)
        other = snap.present[None, :] & (np.arange(x.shape[0])[None, :] != rows[:, None])
        ahead = x[None, :] > xi
        front_gap = (x[None, :] - length[None, :]) - xi
        back_gap = (xi - length[rows, None]) - x[None, :]
        gap = np.where(ahead, front_gap, back_gap)
        dlane = np.abs(lane[None, :] - li)
        dv = (v[None, :] - vi) / cfg.speed_limit
        big = np.inf
        col = 7
        for lane_ok in (dlane == 0, dlane == 1):
            for side in (ahead, ~ahead):
                cand = np.where(other & lane_ok & side, gap, big)
                j = np.argmin(cand, axis=1)
                found = np.isfinite(cand[np.arange(k), j])
                g = np.clip(cand[np.arange(k), j] / self.neighbour_range, -1.0, 1.0)
                out[:, col] = np.where(found, g, 1.0)
                out[:, col + 1] = np.where(found, dv[np.arange(k), j], 0.0)
                out[:, col + 2] = found
                col += 3
        return out

    def encode(self, snap: Snapshot, rows: np.ndarray, active: np.ndarray,
               n_slots: int) -> tuple[np.ndarray, np.ndarray]:
        """Observations of all ``n_slots`` agent slots, shape (n_slots, size), and the state.

        :param rows: snapshot row of the CV in each of the first ``len(rows)`` slots
        :param active: bool per CV slot (len(rows)); inactive slots get zeros
        """
        lay = self.layout
        state = self.shared(snap)
        obs = np.zeros((n_slots, lay.size), dtype=np.float32)
        k = len(rows)
        if k:
            obs[:k, lay.shared] = state
            obs[:k, lay.active] = 1.0
            obs[:k, lay.ego_index] = rows[:, None]
            obs[:k, lay.local] = self.local(snap, rows)
            obs[:k][~active] = 0.0
        return obs, state
