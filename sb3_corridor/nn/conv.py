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
SMALL_SOFTMAX = 1 << 14  # logits elements below which torch.softmax is the faster path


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
            # heads-first layout (B, H, M, .) so the aggregation is one batched matmul
            wh = (h @ conv.lin.weight.T).view(b, m, hc, c).transpose(1, 2)  # (B, H, M, C)
            # both node terms in one matmul: [a_dst, a_src]^T W h  -> (B, H, M, 2)
            att = torch.stack([conv.att_dst, conv.att_src], dim=-1).view(1, hc, c, 2)
            s = wh @ att
            logits = s[..., :, None, 0] + s[..., None, :, 1]  # (B, H, i, j)
            if self.edge_dim is not None and edge_attr is not None:
                # a_edge^T W_e e_ij = e_ij . v_h with v_h = W_e,h^T a_edge,h  (H, edge_dim)
                w_e = conv.lin_edge.weight.view(hc, c, -1)
                v = (w_e * conv.att_edge.view(hc, c, 1)).sum(1)
                logits = logits + (edge_attr @ v.T).permute(0, 3, 1, 2)
            logits = F.leaky_relu(logits, self.negative_slope)
            # Masked softmax over j written out: torch.softmax over a last dim of ~15 is
            # ~10x slower on CPU than these element-wise ops, and exp() of -inf or of large
            # negatives takes a slow path, so masked entries are set to the row max
            # (exp(0) = 1) and zeroed afterwards. Rows without neighbours get alpha = 0.
            # Small inputs (one env step at inference) are bound by per-op overhead instead,
            # where torch.softmax's 3 ops beat these 8.
            mask4 = adj[:, None]
            if logits.numel() <= SMALL_SOFTMAX:
                # a finite fill, zeroed afterwards: -inf gives NaN rows (no neighbours)
                # whose second derivatives are NaN even behind nan_to_num (TRPO's
                # Hessian-vector products); -1e9 gives them a uniform row instead
                alpha = torch.softmax(logits.masked_fill(~mask4, -1e9), dim=-1) * mask4
            else:
                row_max = logits.masked_fill(~mask4, float("-inf")).amax(dim=-1, keepdim=True)
                row_max = row_max.clamp_min(-1e30).detach()  # any constant works; no gradient
                e = torch.exp(torch.where(mask4, logits, row_max) - row_max) * mask4
                alpha = e / e.sum(dim=-1, keepdim=True).clamp_min(1e-30)
            out = (alpha @ wh).transpose(1, 2).reshape(b, m, self.out_dim)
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
