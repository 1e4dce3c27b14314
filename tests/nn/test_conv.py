"""Dense and sparse backends compute the same layer (and the layer the paper defines)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from sb3_corridor.graph import build_graph
from sb3_corridor.graph.builder import to_pyg
from sb3_corridor.nn import GraphAttentionLayer, GraphEncoder


def _random_graphs(sizes, m=12, seed=0, isolated=True):
    gen = torch.Generator().manual_seed(seed)
    b = len(sizes)
    nodes = torch.randn(b, m, 8, generator=gen)
    raw = torch.zeros(b, m, 5)
    raw[..., 0] = torch.rand(b, m, generator=gen) * 200
    raw[..., 3] = torch.randint(0, 2, (b, m), generator=gen).float()
    raw[..., 1] = (raw[..., 3] + 0.5) * 3.5
    raw[..., 2] = torch.rand(b, m, generator=gen) * 12
    nodes[..., 6] = 0.0
    mask = torch.zeros(b, m, dtype=torch.bool)
    for k, n in enumerate(sizes):
        mask[k, :n] = True
        nodes[k, 0, 6] = 1.0  # EMV
    g = build_graph(nodes, raw, mask)
    if isolated:  # graph 0's last node: no edges at all, not even a self-loop
        last = sizes[0] - 1
        g.union[0, last, :] = False
        g.union[0, :, last] = False
    return g


def _paper_reference(layer: GraphAttentionLayer, g, b):
    """The paper's equation for one graph, node by node, with explicit concatenation."""
    conv = layer.conv
    hc, c = layer.heads, layer.out_dim // layer.heads
    w = conv.lin.weight.view(hc, c, -1)
    we = conv.lin_edge.weight.view(hc, c, -1)
    a = torch.cat([conv.att_dst, conv.att_src, conv.att_edge], dim=-1)[0]  # (H, 3C)
    n = int(g.mask[b].sum())
    out = torch.zeros(n, layer.out_dim)
    for i in range(n):
        heads = []
        for k in range(hc):
            nbrs = [j for j in range(n) if g.union[b, i, j]]
            if not nbrs:
                heads.append(torch.zeros(c))
                continue
            wh = [w[k] @ g.x[b, j] for j in range(n)]
            logits = torch.stack(
                [a[k] @ torch.cat([wh[i], wh[j], we[k] @ g.edge_attr[b, i, j]]) for j in nbrs]
            )
            alpha = torch.softmax(F.leaky_relu(logits, 0.2), 0)
            heads.append(sum(alpha[t] * wh[j] for t, j in enumerate(nbrs)))
        out[i] = torch.cat(heads)
    return layer.norm(F.relu(out))


@pytest.mark.parametrize("attention,edge_dim", [(True, 4), (True, None), (False, None)])
def test_dense_equals_sparse_on_mixed_sizes(attention, edge_dim):
    torch.manual_seed(0)
    sizes = [7, 1, 12, 3, 9]  # includes a one-vehicle graph and (graph 0) an isolated node
    g = _random_graphs(sizes)
    layer = GraphAttentionLayer(8, 16, heads=4, edge_dim=edge_dim, attention=attention)
    with torch.no_grad():  # non-trivial LayerNorm affine parameters
        layer.norm.weight.uniform_(0.5, 1.5)
        layer.norm.bias.uniform_(-0.5, 0.5)
    dense = layer.forward_dense(g.x, g.union, g.edge_attr, g.mask)
    batch = to_pyg(g)
    sparse = layer.forward_sparse(batch.x, batch.edge_index, batch.edge_attr)
    assert (dense[~g.mask] == 0).all()
    diff = (dense[g.mask] - sparse).abs().max().item()
    assert diff <= 1e-5, diff


def test_dense_layer_is_the_papers_equation():
    torch.manual_seed(1)
    g = _random_graphs([6, 4])
    layer = GraphAttentionLayer(8, 8, heads=2, edge_dim=4)
    dense = layer.forward_dense(g.x, g.union, g.edge_attr, g.mask)
    for b in range(2):
        ref = _paper_reference(layer, g, b)
        assert (dense[b, : ref.shape[0]] - ref).abs().max() <= 1e-5


def test_encoder_stack_and_gradients():
    g = _random_graphs([5, 9], isolated=False)
    enc = GraphEncoder(8, (64, 128, 128), heads=4)
    out = enc.forward_dense(g.x, g.union, g.edge_attr, g.mask)
    assert out.shape == (2, 12, 128)
    out.sum().backward()
    assert all(p.grad is not None for p in enc.parameters())
    batch = to_pyg(g)
    sparse = enc.forward_sparse(batch.x, batch.edge_index, batch.edge_attr)
    assert (out[g.mask] - sparse).abs().max() <= 1e-4


def test_bad_head_count():
    with pytest.raises(ValueError, match="divisible"):
        GraphAttentionLayer(8, 10, heads=4)


def test_a_graph_alone_and_in_a_large_batch_give_the_same_output():
    """Each graph's output depends on that graph only (padding and batch size do not
    leak into it), from one graph at inference to the update's hundreds."""
    torch.manual_seed(2)
    sizes = [7, 1, 12, 3, 9] * 60  # 300 graphs padded to 12 nodes
    g = _random_graphs(sizes)
    layer = GraphAttentionLayer(8, 16, heads=4, edge_dim=4)
    big = layer.forward_dense(g.x, g.union, g.edge_attr, g.mask)
    for b in (0, 1, 150, 299):  # one graph at a time
        one = layer.forward_dense(
            g.x[b : b + 1], g.union[b : b + 1], g.edge_attr[b : b + 1], g.mask[b : b + 1]
        )
        assert (one[0] - big[b]).abs().max() <= 1e-5


@pytest.mark.parametrize("graphs", [2, 300])  # an inference-sized and an update-sized batch
def test_second_derivatives_are_finite_with_padding_and_isolated_nodes(graphs):
    """TRPO's Hessian-vector products differentiate the encoder twice; rows without
    neighbours (padding, isolated nodes) must not turn them into NaN."""
    g = _random_graphs(([5, 9] * 150)[:graphs])
    enc = GraphEncoder(8, (16, 16), heads=4)
    params = list(enc.parameters())
    out = enc.forward_dense(g.x, g.union, g.edge_attr, g.mask)
    loss = (out[g.mask] ** 2).mean()
    grads = torch.autograd.grad(loss, params, create_graph=True)
    flat = torch.cat([gr.flatten() for gr in grads])
    v = torch.randn_like(flat)
    hvp = torch.autograd.grad((flat * v).sum(), params, allow_unused=True)
    assert all(h is not None and torch.isfinite(h).all() for h in hvp)
    assert any(h.abs().sum() > 0 for h in hvp)
