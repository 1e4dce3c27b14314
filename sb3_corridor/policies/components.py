"""The three parts of ``CorridorPolicy``: Planner, Controller and Critic.

Each has a graph variant (encoders on the vehicle-interaction graph, ``nn.GraphEncoder``)
and an MLP variant (the ``mlp`` ablation: MLPs on the 19-d local observation, and on the
flattened global state for the critic). ``build_components`` picks them once, when the
policy is built, as SB3's ``mlp_extractor`` does, so the policy's methods never ask which
kind they run.

* :class:`Planner`: a per-agent embedding (the ego node of the global graph, or the
  local observation's MLP) and, in the hierarchical variants, the strategy head and the
  corridor-lane head (on the pooled graph).
* :class:`Controller`: a per-agent context (the ego's 30 m local subgraph, or the local
  MLP), the plan embedding and the head that outputs the mean command. A flat policy's
  controller is the head alone, on the planner's embedding.
* :class:`Critic`: the centralized value (pooled global graph, agent-aware: see
  ``policies.corridor_policy``), before value de-normalisation.

The global graphs of a batch are built once per call (:func:`global_graphs`) and handed
to every part that reads them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn

from sb3_corridor.envs.actions import STRATEGIES
from sb3_corridor.envs.observation import (
    LOCAL_FEATURES,
    NODE_FEATURES,
    RAW_FEATURES,
    ObservationLayout,
)
from sb3_corridor.graph.builder import DenseGraph, GraphConfig, build_graph, within_radius
from sb3_corridor.nn import GraphEncoder
from sb3_corridor.nn.mlp import mlp
from sb3_corridor.policies.dedup import unique_rows


class GlobalGraphs(NamedTuple):
    """The distinct global graphs of a batch, each row's graph index and raw (U, M', 5)."""

    graph: DenseGraph
    inverse: torch.Tensor
    raw: torch.Tensor


def global_graphs(
    obs: torch.Tensor, layout: ObservationLayout, config: GraphConfig, deduplicate: bool
) -> GlobalGraphs:
    """Build each distinct global graph of ``obs`` once (all slots of a step share one),
    cropping padded vehicle rows beyond the largest real graph."""
    shared = obs[:, layout.shared]
    if deduplicate:
        shared, inverse = unique_rows(shared)
    else:
        inverse = torch.arange(obs.shape[0], device=obs.device)
    m = layout.max_vehicles
    n_nodes, n_raw = m * NODE_FEATURES, m * RAW_FEATURES
    nodes = shared[:, :n_nodes].reshape(-1, m, NODE_FEATURES)
    raw = shared[:, n_nodes : n_nodes + n_raw].reshape(-1, m, RAW_FEATURES)
    mask = shared[:, n_nodes + n_raw :] > 0.5
    # rows are filled from 0 upward: crop padding beyond the largest real graph
    real = mask.any(0).nonzero()
    keep = int(real.max()) + 1 if real.numel() else 1
    nodes, raw, mask = nodes[:, :keep], raw[:, :keep], mask[:, :keep]
    return GlobalGraphs(build_graph(nodes, raw, mask, config), inverse, raw)


def masked_mean(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of node embeddings (U, M, D) over real nodes (U, M)."""
    w = mask.to(h.dtype)[..., None]
    return (h * w).sum(1) / w.sum(1).clamp_min(1.0)


