"""``CorridorPolicy``: the hierarchical GAT policy and its ablations, one implementation.

Architecture (paper Sec. III-C), all sizes configurable:

* **planner** (hierarchical variants): a 3-layer graph encoder (64, 128, 128; 4 heads) on
  the *global* graph -> per-CV strategy head (4 logits, from the ego node's embedding) and
  a corridor-target head (global mean pool -> one logit per lane). It decides every
  ``planner_interval`` env steps; in between the env holds its choice (``envs.actions``).
  Our reading of the corridor head (the paper only says it "validates the learned
  preference"): its sampled lane is part of the plan and conditions the controller
  together with the strategy, so that the head is trained by the policy gradient.
* **controller**: a 2-layer graph encoder (32 d / 2 heads, 64 d / 2 heads) on the ego's
  local subgraph (vehicles within 30 m) -> ego embedding ‖ 32-d plan embedding -> MLP ->
  mean [4 tanh(.), tanh(.)] of a Gaussian over [acceleration, lane command] (and a third
  tanh(.) for the lateral offset in the lateral action modes, `envs.actions`).
* **critic** (centralized, CTDE): a 3-layer encoder (128 d, 4 heads) on the global graph ->
  mean ‖ max pool -> MLP [256, 256, 128] -> V. It is *agent-aware* (the MAPPO paper's
  agent-specific global state): the pooled graph is joined by the encoder's embedding
  of the slot's ego node, its 19-d local observation and, in the hierarchical variants,
  its held plan (one-hot) and the decision-phase flag, so the slots of one step, whose
  returns differ, get their own values. ``agent_aware_critic=False`` is the critic of
  models saved before (pooled graph only); such models are recognised on load.
  The value of an **inactive slot** (no CV, or its CV has left) is exactly 0: after its
  exit the slot is paid nothing until the episode ends, so GAE bootstraps 0 there and
  the exit step ends the slot's return (per-slot episode ends, for every algorithm that
  reads these values: MAPPO, TRPO).

Variants (``variant=``): ``hier-gat`` (the method), ``flat-gat`` (GNN-Flat: the
planner-sized global encoder outputs the continuous action directly, no plan), ``gcn``
(uniform neighbour weights instead of attention), ``no-edge`` (no edge features),
``mlp`` (w/o graph: MLPs on the 19-d local observation for planner and controller, an
MLP on the flattened global state for the critic).

The planner and the critic run once per *distinct* global graph in a batch (all agent
slots of one env step share it, see ``policies.dedup``), and padded vehicle rows beyond
the largest real graph of the batch are cropped before the dense layers.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_corridor.envs.actions import STRATEGIES, action_type
from sb3_corridor.envs.observation import (
    LOCAL_FEATURES,
    NODE_FEATURES,
    RAW_FEATURES,
    ObservationLayout,
)
from sb3_corridor.graph.builder import DenseGraph, GraphConfig, build_graph, within_radius
from sb3_corridor.nn import GraphEncoder
from sb3_corridor.nn.mlp import mlp
from sb3_corridor.nn.value_norm import ValueNormalizer
from sb3_corridor.policies.dedup import unique_rows
from sb3_corridor.policies.distributions import (
    IMPOSSIBLE,
    HybridDistribution,
    JointPlanDistribution,
)

VARIANTS: dict[str, dict[str, Any]] = {
    "hier-gat": {"encoder": "gat", "hierarchical": True, "edge_features": True},
    "flat-gat": {"encoder": "gat", "hierarchical": False, "edge_features": True},
    "gcn": {"encoder": "gcn", "hierarchical": True, "edge_features": False},
    "no-edge": {"encoder": "gat", "hierarchical": True, "edge_features": False},
    "mlp": {"encoder": "mlp", "hierarchical": True, "edge_features": False},
}
ACTION_OUTPUT_GAIN = 0.01  # SB3 ActorCriticPolicy: orthogonal gain of the action net


def layout_from_space(space: gymnasium.spaces.Space) -> ObservationLayout:
    """Recover the observation layout (``max_vehicles``) from the flat Box's size."""
    return ObservationLayout.from_size(int(np.prod(space.shape)))


