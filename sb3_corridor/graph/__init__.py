"""Vehicle-interaction graphs (paper Sec. III-B): a pure function of padded snapshots."""

from sb3_corridor.graph.builder import (
    EDGE_FEATURES,
    EDGE_TYPE_VALUES,
    DenseGraph,
    GraphConfig,
    build_graph,
    graph_from_observation,
    local_subgraph,
)

__all__ = [
    "EDGE_FEATURES",
    "EDGE_TYPE_VALUES",
    "DenseGraph",
    "GraphConfig",
    "build_graph",
    "graph_from_observation",
    "local_subgraph",
]
