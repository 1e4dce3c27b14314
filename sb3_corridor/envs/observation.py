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
                          x/L, v/v_lim, lane/lanes, a/a_scale,            (ego)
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
_EGO_COLUMNS = np.array([0, 2, 4, 3])  # node columns x/L, v/v_lim, lane/lanes, a/a_scale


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
        self._arange = np.arange(max_vehicles)
        # EMV-relative features: dx/L and dv/v_lim come from node columns directly; the lane
        # difference is in lanes, so undo the node's 1/lanes normalisation.
        self._emv_rel_scale = np.array([1.0, 1.0, scenario.lanes], dtype=np.float32)

    def shared(self, snap: Snapshot) -> np.ndarray:
        """The global state vector ``nodes ‖ raw ‖ mask`` (float32, a new array)."""
        cfg, m = self.scenario, self.layout.max_vehicles
        n = snap.x.shape[0]
        state = np.zeros(self.layout.state_size, dtype=np.float32)
        nodes = state[: m * NODE_FEATURES].reshape(m, NODE_FEATURES)[:n]
        raw = state[m * NODE_FEATURES : m * (NODE_FEATURES + RAW_FEATURES)].reshape(
            m, RAW_FEATURES
        )[:n]
        pres = snap.present
        nodes[:, 0] = snap.x / cfg.road_length
        nodes[:, 1] = snap.y / cfg.lane_width
        nodes[:, 2] = snap.speed / cfg.speed_limit
        nodes[:, 3] = snap.accel / self.accel_scale
        nodes[:, 4] = snap.lane / cfg.lanes
        nodes[:, 5] = snap.is_cv
        nodes[:, 6] = snap.is_emv
        nodes[:, 7] = np.hypot(snap.x - snap.x[0], snap.y - snap.y[0]) / cfg.road_length
        raw[:, RAW_X] = snap.x
        raw[:, RAW_Y] = snap.y
        raw[:, RAW_V] = snap.speed
        raw[:, RAW_LANE] = snap.lane
        raw[:, RAW_LENGTH] = snap.length
        if not pres.all():  # vehicles that left the network become padding
            nodes[~pres] = 0.0
            raw[~pres] = 0.0
        state[m * (NODE_FEATURES + RAW_FEATURES) :][:n] = pres
        return state

    def local(self, snap: Snapshot, rows: np.ndarray, state: np.ndarray) -> np.ndarray:
        """The 19-d local observations of the vehicles at snapshot ``rows``: (len(rows), 19).

        ``state`` is :meth:`shared` of the same snapshot (its node features are reused).
        """
        cfg, m = self.scenario, self.layout.max_vehicles
        k = len(rows)
        out = np.empty((k, LOCAL_FEATURES), dtype=np.float32)
        if k == 0:
            return out
        nodes = state[: m * NODE_FEATURES].reshape(m, NODE_FEATURES)
        # ego [x/L, v/v_lim, lane/lanes, a/a_scale] and EMV - ego in the same units
        ego = nodes[rows][:, _EGO_COLUMNS]
        out[:, 3:7] = ego
        out[:, 0:3] = (nodes[0, _EGO_COLUMNS[:3]] - ego[:, :3]) * self._emv_rel_scale
        # All four neighbour searches at once: candidates (4, k, n) -> argmin over n.
        x, v, lane, length = snap.x, snap.speed, snap.lane, snap.length
        xi, li = x[rows, None], lane[rows, None]
        other = snap.present & (self._arange[: x.shape[0]] != rows[:, None])
        ahead = x > xi
        gap = np.where(ahead, (x - length) - xi, (xi - length[rows, None]) - x)
        dlane = np.abs(lane - li)
        same = (dlane == 0) & other
        adj = (dlane == 1) & other
        cond = np.stack([same & ahead, same & ~ahead, adj & ahead, adj & ~ahead])
        cand = np.where(cond, gap, np.inf)
        j = cand.argmin(axis=2)  # (4, k)
        best = np.take_along_axis(cand, j[..., None], axis=2)[..., 0]  # (4, k)
        found = np.isfinite(best)
        nb = np.empty((3, 4, k), dtype=np.float32)
        nb[0] = np.where(found, np.clip(best / self.neighbour_range, -1.0, 1.0), 1.0)
        nb[1] = np.where(found, (v[j] - v[rows]) / cfg.speed_limit, 0.0)
        nb[2] = found
        out[:, 7:] = nb.transpose(2, 1, 0).reshape(k, 12)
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
            obs[:k, lay.local] = self.local(snap, rows, state)
            obs[:k][~active] = 0.0
        return obs, state