def masked_max(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Max of node embeddings over real nodes (0 for a graph without any)."""
    out = h.masked_fill(~mask[..., None], float("-inf")).amax(1)
    return torch.where(torch.isfinite(out), out, torch.zeros_like(out))


def plan_onehot(plan: torch.Tensor, n_lanes: int) -> torch.Tensor:
    """One-hot strategy ‖ one-hot corridor lane of integer plans (B, 2)."""
    top = len(STRATEGIES)
    return torch.cat(
        [
            nn.functional.one_hot(plan[:, 0].clamp(0, top - 1), top),
            nn.functional.one_hot(plan[:, 1].clamp(0, n_lanes - 1), n_lanes),
        ],
        dim=1,
    )


def held_plan(obs: torch.Tensor, layout: ObservationLayout) -> torch.Tensor:
    """The plan (strategy, corridor lane) the env holds for each row, as integers (B, 2)."""
    return torch.cat([obs[:, layout.strategy], obs[:, layout.corridor]], 1).round().long()


def _ego(obs: torch.Tensor, layout: ObservationLayout, nodes: int) -> torch.Tensor:
    """Each row's ego node index, clamped to the cropped graph."""
    return obs[:, layout.ego_index][:, 0].round().long().clamp(0, nodes - 1)


def take_rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[index]`` along dim 0 through ``index_select``: the same values, and a backward
    (``index_add_``) about 10x faster on CPU than advanced indexing's (``index_put_``
    with accumulation) at the update's sizes (``benchmark train``)."""
    return x.index_select(0, index)


def take_nodes(h: torch.Tensor, graph: torch.Tensor, node: torch.Tensor) -> torch.Tensor:
    """``h[graph, node]`` of node embeddings (U, M, D) -> (B, D), via :func:`take_rows`."""
    return take_rows(h.reshape(-1, h.shape[-1]), graph * h.shape[1] + node)


def _encode(encoder: GraphEncoder, g: DenseGraph) -> torch.Tensor:
    return encoder.forward_dense(g.x, g.union, g.edge_attr, g.mask)


# ---------------------------------------------------------------------- planner
class Planner(nn.Module):
    """Per-agent embedding and, with ``n_lanes`` > 0, the strategy and corridor heads.

    :param encoder: a ``GraphEncoder`` (graph variant) or an MLP on the local observation
    :param out_dim: the encoder's output size
    :param heads: (strategy head, corridor head), or ``None`` for a flat policy (no plan)
    """

    def __init__(
        self, encoder: nn.Module, out_dim: int, heads: tuple[nn.Module, nn.Module] | None
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.out_dim = out_dim
        if heads is not None:
            self.strategy_head, self.corridor_head = heads

    def embed(
        self, obs: torch.Tensor, layout: ObservationLayout, graphs: GlobalGraphs | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(per-agent embedding, input of the corridor head), both (B, out_dim)."""
        raise NotImplementedError

    def plan_logits(
        self, emb: torch.Tensor, corridor_in: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Strategy logits (B, 4) and corridor-lane logits (B, lanes)."""
        return self.strategy_head(emb), self.corridor_head(corridor_in)


class GraphPlanner(Planner):
    """The ego node's embedding on the global graph; the corridor head reads its mean pool."""

    def embed(self, obs, layout, graphs):
        g, inverse, _ = graphs
        h = _encode(self.encoder, g)  # (U, M', D)
        emb = take_nodes(h, inverse, _ego(obs, layout, h.shape[1]))
        return emb, take_rows(masked_mean(h, g.mask), inverse)


class MLPPlanner(Planner):
    """An MLP on the 19-d local observation (both heads read it)."""

    def embed(self, obs, layout, graphs):
        emb = self.encoder(obs[:, layout.local])
        return emb, emb


# ---------------------------------------------------------------------- controller
class Controller(nn.Module):
    """Mean command of each agent: per-agent context ‖ plan embedding -> MLP -> tanh.

    :param plan_embed: the plan one-hot's embedding, or ``None`` for a flat policy
    :param encoder: the context encoder (``GraphEncoder`` on the local subgraph, or an
        MLP on the local observation); ``None`` for a flat policy, whose context is the
        planner's embedding
    :param head: context [‖ plan embedding] -> one output per command (2: [accel, lane],
        3: + lateral offset)
    :param scale: half range of each command (the action space's): the mean is
        ``scale * tanh(head(.))``
    :param radius: [m] local subgraph radius (graph variant)
    """

    def __init__(
        self,
        plan_embed: nn.Module | None,
        encoder: nn.Module | None,
        head: nn.Sequential,
        scale: tuple[float, ...],
        radius: float = 0.0,
    ) -> None:
        super().__init__()
        if plan_embed is not None:  # registered first: the optimizer's parameter order
            self.plan_embed = plan_embed
        self.encoder = encoder
        self.head = head
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32))
        self.radius = radius

    def context(
        self,
        obs: torch.Tensor,
        layout: ObservationLayout,
        graphs: GlobalGraphs | None,
        planner_emb: torch.Tensor,
    ) -> torch.Tensor:
        """Per-agent context (B, context_dim); a flat controller's is the planner's."""
        return planner_emb

    def mean(self, context: torch.Tensor, plan_onehot: torch.Tensor | None = None) -> torch.Tensor:
        """Mean command (B, control_dim) in command units."""
        if plan_onehot is not None:
            context = torch.cat([context, self.plan_embed(plan_onehot.to(context.dtype))], 1)
        return torch.tanh(self.head(context)) * self.scale


