"""Graph construction against the paper's definitions (pure, no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.graph import GraphConfig, build_graph, local_subgraph
from sb3_corridor.graph.builder import to_pyg


def _snapshot(xs, lanes, vs=None, emv=0, m=6):
    n = len(xs)
    raw = torch.zeros(1, m, 5)
    nodes = torch.zeros(1, m, 8)
    raw[0, :n, 0] = torch.tensor(xs, dtype=torch.float32)
    raw[0, :n, 1] = (torch.tensor(lanes, dtype=torch.float32) + 0.5) * 3.5
    raw[0, :n, 2] = torch.tensor(vs or [5.0] * n, dtype=torch.float32)
    raw[0, :n, 3] = torch.tensor(lanes, dtype=torch.float32)
    nodes[0, emv, 6] = 1.0
    mask = torch.zeros(1, m, dtype=torch.bool)
    mask[0, :n] = True
    return nodes, raw, mask


def test_edge_types_follow_the_paper():
    # 0: EMV at 0 (lane 0); 1: 20 m lane 0; 2: 45 m lane 1; 3: 120 m lane 0; 4: 140 m lane 1
    nodes, raw, mask = _snapshot([0, 20, 45, 120, 140], [0, 0, 1, 0, 1])
    g = build_graph(nodes, raw, mask, GraphConfig(self_loops=False))
    prox, lane, emv = g.adj[0]
    assert prox[1, 2] and prox[2, 1]  # |p| = hypot(25, 3.5) < 50
    assert not prox[1, 3] and prox[3, 4]
    assert lane[1, 2] is not None and lane[1, 2]  # |dx| = 25 < 30, adjacent lanes
    assert not lane[0, 2]  # |dx| = 45 >= 30
    assert lane[3, 4]
    assert emv[0, 4] and emv[4, 0] and not emv[1, 2]  # every vehicle <-> EMV only
    assert emv[0].sum() == 4 and emv[:, 0].sum() == 4
    assert not g.union[0, 5].any() and not g.union[0, :, 5].any()  # padding has no edges
    assert not torch.diagonal(g.union[0]).any()


def test_edge_features_and_type_priority():
    nodes, raw, mask = _snapshot([0, 20, 45], [0, 0, 1], vs=[12.0, 5.0, 4.0])
    g = build_graph(nodes, raw, mask)
    e = g.edge_attr[0]
    # (1 -> 2): prox + lane -> tau 0.5; dx = 25 / 50, dv = -1 / 13.89, other lane
    np.testing.assert_allclose(e[1, 2], [0.5, -1 / 13.89, 0.0, 0.5], rtol=1e-5)
    # (0, 1): prox + lane + EMV -> tau 1 (EMV dominates); same lane
    np.testing.assert_allclose(e[0, 1], [0.4, -7 / 13.89, 1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(e[1, 0, 0], -0.4)  # directed: dx = x_j - x_i
    for i in range(3):  # self-loops with identity features
        assert g.union[0, i, i]
        np.testing.assert_allclose(e[i, i], [0, 0, 1, 0.5])
    assert not g.union[0, 3, 3]  # no self-loop on padding


def test_local_subgraph_keeps_vehicles_within_30m_of_the_ego():
    nodes, raw, mask = _snapshot([0, 20, 45, 60, 200], [0, 0, 1, 0, 1])
    g = build_graph(nodes, raw, mask)
    sub = local_subgraph(g, raw, torch.tensor([2]))
    assert sub.mask[0].tolist() == [False, True, True, True, False, False]
    assert not sub.union[0, 0].any() and sub.union[0, 1, 2]


def test_pyg_conversion_preserves_edges_and_features():
    nodes, raw, mask = _snapshot([0, 20, 45, 120], [0, 0, 1, 0])
    g = build_graph(nodes, raw, mask)
    batch = to_pyg(g)
    assert batch.num_nodes == 4
    assert batch.edge_index.shape[1] == int(g.union.sum())
    for e in range(batch.edge_index.shape[1]):
        j, i = batch.edge_index[:, e].tolist()
        assert g.union[0, i, j]
        assert torch.equal(batch.edge_attr[e], g.edge_attr[0, i, j])


@pytest.mark.parametrize("batch", [1, 5])
def test_batched_build_equals_one_by_one(batch):
    rng = np.random.default_rng(0)
    items = [
        _snapshot(list(rng.uniform(0, 200, k)), list(rng.integers(0, 2, k)), m=8)
        for k in rng.integers(1, 8, batch)
    ]
    nodes = torch.cat([it[0] for it in items])
    raw = torch.cat([it[1] for it in items])
    mask = torch.cat([it[2] for it in items])
    g = build_graph(nodes, raw, mask)
    for b, it in enumerate(items):
        one = build_graph(*it)
        assert torch.equal(g.union[b], one.union[0])
        assert torch.equal(g.edge_attr[b], one.edge_attr[0])
