"""Graph layers (GAT / GCN variants) with sparse PyG and dense batched backends."""

from sb3_corridor.nn.conv import GraphAttentionLayer, GraphEncoder

__all__ = ["GraphAttentionLayer", "GraphEncoder"]