class GraphController(Controller):
    """The ego node's embedding on its local subgraph (vehicles within ``radius``)."""

    def context(self, obs, layout, graphs, planner_emb):
        g, inverse, raw = graphs
        ego = _ego(obs, layout, g.x.shape[1])
        idx = torch.arange(ego.shape[0], device=ego.device)
        # "within r_local" once per distinct graph, then one row per agent
        near = within_radius(raw, g.mask, self.radius)  # (U, M, M)
        keep = near[inverse, ego]  # (B, M)
        # gather each agent's local nodes to the front and crop to the largest local graph
        k = max(int(keep.sum(1).max()), 1)
        order = torch.argsort((~keep).to(torch.int8), dim=1, stable=True)[:, :k]  # (B, K)
        kept = torch.gather(keep, 1, order)
        rows = inverse[:, None]
        x = g.x[rows, order]  # (B, K, 8)
        adj = g.union[rows[:, :, None], order[:, :, None], order[:, None, :]]
        adj = adj & (kept[:, :, None] & kept[:, None, :])
        edge = g.edge_attr[rows[:, :, None], order[:, :, None], order[:, None, :]]
        h = self.encoder.forward_dense(x, adj, edge, kept)
        ego_pos = (order == ego[:, None]).to(torch.int8).argmax(1)
        return take_nodes(h, idx, ego_pos)


class MLPController(Controller):
    """An MLP on the 19-d local observation."""

    def context(self, obs, layout, graphs, planner_emb):
        return self.encoder(obs[:, layout.local])


