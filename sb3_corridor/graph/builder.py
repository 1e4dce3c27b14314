"""Build the paper's vehicle-interaction graph from padded vehicle snapshots.

Input: a batch of B snapshots padded to M vehicle rows (the ``raw`` / ``nodes`` / ``mask``
fields of the observation, see ``envs.observation``). Output: a :class:`DenseGraph` with

* ``adj`` (B, 3, M, M) bool — one directed adjacency per edge type, ``adj[b, t, i, j]``
  meaning "j is a neighbour of i" (messages flow j -> i):

  - type 0, proximity: ``|p_i - p_j| < d_max`` (50 m, Euclidean in the road plane);
  - type 1, lane adjacency: ``|lane_i - lane_j| <= 1`` and ``|x_i - x_j| < 30 m``;
  - type 2, EMV influence: every vehicle <-> the EMV, both directions.

  No type contains self-pairs; self-loops are added to the union only.
* ``union`` (B, M, M) bool — E = E_prox ∪ E_lane ∪ E_EMV, plus self-loops on real nodes
  when ``GraphConfig.self_loops``.
* ``edge_attr`` (B, M, M, 4) — the 4-d edge features of (i, j):
  ``[Δp / d_max, Δv / v_lim, 1[lane_i = lane_j], τ]`` with ``Δp = x_j - x_i`` and
  ``Δv = v_j - v_i``. Δp and Δv are scaled (by 50 m and the speed limit) so they are of
  order one like the node features; the paper leaves them unscaled.
  **An edge of several types** is one edge whose type value τ is the largest of its
  types' values (proximity 0, lane 0.5, EMV 1): EMV influence dominates, then lane
  adjacency. The per-type adjacencies keep the full membership. Self-loops carry the
  paper's identity features ``[0, 0, 1, 0.5]``.
* ``mask`` (B, M) bool — real vehicle rows.

Pure PyTorch (no SUMO, no env): the env's observations, the policies and the plots use
this one implementation. :func:`to_pyg` converts to a ``torch_geometric`` ``Batch``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sb3_corridor.envs.observation import (
    RAW_LANE,
    RAW_V,
    RAW_X,
    RAW_Y,
    ObservationLayout,
)

EDGE_FEATURES = 4
EDGE_TYPE_VALUES = (0.0, 0.5, 1.0)
SELF_LOOP_FEATURES = (0.0, 0.0, 1.0, 0.5)
NODE_IS_EMV = 6  # column of the node features


@dataclass(frozen=True)
class GraphConfig:
    """Graph construction constants (paper values).

    :param proximity_range: [m] d_max of proximity edges (also scales Δp)
    :param lane_range: [m] longitudinal range of lane-adjacency edges
    :param local_radius: [m] r_local of the controller's local subgraph
    :param speed_scale: [m/s] scale of Δv (the speed limit)
    :param self_loops: add self-loops to the union adjacency
    """

    proximity_range: float = 50.0
    lane_range: float = 30.0
    local_radius: float = 30.0
    speed_scale: float = 13.89
    self_loops: bool = True


@dataclass
class DenseGraph:
    """A batch of padded graphs (see the module docstring for every field)."""

    x: torch.Tensor  # (B, M, 8) node features
    adj: torch.Tensor  # (B, 3, M, M) bool, per edge type
    union: torch.Tensor  # (B, M, M) bool
    edge_attr: torch.Tensor  # (B, M, M, 4)
    mask: torch.Tensor  # (B, M) bool

    def masked_nodes(self, keep: torch.Tensor) -> DenseGraph:
        """The subgraph induced by the nodes where ``keep`` (B, M) is true."""
        pair = keep[:, :, None] & keep[:, None, :]
        return DenseGraph(
            x=self.x * keep[..., None],
            adj=self.adj & pair[:, None],
            union=self.union & pair,
            edge_attr=self.edge_attr * pair[..., None],
            mask=self.mask & keep,
        )


def build_graph(
    nodes: torch.Tensor, raw: torch.Tensor, mask: torch.Tensor, config: GraphConfig | None = None
) -> DenseGraph:
    """The paper's graph of each padded snapshot.

    :param nodes: (B, M, 8) normalised node features (column 6 = is_EMV)
    :param raw: (B, M, 5) raw [x, y, v, lane, length]
    :param mask: (B, M) real vehicle rows (bool or 0/1)
    """
    cfg = config or GraphConfig()
    mask = mask.bool()
    x, y, v, lane = raw[..., RAW_X], raw[..., RAW_Y], raw[..., RAW_V], raw[..., RAW_LANE]
    dx = x[:, None, :] - x[:, :, None]  # (B, i, j) = x_j - x_i
    dy = y[:, None, :] - y[:, :, None]
    dv = v[:, None, :] - v[:, :, None]
    dlane = (lane[:, None, :] - lane[:, :, None]).abs()
    m = mask.shape[1]
    pair = mask[:, :, None] & mask[:, None, :]
    pair = pair & ~torch.eye(m, dtype=torch.bool, device=mask.device)
    is_emv = (nodes[..., NODE_IS_EMV] > 0.5) & mask
    prox = (dx.square() + dy.square() < cfg.proximity_range**2) & pair
    lane_adj = (dlane <= 1.5) & (dx.abs() < cfg.lane_range) & pair
    emv = (is_emv[:, :, None] | is_emv[:, None, :]) & pair
    adj = torch.stack([prox, lane_adj, emv], dim=1)
    union = prox | lane_adj | emv
    tau = torch.where(emv, 1.0, torch.where(lane_adj, 0.5, 0.0)).to(nodes.dtype)
    edge_attr = (
        torch.stack(
            [dx / cfg.proximity_range, dv / cfg.speed_scale, (dlane < 0.5).to(nodes.dtype), tau],
            dim=-1,
        )
        * union[..., None]
    )
    if cfg.self_loops:
        eye = torch.eye(m, dtype=torch.bool, device=mask.device) & mask[:, :, None]
        union = union | eye
        loop = torch.tensor(SELF_LOOP_FEATURES, dtype=nodes.dtype, device=nodes.device)
        edge_attr = torch.where(eye[..., None], loop, edge_attr)
    return DenseGraph(
        x=nodes * mask[..., None], adj=adj, union=union, edge_attr=edge_attr, mask=mask
    )


def graph_from_observation(
    obs: torch.Tensor, layout: ObservationLayout, config: GraphConfig | None = None
) -> DenseGraph:
    """:func:`build_graph` of a batch of flat observations (B, size)."""
    m = layout.max_vehicles
    nodes = obs[:, layout.nodes].reshape(-1, m, 8)
    raw = obs[:, layout.raw].reshape(-1, m, 5)
    return build_graph(nodes, raw, obs[:, layout.mask] > 0.5, config)


def within_radius(raw: torch.Tensor, mask: torch.Tensor, radius: float) -> torch.Tensor:
    """(B, M, M) bool: real vehicles i, j closer than ``radius`` in the road plane (i == j too).

    Row i of the result is the node set of i's local subgraph.
    """
    xy = raw[..., [RAW_X, RAW_Y]]
    return (torch.cdist(xy, xy) < radius) & mask[:, :, None] & mask[:, None, :]


def local_subgraph(
    graph: DenseGraph, raw: torch.Tensor, ego: torch.Tensor, config: GraphConfig | None = None
) -> DenseGraph:
    """The controller's view: vehicles within ``local_radius`` of the ego (ego included).

    :param raw: (B, M, 5) raw quantities of the same snapshots
    :param ego: (B,) long row index of the ego vehicle
    """
    cfg = config or GraphConfig()
    idx = torch.arange(raw.shape[0], device=raw.device)
    keep = within_radius(raw, graph.mask, cfg.local_radius)[idx, ego]
    return graph.masked_nodes(keep)


def to_pyg(graph: DenseGraph):
    """Convert to a ``torch_geometric`` ``Batch`` of the real nodes and union edges.

    Edge (j -> i) is stored as ``edge_index[:, e] = [j, i]`` (PyG's source -> target), with
    ``edge_attr[e]`` the features of (i, j); ``edge_type_mask`` (E, 3) keeps membership.
    """
    from torch_geometric.data import Batch, Data

    data = []
    for b in range(graph.x.shape[0]):
        keep = graph.mask[b].nonzero().flatten()
        remap = torch.full((graph.mask.shape[1],), -1, dtype=torch.long, device=keep.device)
        remap[keep] = torch.arange(len(keep), device=keep.device)
        i, j = graph.union[b].nonzero(as_tuple=True)
        data.append(
            Data(
                x=graph.x[b, keep],
                edge_index=torch.stack([remap[j], remap[i]]),
                edge_attr=graph.edge_attr[b, i, j],
                edge_type_mask=graph.adj[b, :, i, j].T,
                num_nodes=len(keep),
            )
        )
    return Batch.from_data_list(data)
