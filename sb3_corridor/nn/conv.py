"""Graph layers of the paper (Sec. III-C), with a sparse (PyG) and a dense batched backend.

:class:`GraphAttentionLayer` implements, per head k,

.. math::

    e^k_{ij} = \\mathrm{LeakyReLU}\\big(a_k^\\top [W_k h_i \\| W_k h_j \\| W^e_k e_{ij}]\\big),

    \\alpha^k_{ij} = \\mathrm{softmax}_{j \\in N(i)}(e^k_{ij}),

    h'_i = \\mathrm{LayerNorm}\\Big(\\mathrm{ReLU}\\big(\\big\\|_{k} \\textstyle\\sum_{j \\in N(i)}
    \\alpha^k_{ij} W_k h_j\\big)\\Big)

(heads concatenated, so ``out_dim = heads x per-head dim``). The parameters live in a
``torch_geometric.nn.GATConv`` (``edge_dim`` set, no bias, no automatic self-loops: the
graph builder adds the paper's self-loops): GATConv's
``a_src^T W h_j + a_dst^T W h_i + a_edge^T W_e e_ij`` is exactly ``a^T [W h_i ‖ W h_j ‖ W_e
e_ij]`` with ``a`` split in three. The sparse backend calls that GATConv; the dense backend
evaluates the same equation on padded ``(B, M, M)`` adjacency, which is much faster for
many small graphs (see ``python -m sb3_corridor.benchmark layers``).

Variants for the ablations, same interface:

* ``attention=False`` (GCN variant): uniform neighbour weights, ``α_ij = 1 / |N(i)|``;
* ``edge_dim=None`` (no-edge-features variant): the ``W_e e_ij`` term is dropped.

A node without neighbours (no self-loop either) aggregates nothing: its output is
``LayerNorm(0)``; padded rows of the dense backend are zeroed.

Shapes:
    - dense: ``h (B, M, in_dim)``, ``adj (B, M, M)`` bool (``adj[b, i, j]``: j -> i),
      ``edge_attr (B, M, M, edge_dim)``, ``mask (B, M)`` -> ``(B, M, out_dim)``
    - sparse: ``x (N, in_dim)``, ``edge_index (2, E)`` (source, target),
      ``edge_attr (E, edge_dim)`` -> ``(N, out_dim)``
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import GATConv
from torch_geometric.utils import scatter

BACKENDS = ("dense", "sparse")


class GraphAttentionLayer(nn.Module):
    """One GAT (or GCN-variant) layer with LayerNorm(ReLU(.)) on top.

    :param in_dim: input node feature size
    :param out_dim: output size (all heads concatenated); divisible by ``heads``
    :param heads: attention heads (default 4)
    :param edge_dim: edge feature size (default 4); ``None`` ignores edge features
    :param attention: ``False`` for uniform neighbour weights (GCN variant)
    :param negative_slope: LeakyReLU slope of the attention logits (default 0.2)
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        heads: int = 4,
        edge_dim: int | None = 4,
        attention: bool = True,
        negative_slope: float = 0.2,
    ) -> None:
        super().__init__()
        if out_dim % heads:
            raise ValueError(f"out_dim={out_dim} must be divisible by heads={heads}")
        self.in_dim, self.out_dim, self.heads = in_dim, out_dim, heads
        self.edge_dim = edge_dim if attention else None
        self.attention = attention
        self.negative_slope = negative_slope
        if attention:
            self.conv = GATConv(
                in_dim,
                out_dim // heads,
                heads=heads,
                concat=True,
                negative_slope=negative_slope,
                add_self_loops=False,
                edge_dim=edge_dim,
                bias=False,
            )
        else:
            self.lin = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = nn.LayerNorm(out_dim)

    def reset_parameters(self) -> None:
        """Re-initialise every parameter (GATConv's glorot scheme, LayerNorm to identity)."""
        if self.attention:
            self.conv.reset_parameters()
        else:
            self.lin.reset_parameters()
        self.norm.reset_parameters()

    def __repr__(self) -> str:
        kind = "GAT" if self.attention else "GCN"
        return (
            f"{self.__class__.__name__}({kind}, {self.in_dim} -> {self.out_dim}, "
            f"heads={self.heads}, edge_dim={self.edge_dim})"
        )

    # ------------------------------------------------------------------ dense
    def forward_dense(
        self,
        h: torch.Tensor,
        adj: torch.Tensor,
        edge_attr: torch.Tensor | None,
        mask: torch.Tensor,
        return_attention: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Dense batched forward; optionally also the attention ``(B, M, M, heads)``."""
        b, m, _ = h.shape
        if self.attention:
            conv = self.conv
            hc, c = self.heads, self.out_dim // self.heads
            w = conv.lin.weight  # (H * C, in)
            wh = F.linear(h, w)  # (B, M, H * C)
            # the node terms a_dst^T W h_i, a_src^T W h_j of every head straight from h:
            # a^T (W h) = (a^T W) h, one small matmul instead of one on W h per head
            w_h = w.view(hc, c, -1)
            att = torch.cat([conv.att_dst.view(hc, c, 1), conv.att_src.view(hc, c, 1)])
            s = F.linear(h, (att * torch.cat([w_h, w_h])).sum(1))  # (B, M, 2H)
            s = s.transpose(1, 2)  # (B, 2H, M): [dst heads, src heads]
            logits = s[:, :hc, :, None] + s[:, hc:, None, :]  # (B, H, i, j)
            if self.edge_dim is not None and edge_attr is not None:
                # a_edge^T W_e e_ij = e_ij . v_h with v_h = W_e,h^T a_edge,h  (H, edge_dim)
                w_e = conv.lin_edge.weight.view(hc, c, -1)
                v = (w_e * conv.att_edge.view(hc, c, 1)).sum(1)
                logits = logits + F.linear(edge_attr, v).permute(0, 3, 1, 2)
            logits = F.leaky_relu(logits, self.negative_slope)
            # masked softmax over j: a finite fill, zeroed afterwards (-inf gives NaN rows
            # for nodes without neighbours, whose second derivatives are NaN even behind
            # nan_to_num: TRPO's Hessian-vector products; -1e9 gives them a uniform row,
            # then 0). torch.softmax beats a hand-written masked exp / sum here at every
            # size the policies use (forward + backward, ``benchmark layers``).
            mask4 = adj[:, None]
            alpha = torch.softmax(logits.masked_fill(~mask4, -1e9), dim=-1) * mask4
            heads_first = wh.view(b, m, hc, c).transpose(1, 2)  # (B, H, M, C)
            out = (alpha @ heads_first).transpose(1, 2).reshape(b, m, self.out_dim)
            if return_attention:
                alpha = alpha.permute(0, 2, 3, 1)  # (B, i, j, H) for inspection
        else:
            wh = self.lin(h)
            a = adj.to(h.dtype)
            deg = a.sum(-1, keepdim=True).clamp_min(1.0)
            alpha = (a / deg)[..., None]
            out = (a / deg) @ wh
        out = self.norm(F.relu(out)) * mask[..., None].to(h.dtype)
        return (out, alpha) if return_attention else out

    # ------------------------------------------------------------------ sparse
    def forward_sparse(
        self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor | None
    ) -> torch.Tensor:
        """Sparse forward on a PyG edge list (message passing)."""
        if self.attention:
            out = self.conv(x, edge_index, edge_attr if self.edge_dim is not None else None)
        else:
            src, dst = edge_index
            out = scatter(self.lin(x)[src], dst, dim=0, dim_size=x.shape[0], reduce="mean")
        return self.norm(F.relu(out))


class GraphEncoder(nn.Module):
    """A stack of :class:`GraphAttentionLayer` (e.g. the planner: 64, 128, 128; 4 heads).

    :param in_dim: node feature size (8)
    :param dims: output size of each layer
    :param heads: heads of each layer (an int applies to all)
    :param edge_dim: edge feature size, ``None`` to ignore edge features
    :param attention: ``False`` for the GCN variant
    """

    def __init__(
        self,
        in_dim: int,
        dims: tuple[int, ...],
        heads: int | tuple[int, ...] = 4,
        edge_dim: int | None = 4,
        attention: bool = True,
    ) -> None:
        super().__init__()
        heads_t = (heads,) * len(dims) if isinstance(heads, int) else tuple(heads)
        if len(heads_t) != len(dims):
            raise ValueError(f"heads {heads_t} must match dims {dims}")
        sizes = (in_dim, *dims)
        self.layers = nn.ModuleList(
            GraphAttentionLayer(sizes[k], sizes[k + 1], heads_t[k], edge_dim, attention)
            for k in range(len(dims))
        )
        self.out_dim = sizes[-1]

    def forward_dense(self, h, adj, edge_attr, mask) -> torch.Tensor:
        """(B, M, in_dim) -> (B, M, out_dim)."""
        for layer in self.layers:
            h = layer.forward_dense(h, adj, edge_attr, mask)
        return h

    def forward_sparse(self, x, edge_index, edge_attr) -> torch.Tensor:
        """(N, in_dim) -> (N, out_dim)."""
        for layer in self.layers:
            x = layer.forward_sparse(x, edge_index, edge_attr)
        return x