# ---------------------------------------------------------------------- critic
class Critic(nn.Module):
    """Normalised value of each row from the global state (centralized, CTDE).

    :param encoder: ``GraphEncoder`` on the global graph, or an MLP on the flattened
        global state (node features ‖ mask)
    :param out_dim: the encoder's output size
    :param head: the value head (input: :meth:`input_dim`)
    :param hidden: its hidden sizes (to rebuild it)
    :param agent_aware: join the slot's own features to the pooled state (module doc of
        ``policies.corridor_policy``)
    :param n_lanes: lanes of the held plan's one-hot (0: flat policy, no plan features)
    :param deduplicate: encode each distinct global state once (MLP variant; the graph
        variant gets deduplicated graphs)
    :param variant: size of the scenario variant's observation fields the head also reads
        (``ObservationLayout.variant``; 0 on the plain scenarios)
    """

    def __init__(
        self,
        encoder: nn.Module,
        out_dim: int,
        head: nn.Sequential,
        hidden: tuple[int, ...],
        agent_aware: bool,
        n_lanes: int,
        deduplicate: bool = True,
        variant: int = 0,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = head
        self.out_dim, self.hidden, self.n_lanes = out_dim, tuple(hidden), n_lanes
        self.deduplicate = deduplicate
        self.agent_aware = agent_aware
        self.variant = variant

    @classmethod
    def pooled_dim(cls, out_dim: int, agent_aware: bool) -> int:
        """Size of the encoder's part of the head's input."""
        raise NotImplementedError

    @classmethod
    def input_dim(cls, out_dim: int, agent_aware: bool, n_lanes: int, variant: int = 0) -> int:
        """Input size of the value head (pooled state [+ the slot's own features]
        [+ the variant's fields])."""
        size = cls.pooled_dim(out_dim, agent_aware) + variant
        if agent_aware:
            size += LOCAL_FEATURES
            if n_lanes:
                size += len(STRATEGIES) + n_lanes + 1  # held plan one-hot, decision
        return size

    def new_head(self, agent_aware: bool) -> nn.Sequential:
        """A value head for the given critic input."""
        size = self.input_dim(self.out_dim, agent_aware, self.n_lanes, self.variant)
        return mlp((size, *self.hidden, 1), last_act=False)

    def rebuild_head(self, agent_aware: bool) -> None:
        """A fresh value head for the given critic input (loading older models)."""
        device = self.head[0].weight.device
        self.agent_aware = agent_aware
        self.head = self.new_head(agent_aware).to(device)

    def state_features(
        self, obs: torch.Tensor, layout: ObservationLayout, graphs: GlobalGraphs | None
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """The encoder's features: ``(pooled (U, P) per distinct state, each row's state
        index (B,), per-row features [the ego node's embedding])``."""
        raise NotImplementedError

    def forward(
        self, obs: torch.Tensor, layout: ObservationLayout, graphs: GlobalGraphs | None
    ) -> torch.Tensor:
        pooled, inverse, own = self.state_features(obs, layout, graphs)
        if self.variant:  # the incident, the second EMV, the junction: not in the graph
            own.append(obs[:, layout.variant])
        if self.agent_aware:
            own.append(obs[:, layout.local])
            if self.n_lanes:
                held = plan_onehot(held_plan(obs, layout), self.n_lanes).to(obs.dtype)
                own += [held, obs[:, layout.decision]]
        # The head's input is [pooled ‖ own]; its first layer is split the same way, so the
        # pooled part (most of the input) is multiplied once per distinct state instead of
        # once per row: W [p ‖ o] + b = (W_p p)[inverse] + W_o o + b, the same function
        first, rest = self.head[0], self.head[1:]
        n = pooled.shape[1]
        if not own:
            return rest(take_rows(nn.functional.linear(pooled, first.weight, first.bias), inverse))
        x = take_rows(nn.functional.linear(pooled, first.weight[:, :n]), inverse)
        x = x + nn.functional.linear(torch.cat(own, dim=1), first.weight[:, n:], first.bias)
        return rest(x)


class GraphCritic(Critic):
    """Mean ‖ max pool of the global graph [‖ the ego node's embedding]."""

    @classmethod
    def pooled_dim(cls, out_dim, agent_aware):
        return 2 * out_dim + (out_dim if agent_aware else 0)

    def state_features(self, obs, layout, graphs):
        g, inverse, _ = graphs
        h = _encode(self.encoder, g)
        pooled = torch.cat([masked_mean(h, g.mask), masked_max(h, g.mask)], dim=-1)
        own = [take_nodes(h, inverse, _ego(obs, layout, h.shape[1]))] if self.agent_aware else []
        return pooled, inverse, own


class MLPCritic(Critic):
    """An MLP on the flattened global state (each distinct state once)."""

    @classmethod
    def pooled_dim(cls, out_dim, agent_aware):
        return out_dim  # no ego node: the local observation stands for it

    def state_features(self, obs, layout, graphs):
        m = layout.max_vehicles
        state = torch.cat([obs[:, layout.nodes], obs[:, layout.mask]], dim=1)
        if self.deduplicate:
            state, inverse = unique_rows(state)
        else:
            inverse = torch.arange(obs.shape[0], device=obs.device)
        return self.encoder(state.reshape(-1, m * (NODE_FEATURES + 1))), inverse, []


# ---------------------------------------------------------------------- building
class Components(NamedTuple):
    """The built parts of one policy."""

    planner: Planner
    controller: Controller
    critic: Critic


def build_components(
    kind: str,
    arch: dict[str, Any],
    layout: ObservationLayout,
    *,
    n_lanes: int,
    control_scale: tuple[float, ...],
    edge_features: bool,
    agent_aware: bool,
    graph_config: GraphConfig,
    deduplicate: bool,
    local_context: bool = False,
    corridor_context: bool = False,
) -> Components:
    """Planner, Controller and Critic of an encoder ``kind`` (``gat``, ``gcn``, ``mlp``);
    ``n_lanes`` 0 builds a flat policy (no plan); ``control_scale``: half range of each
    command (one controller output each); ``local_context``: the strategy and control
    heads also read the 19-d local observation (``CorridorPolicy``); they and the value
    head always read the scenario variant's fields (``ObservationLayout.variant``, none on
    the plain scenarios); ``corridor_context``: the corridor head reads them too.

    The modules are created in one fixed order (planner encoder, critic encoder, value
    head, plan heads, plan embedding, controller encoder, control head): the order of
    the random initialisation, so a seed gives the weights it gave before the split."""

    def encoder(dims: tuple[int, ...], heads: int) -> GraphEncoder:
        return GraphEncoder(
            NODE_FEATURES,
            dims,
            heads=heads,
            edge_dim=4 if edge_features else None,
            attention=kind == "gat",
        )

    graph = kind != "mlp"
    if graph:
        plan_enc = encoder(arch["planner_dims"], arch["planner_heads"])
        critic_enc = encoder(arch["critic_dims"], arch["critic_heads"])
        plan_out, critic_out = plan_enc.out_dim, critic_enc.out_dim
    else:
        dims = arch["mlp_dims"]
        plan_enc = mlp((LOCAL_FEATURES, *dims))
        critic_enc = mlp((layout.max_vehicles * (NODE_FEATURES + 1), *dims))
        plan_out = critic_out = dims[-1]
    critic_cls = GraphCritic if graph else MLPCritic
    value_in = critic_cls.input_dim(critic_out, agent_aware, n_lanes, layout.variant_size)
    value_head = mlp((value_in, *arch["critic_mlp"], 1), last_act=False)
    heads = plan_embed = ctrl_enc = None
    extra = (LOCAL_FEATURES if local_context else 0) + layout.variant_size
    head_in = plan_out + extra
    if n_lanes:
        corridor_in = plan_out + (layout.variant_size if corridor_context else 0)
        heads = (nn.Linear(plan_out + extra, len(STRATEGIES)), nn.Linear(corridor_in, n_lanes))
        plan_embed = nn.Linear(len(STRATEGIES) + n_lanes, arch["plan_embedding"])
        if graph:
            ctrl_enc = encoder(arch["controller_dims"], arch["controller_heads"])
            head_in = ctrl_enc.out_dim
        else:
            ctrl_enc = mlp((LOCAL_FEATURES, *arch["controller_dims"]))
            head_in = arch["controller_dims"][-1]
        head_in += arch["plan_embedding"] + extra
    control_head = mlp((head_in, *arch["control_hidden"], len(control_scale)), last_act=False)
    planner = (GraphPlanner if graph else MLPPlanner)(plan_enc, plan_out, heads)
    critic = critic_cls(
        critic_enc,
        critic_out,
        value_head,
        arch["critic_mlp"],
        agent_aware,
        n_lanes,
        deduplicate,
        layout.variant_size,
    )
    if not n_lanes:
        controller = Controller(None, None, control_head, control_scale)
    else:
        ctrl_cls = GraphController if graph else MLPController
        controller = ctrl_cls(
            plan_embed, ctrl_enc, control_head, control_scale, graph_config.local_radius
        )
    return Components(planner, controller, critic)
