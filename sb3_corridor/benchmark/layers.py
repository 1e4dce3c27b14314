"""GAT layer cost per graph: dense batched backend vs PyG sparse backend.

Forward + backward of one :class:`~sb3_corridor.nn.GraphAttentionLayer` (8 -> 64, 4 heads,
4-d edge features) on random corridor graphs built by ``graph.build_graph``; graph
construction and the PyG conversion are done once outside the timed loop. Single CPU
thread. ratio = sparse time / dense time (> 1: dense is faster).
"""

from __future__ import annotations

import time
from typing import Any

import torch

from sb3_corridor.graph import build_graph
from sb3_corridor.graph.builder import to_pyg
from sb3_corridor.nn import GraphAttentionLayer

DEFAULT_GRID = ((1, 15), (64, 15), (256, 15), (1, 25), (64, 25), (256, 25))
CROSSOVER_NODES = (15, 25, 50, 100, 200)


def random_graphs(batch: int, nodes: int, seed: int = 0):
    """``batch`` corridor-like graphs of ``nodes`` vehicles (EMV at row 0), 2 lanes.

    The road grows with the vehicle count (200 m per 15 vehicles, the paper's density) so
    that the node sweep shows how each backend scales with graph *size*, not density.
    """
    gen = torch.Generator().manual_seed(seed)
    raw = torch.zeros(batch, nodes, 5)
    raw[..., 0] = torch.rand(batch, nodes, generator=gen) * 200.0 * max(nodes, 15) / 15
    raw[..., 3] = torch.randint(0, 2, (batch, nodes), generator=gen).float()
    raw[..., 1] = (raw[..., 3] + 0.5) * 3.5
    raw[..., 2] = torch.rand(batch, nodes, generator=gen) * 12
    feats = torch.randn(batch, nodes, 8, generator=gen)
    feats[..., 6] = 0.0
    feats[:, 0, 6] = 1.0
    return build_graph(feats, raw, torch.ones(batch, nodes, dtype=torch.bool))


def _time(fn, min_time: float = 0.3, min_reps: int = 3) -> float:
    fn()  # warm-up
    reps, start = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - start < min_time:
        fn()
        reps += 1
    return (time.perf_counter() - start) / reps


def measure(batch: int, nodes: int, min_time: float = 0.3) -> dict[str, Any]:
    """µs per graph for both backends at one (batch, nodes) point."""
    torch.manual_seed(0)
    layer = GraphAttentionLayer(8, 64, heads=4, edge_dim=4)
    g = random_graphs(batch, nodes)
    pyg = to_pyg(g)
    x_d = g.x.clone().requires_grad_(True)
    x_s = pyg.x.clone().requires_grad_(True)

    def dense() -> None:
        layer.zero_grad(set_to_none=True)
        layer.forward_dense(x_d, g.union, g.edge_attr, g.mask).sum().backward()

    def sparse() -> None:
        layer.zero_grad(set_to_none=True)
        layer.forward_sparse(x_s, pyg.edge_index, pyg.edge_attr).sum().backward()

    d, s = _time(dense, min_time) / batch * 1e6, _time(sparse, min_time) / batch * 1e6
    return {
        "batch": batch,
        "nodes": nodes,
        "dense_us_per_graph": round(d, 2),
        "sparse_us_per_graph": round(s, 2),
        "ratio": round(s / d, 2),
    }


def run(grid=DEFAULT_GRID, crossover=CROSSOVER_NODES, min_time: float = 0.3) -> dict[str, Any]:
    """The benchmark grid plus a node-count sweep at batch 64 (where sparse starts to win)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = [measure(b, n, min_time) for b, n in grid]
        sweep = [measure(64, n, min_time) for n in crossover]
    finally:
        torch.set_num_threads(threads)
    wins = [r["nodes"] for r in sweep if r["ratio"] < 1.0]
    return {
        "rows": rows,
        "crossover_batch64": sweep,
        "sparse_wins_from_nodes": wins[0] if wins else None,
    }


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text tables of :func:`run`'s result."""
    head = f"{'batch':>6} {'nodes':>6} {'dense us/graph':>15} {'sparse us/graph':>16} {'ratio':>6}"
    out = [head]
    for r in result["rows"] + [None] + result["crossover_batch64"]:
        if r is None:
            out.append("-- node sweep at batch 64 --")
            continue
        out.append(
            f"{r['batch']:>6} {r['nodes']:>6} {r['dense_us_per_graph']:>15.1f} "
            f"{r['sparse_us_per_graph']:>16.1f} {r['ratio']:>6.2f}"
        )
    win = result["sparse_wins_from_nodes"]
    out.append("sparse wins from " + (f"{win} nodes" if win else "no node count tested"))
    return "\n".join(out)