def _masked_mean(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    w = mask.to(h.dtype)[..., None]
    return (h * w).sum(1) / w.sum(1).clamp_min(1.0)


def _masked_max(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    out = h.masked_fill(~mask[..., None], float("-inf")).amax(1)
    return torch.where(torch.isfinite(out), out, torch.zeros_like(out))


def _keep_lr_scales(optimizer: torch.optim.Optimizer, *_: Any) -> None:
    """Optimizer step pre-hook: every group's lr = the actor group's lr x its ``lr_scale``.

    The actor group's scale is 1, so its lr is the schedule's under both conventions:
    MAPPO's updater (which already scales) and SB3's ``update_learning_rate`` (which sets
    one lr everywhere, e.g. in ``PPO.learn`` after ``PPO.load``); the critic keeps its
    ``critic_lr_scale`` in both.
    """
    groups = optimizer.param_groups
    base = groups[0]["lr"] / groups[0].get("lr_scale", 1.0)
    for group in groups:
        group["lr"] = base * group.get("lr_scale", 1.0)


class CorridorPolicy(ActorCriticPolicy):
    """SB3 actor-critic policy for ``CorridorParallelEnv`` observations.

    :param variant: ``hier-gat``, ``flat-gat``, ``gcn``, ``no-edge`` or ``mlp`` (see module)
    :param planner_dims: planner (and flat) encoder layer sizes
    :param planner_heads: planner attention heads
    :param controller_dims: controller encoder layer sizes
    :param controller_heads: controller attention heads
    :param critic_dims: critic encoder layer sizes
    :param critic_heads: critic attention heads
    :param critic_mlp: critic head sizes after mean ‖ max pooling
    :param plan_embedding: size of the strategy (+ corridor) embedding
    :param control_hidden: hidden sizes of the controller's control head
    :param mlp_dims: encoder sizes of the ``mlp`` variant
    :param graph_config: graph construction constants
    :param deduplicate: run planner and critic once per distinct global graph
    :param critic_lr_scale: critic learning rate / actor learning rate (optimizer param
        group ``lr_scale``; MAPPO uses 1e-3 / 3e-4)
    :param action_output_gain: orthogonal-init gain of the strategy, corridor and control
        output layers (SB3's 0.01: every seed starts from a neutral policy); ``None`` keeps
        PyTorch's default init
    :param agent_aware_critic: join the ego's embedding, local observation and held plan
        to the critic's pooled graph (``False``: the pooled graph alone, as models saved
        before this option; those are detected by :meth:`load_state_dict`)
    :param action_mode: the env action mode when the action space does not tell it (the
        residual modes share the lateral modes' spaces, ``envs.actions``); ``None``: the
        one the space implies
    """

    default_variant = "hier-gat"

    def __init__(
        self,
        observation_space: gymnasium.spaces.Space,
        action_space: gymnasium.spaces.Box,
        lr_schedule,
        variant: str | None = None,
        planner_dims: tuple[int, ...] = (64, 128, 128),
        planner_heads: int = 4,
        controller_dims: tuple[int, ...] = (32, 64),
        controller_heads: int = 2,
        critic_dims: tuple[int, ...] = (128, 128, 128),
        critic_heads: int = 4,
        critic_mlp: tuple[int, ...] = (256, 256, 128),
        plan_embedding: int = 32,
        control_hidden: tuple[int, ...] = (64,),
        mlp_dims: tuple[int, ...] = (64, 128),
        graph_config: GraphConfig | None = None,
        deduplicate: bool = True,
        critic_lr_scale: float = 1.0,
        action_output_gain: float | None = ACTION_OUTPUT_GAIN,
        agent_aware_critic: bool = True,
        action_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        variant = variant or self.default_variant
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
        self.variant = variant
        self.encoder_kind = VARIANTS[variant]["encoder"]
        self.hierarchical = VARIANTS[variant]["hierarchical"]
        self.edge_features = VARIANTS[variant]["edge_features"]
        self.arch = {
            "planner_dims": tuple(planner_dims),
            "planner_heads": planner_heads,
            "controller_dims": tuple(controller_dims),
            "controller_heads": controller_heads,
            "critic_dims": tuple(critic_dims),
            "critic_heads": critic_heads,
            "critic_mlp": tuple(critic_mlp),
            "plan_embedding": plan_embedding,
            "control_hidden": tuple(control_hidden),
            "mlp_dims": tuple(mlp_dims),
        }
        self.graph_config = graph_config or GraphConfig()
        self.deduplicate = deduplicate
        if not critic_lr_scale > 0:
            raise ValueError(f"critic_lr_scale must be > 0, got {critic_lr_scale!r}")
        self.critic_lr_scale = float(critic_lr_scale)
        if action_output_gain is not None and not action_output_gain > 0:
            raise ValueError(f"action_output_gain must be > 0 or None, got {action_output_gain!r}")
        self.action_output_gain = action_output_gain
        self.agent_aware_critic = bool(agent_aware_critic)
        self.layout = layout_from_space(observation_space)
        plan = 2 if self.hierarchical else 0
        # [accel, lane] or, with the lateral action modes, [accel, lane, lateral offset]
        self.control_dim = int(action_space.shape[0]) - plan if action_space.shape else 0
        if len(action_space.shape) != 1 or self.control_dim not in (2, 3):
            modes = "hierarchical or hierarchical-lateral" if plan else "control or lateral"
            raise ValueError(
                f"policy variant {variant!r} needs the env's action_mode {modes} "
                f"(a {plan + 2}- or {plan + 3}-d action Box), got an action space of shape "
                f"{action_space.shape}"
            )
        self.n_lanes = round(float(action_space.high[1])) + 1 if self.hierarchical else 0
        if action_mode is not None:
            own = action_type(action_mode)
            if own.space(max(self.n_lanes, 2)).shape != action_space.shape:
                raise ValueError(
                    f"action_mode {action_mode!r} does not match an action space of shape "
                    f"{action_space.shape}"
                )
        self.action_mode = action_mode
        kwargs.setdefault("ortho_init", False)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    # ------------------------------------------------------------------ building
    def _encoder(self, dims: tuple[int, ...], heads: int) -> GraphEncoder:
        return GraphEncoder(
            NODE_FEATURES,
            dims,
            heads=heads,
            edge_dim=4 if self.edge_features else None,
            attention=self.encoder_kind == "gat",
        )

    def _build(self, lr_schedule) -> None:
        a = self.arch
        graph = self.encoder_kind != "mlp"
        m = self.layout.max_vehicles
        if graph:
            self.planner_encoder = self._encoder(a["planner_dims"], a["planner_heads"])
            self.critic_encoder = self._encoder(a["critic_dims"], a["critic_heads"])
            plan_out = self.planner_encoder.out_dim
        else:
            self.planner_encoder = mlp((LOCAL_FEATURES, *a["mlp_dims"]))
            self.critic_encoder = mlp((m * (NODE_FEATURES + 1), *a["mlp_dims"]))
            plan_out = a["mlp_dims"][-1]
        self.value_head = mlp((self._critic_in(), *a["critic_mlp"], 1), last_act=False)
        if self.hierarchical:
            self.strategy_head = nn.Linear(plan_out, len(STRATEGIES))
            self.corridor_head = nn.Linear(plan_out, self.n_lanes)
            self.plan_embed = nn.Linear(len(STRATEGIES) + self.n_lanes, a["plan_embedding"])
            if graph:
                self.controller_encoder = self._encoder(a["controller_dims"], a["controller_heads"])
                ctrl_out = self.controller_encoder.out_dim
            else:
                self.controller_encoder = mlp((LOCAL_FEATURES, *a["controller_dims"]))
                ctrl_out = a["controller_dims"][-1]
            head_in = ctrl_out + a["plan_embedding"]
        else:
            head_in = plan_out
        c = self.control_dim
        self.control_head = mlp((head_in, *a["control_hidden"], c), last_act=False)
        self._init_action_outputs()
        self.log_std = nn.Parameter(torch.full((c,), float(self.log_std_init)))
        self.register_buffer("control_scale", torch.tensor([4.0, 1.0, 1.0][:c]))
        self.value_norm = ValueNormalizer()  # identity until an algorithm updates it
        self._make_optimizer(lr_schedule(1))

    def _make_optimizer(self, lr: float) -> None:
        """Two param groups, actor then critic, each with its ``lr_scale`` (the critic's is
        ``critic_lr_scale``); MAPPO clips and schedules them separately."""
        critic = {id(p) for m in (self.critic_encoder, self.value_head) for p in m.parameters()}
        groups = [
            {"params": [p for p in self.parameters() if id(p) not in critic], "lr_scale": 1.0},
            {"params": [p for p in self.parameters() if id(p) in critic],
             "lr_scale": self.critic_lr_scale},
        ]  # fmt: skip
        self.optimizer = self.optimizer_class(groups, lr=lr, **self.optimizer_kwargs)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group["lr_scale"]
        # SB3's own schedule (PPO.train / TRPO after PPO.load) sets one lr on every group
        self.optimizer.register_step_pre_hook(_keep_lr_scales)

    def _critic_in(self, agent_aware: bool | None = None) -> int:
        """Input size of the value head (pooled graph [+ the slot's own features])."""
        aware = self.agent_aware_critic if agent_aware is None else agent_aware
        if self.encoder_kind == "mlp":
            size = self.arch["mlp_dims"][-1]
        else:
            out = self.critic_encoder.out_dim
            size = 2 * out + (out if aware else 0)  # mean ‖ max [‖ ego node]
        if aware:
            size += LOCAL_FEATURES
            if self.hierarchical:
                size += len(STRATEGIES) + self.n_lanes + 1  # held plan one-hot, decision
        return size

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """PyTorch's, recognising models saved with the pooled-graph-only critic.

        Models saved before ``agent_aware_critic`` existed have a value head whose input is
        the pooled graph alone; their critic is rebuilt that way (and the optimizer with
        it, before SB3 loads the optimizer state) so that they load and act as before.
        """
        w = state_dict.get("value_head.0.weight")
        legacy = self._critic_in(agent_aware=False)
        if self.agent_aware_critic and w is not None and w.shape[1] == legacy:
            self.agent_aware_critic = False
            a = self.arch
            device = self.value_head[0].weight.device
            self.value_head = mlp((legacy, *a["critic_mlp"], 1), last_act=False).to(device)
            lr = self.optimizer.param_groups[0]["lr"] / self.optimizer.param_groups[0]["lr_scale"]
            self._make_optimizer(lr)
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def _init_action_outputs(self) -> None:
        """Start every seed from the same neutral policy: near-zero control mean,
        near-uniform strategy / corridor choice.

        With PyTorch's default init the control mean ``4 tanh(.)`` of a fresh policy is a
        seed-dependent bias of up to ~1 m/s^2 shared by all CVs (and one strategy wins
        every argmax), so each seed starts from a different driving style and some never
        leave it. SB3's ``ActorCriticPolicy`` (``ortho_init``) and the MAPPO reference
        avoid this with an orthogonal init of gain 0.01 on the action outputs; we apply
        that to our output layers only (``ortho_init`` itself would re-initialise the
        graph encoders, which SB3's ``mlp_extractor`` convention does not cover).
        """
        if self.action_output_gain is None:
            return  # PyTorch's default init (models trained before this option)
        outputs = [self.control_head[-1]]
        if self.hierarchical:
            outputs += [self.strategy_head, self.corridor_head]
        for layer in outputs:
            nn.init.orthogonal_(layer.weight, gain=self.action_output_gain)
            nn.init.zeros_(layer.bias)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            variant=self.variant,
            graph_config=self.graph_config,
            deduplicate=self.deduplicate,
            critic_lr_scale=self.critic_lr_scale,
            action_output_gain=self.action_output_gain,
            agent_aware_critic=self.agent_aware_critic,
            action_mode=self.action_mode,
            **self.arch,
        )
        return data

    # ------------------------------------------------------------------ graphs
    def _global_graphs(self, obs: torch.Tensor) -> tuple[DenseGraph, torch.Tensor, torch.Tensor]:
        """Distinct global graphs of the batch, each agent's graph index, and raw (U, M, 5)."""
        lay = self.layout
        shared = obs[:, lay.shared]
        if self.deduplicate:
            shared, inverse = unique_rows(shared)
        else:
            inverse = torch.arange(obs.shape[0], device=obs.device)
        m = lay.max_vehicles
        n_nodes, n_raw = m * NODE_FEATURES, m * RAW_FEATURES
        nodes = shared[:, :n_nodes].reshape(-1, m, NODE_FEATURES)
        raw = shared[:, n_nodes : n_nodes + n_raw].reshape(-1, m, RAW_FEATURES)
        mask = shared[:, n_nodes + n_raw :] > 0.5
        # rows are filled from 0 upward: crop padding beyond the largest real graph
        real = mask.any(0).nonzero()
        keep = int(real.max()) + 1 if real.numel() else 1
        nodes, raw, mask = nodes[:, :keep], raw[:, :keep], mask[:, :keep]
        return build_graph(nodes, raw, mask, self.graph_config), inverse, raw

    @staticmethod
    def _encode(encoder: GraphEncoder, g: DenseGraph) -> torch.Tensor:
        return encoder.forward_dense(g.x, g.union, g.edge_attr, g.mask)

    # ------------------------------------------------------------------ heads
    def _values(self, obs: torch.Tensor, graphs=None) -> torch.Tensor:
        """V per row (denormalised); exactly 0 for inactive slots (see module)."""
        lay = self.layout
        if self.encoder_kind == "mlp":
            m = lay.max_vehicles
            state = torch.cat([obs[:, lay.nodes], obs[:, lay.mask]], dim=1)
            if self.deduplicate:
                state, inverse = unique_rows(state)
            else:
                inverse = torch.arange(obs.shape[0], device=obs.device)
            feats = [self.critic_encoder(state.reshape(-1, m * (NODE_FEATURES + 1)))[inverse]]
        else:
            g, inverse, _ = graphs if graphs is not None else self._global_graphs(obs)
            h = self._encode(self.critic_encoder, g)
            pooled = torch.cat([_masked_mean(h, g.mask), _masked_max(h, g.mask)], dim=-1)
            feats = [pooled[inverse]]
            if self.agent_aware_critic:
                ego = obs[:, lay.ego_index][:, 0].round().long().clamp(0, h.shape[1] - 1)
                feats.append(h[inverse, ego])
        if self.agent_aware_critic:
            feats.append(obs[:, lay.local])
            if self.hierarchical:
                held = torch.cat([obs[:, lay.strategy], obs[:, lay.corridor]], 1).round().long()
                feats += [self._plan_onehot(held).to(obs.dtype), obs[:, lay.decision]]
        v = self.value_norm.denormalize(self.value_head(torch.cat(feats, dim=1)))
        return v * (obs[:, lay.active] > 0.5).to(v.dtype)

    def _actor(self, obs: torch.Tensor, graphs=None):
        """Build the distribution; returns (dist, controller_fn(plan) -> mean)."""
        lay = self.layout
        ego = obs[:, lay.ego_index][:, 0].round().long()
        if self.encoder_kind == "mlp":
            local = obs[:, lay.local]
            emb = self.planner_encoder(local)
            corridor_in = emb
            z = self.controller_encoder(local) if self.hierarchical else None
        else:
            g, inverse, raw = graphs if graphs is not None else self._global_graphs(obs)
            h = self._encode(self.planner_encoder, g)  # (U, M', D)
            ego = ego.clamp(max=h.shape[1] - 1)
            emb = h[inverse, ego]
            corridor_in = _masked_mean(h, g.mask)[inverse]
            z = None
            if self.hierarchical:
                z = self._local_embedding(g, raw, inverse, ego)
        if not self.hierarchical:
            dist = HybridDistribution()
            mean = torch.tanh(self.control_head(emb)) * self.control_scale
            return dist.set_control(mean, self.log_std), None
        dist = HybridDistribution(
            self.strategy_head(emb),
            self.corridor_head(corridor_in),
            obs[:, lay.decision][:, 0] > 0.5,
            torch.cat([obs[:, lay.strategy], obs[:, lay.corridor]], dim=1),
        )

        def controller(plan: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
            """Control mean of each row's ``plan`` (rows of the batch: ``rows``, else all)."""
            onehot = self._plan_onehot(plan).to(z.dtype)
            f = torch.cat([z if rows is None else z[rows], self.plan_embed(onehot)], dim=1)
            return torch.tanh(self.control_head(f)) * self.control_scale

        return dist, controller

    def _plan_onehot(self, plan: torch.Tensor) -> torch.Tensor:
        """One-hot strategy ‖ one-hot corridor lane of integer plans (B, 2)."""
        top = len(STRATEGIES)
        return torch.cat(
            [
                nn.functional.one_hot(plan[:, 0].clamp(0, top - 1), top),
                nn.functional.one_hot(plan[:, 1].clamp(0, self.n_lanes - 1), self.n_lanes),
            ],
            dim=1,
        )

    def _local_embedding(
        self, g: DenseGraph, raw: torch.Tensor, inverse: torch.Tensor, ego: torch.Tensor
    ) -> torch.Tensor:
        """Controller embedding of each agent's ego node on its 30 m local subgraph."""
        idx = torch.arange(ego.shape[0], device=ego.device)
        # "within r_local" once per distinct graph, then one row per agent
        near = within_radius(raw, g.mask, self.graph_config.local_radius)  # (U, M, M)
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
        h = self.controller_encoder.forward_dense(x, adj, edge, kept)
        ego_pos = (order == ego[:, None]).to(torch.int8).argmax(1)
        return h[idx, ego_pos]

    # ------------------------------------------------------------------ SB3 API
    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        graphs = None if self.encoder_kind == "mlp" else self._global_graphs(obs)
        actions, log_prob = self._act(obs, deterministic, graphs)
        return actions, self._values(obs, graphs), log_prob

    def _act(self, obs: torch.Tensor, deterministic: bool, graphs=None, log_prob: bool = True):
        dist, controller = self._actor(obs, graphs)
        if controller is None:
            actions = dist.control(deterministic)
        else:
            plan = dist.plan(deterministic)
            dist.set_control(controller(plan), self.log_std)
            actions = torch.cat([plan.to(obs.dtype), dist.control(deterministic)], dim=1)
        return actions, (dist.log_prob(actions) if log_prob else None)

    def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor):
        graphs = None if self.encoder_kind == "mlp" else self._global_graphs(obs)
        dist, controller = self._actor(obs, graphs)
        if controller is not None:
            dist.set_control(controller(dist.plan_from_actions(actions)), self.log_std)
        return self._values(obs, graphs), dist.log_prob(actions), dist.entropy()

    def predict_values(self, obs: torch.Tensor) -> torch.Tensor:
        return self._values(obs)

    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return self._act(observation, deterministic, log_prob=False)[0]

    def get_distribution(self, obs: torch.Tensor) -> JointPlanDistribution:
        """The action distribution from observations alone (sb3-contrib's TRPO needs it).

        The controller is evaluated for every plan (strategy x corridor lane), so
        log-probabilities, entropy and the old / new KL are exact
        (:class:`~sb3_corridor.policies.distributions.JointPlanDistribution`). Sampling
        goes through ``forward`` / ``predict``, which run the controller once.
        """
        dist, controller = self._actor(obs)
        batch = obs.shape[0]
        if controller is None:
            mean = dist.gaussian.mean[:, None]
            return JointPlanDistribution(mean.new_zeros(batch, 1), mean, self.log_std)
        n_s, n_l = len(STRATEGIES), self.n_lanes
        s_idx = torch.arange(n_s, device=obs.device).repeat_interleave(n_l)
        c_idx = torch.arange(n_l, device=obs.device).repeat(n_s)
        plans = torch.stack([s_idx, c_idx], 1).repeat(batch, 1)
        rows = torch.arange(batch, device=obs.device).repeat_interleave(n_s * n_l)
        means = controller(plans, rows).view(batch, n_s * n_l, self.control_dim)
        logp = (
            dist.strategy.logits.log_softmax(-1)[:, s_idx]
            + dist.corridor.logits.log_softmax(-1)[:, c_idx]
        )
        held = dist.held[:, 0].clamp(0, n_s - 1) * n_l + dist.held[:, 1].clamp(0, n_l - 1)
        held_logp = torch.full_like(logp, IMPOSSIBLE).scatter(1, held[:, None], 0.0)
        plan_logp = torch.where(dist.decision[:, None], logp, held_logp)
        return JointPlanDistribution(plan_logp, means, self.log_std, n_l, held, dist.decision)

    # ------------------------------------------------------------------ inspection
    def parameter_counts(self) -> dict[str, int]:
        """Trainable parameters per component (planner / controller / critic / total)."""

        def count(*mods: nn.Module | None) -> int:
            return sum(p.numel() for m in mods if m is not None for p in m.parameters())

        actor_extra = [
            getattr(self, n, None)
            for n in ("strategy_head", "corridor_head", "plan_embed", "control_head")
        ]
        out = {
            "planner": count(self.planner_encoder),
            "controller": count(getattr(self, "controller_encoder", None)),
            "heads": count(*actor_extra) + self.log_std.numel(),
            "critic": count(self.critic_encoder, self.value_head),
        }
        out["actor"] = out["planner"] + out["controller"] + out["heads"]
        out["total"] = out["actor"] + out["critic"]
        return out


class HierGATPolicy(CorridorPolicy):
    """The paper's hierarchical GAT planner + controller with a centralized GAT critic."""

    default_variant = "hier-gat"


class FlatGATPolicy(CorridorPolicy):
    """GNN-Flat: the global GAT encoder outputs continuous actions directly."""

    default_variant = "flat-gat"


class GCNPolicy(CorridorPolicy):
    """Hierarchical policy with uniform neighbour weights (no attention)."""

    default_variant = "gcn"


class NoEdgePolicy(CorridorPolicy):
    """Hierarchical GAT policy without edge features."""

    default_variant = "no-edge"


class MLPPolicy(CorridorPolicy):
    """Hierarchical policy without graphs: MLPs on the 19-d local observation."""

    default_variant = "mlp"


POLICY_ALIASES: dict[str, type[CorridorPolicy]] = {
    "hier-gat": HierGATPolicy,
    "flat-gat": FlatGATPolicy,
    "gcn": GCNPolicy,
    "no-edge": NoEdgePolicy,
    "mlp": MLPPolicy,
}


def action_mode_for(policy: str | type[CorridorPolicy]) -> str:
    """The env ``action_mode`` a policy (short name or class) needs."""
    cls = POLICY_ALIASES[policy] if isinstance(policy, str) else policy
    return "hierarchical" if VARIANTS[cls.default_variant]["hierarchical"] else "control"
