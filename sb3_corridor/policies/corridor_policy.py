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
  reads these values: MAPPO, TRPO). With the env's ``exited_slots: team`` an exited
  CV's slot is paid the team reward to the episode's end and its observation keeps the
  global state (``ego_index`` -1): the critic values it like an active slot
  (:meth:`CorridorPolicy.valued`), the actor never sees it.

Variants (``variant=``): ``hier-gat`` (the method), ``flat-gat`` (GNN-Flat: the
planner-sized global encoder outputs the continuous action directly, no plan), ``gcn``
(uniform neighbour weights instead of attention), ``no-edge`` (no edge features),
``mlp`` (w/o graph: MLPs on the 19-d local observation for planner and controller, an
MLP on the flattened global state for the critic).

The three parts are modules of their own (``policies.components``: ``policy.planner``,
``policy.controller``, ``policy.critic``), each built once as a graph or an MLP variant;
models saved before that split load through :func:`remap_state_dict`.

The planner and the critic run once per *distinct* global graph in a batch (all agent
slots of one env step share it, see ``policies.dedup``), and padded vehicle rows beyond
the largest real graph of the batch are cropped before the dense layers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn
from torch.distributions import Categorical

from sb3_corridor.envs.actions import (
    AGGRESSIVE_YIELD,
    NORMAL_YIELD,
    STRATEGIES,
    action_mode_of_space,
    action_type,
)
from sb3_corridor.envs.maneuvers import LANE  # the ego's lane / lanes, local observation
from sb3_corridor.envs.observation import COMMITTED_DECISION, EXITED_EGO, ObservationLayout
from sb3_corridor.graph.builder import GraphConfig
from sb3_corridor.nn.value_norm import ValueNormalizer
from sb3_corridor.policies.components import (
    GlobalGraphs,
    build_components,
    global_graphs,
    plan_onehot,
    take_rows,
)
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
CORRIDOR_CREDIT = ("all", "effect")  # CorridorPolicy's corridor_credit
CORRIDOR_UPDATES = ("joint", "option")  # CorridorPolicy's corridor_update
STRATEGY_NOISE = ("independent", "episode")  # CorridorPolicy's strategy_noise
YIELDS = (AGGRESSIVE_YIELD, NORMAL_YIELD)  # the strategies under which the corridor acts
ACTION_OUTPUT_GAIN = 0.01  # SB3 ActorCriticPolicy: orthogonal gain of the action net


def layout_from_space(
    space: gymnasium.spaces.Space, layout: dict[str, Any] | None = None
) -> ObservationLayout:
    """The observation layout of the flat Box: ``layout`` (``ObservationLayout.to_dict``,
    checked against the Box's size) where given, else read from the size alone, which
    holds for every layout but the ones ``ObservationLayout.size_is_ambiguous`` names."""
    return ObservationLayout.read(int(np.prod(space.shape)), layout)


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


def _keep_fused(optimizer: torch.optim.Optimizer, state_dict: dict[str, Any]) -> dict[str, Any]:
    """Optimizer load pre-hook: a saved state of the loop Adam loads as the fused one."""
    for group in state_dict["param_groups"]:
        group["fused"], group["foreach"] = True, None
    return state_dict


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
    :param local_context: join the slot's 19-d local observation (the EMV's distance,
        speed difference and lane relative to the ego, from its V2X view) to the inputs
        of the strategy head and of the control head. The graph controller sees only
        vehicles within 30 m and the planner's strategy head only the ego node's
        embedding, so neither is told where an EMV farther away is (``False``: as models
        saved before this option)
    :param corridor_context: the corridor head also reads the scenario variant's fields
        (the closed lane, the EMV's turn...). Without it the corridor head sees only the
        global graph's mean pool, so the side of the corridor cannot follow the variant:
        trained on closures of lanes 0 and 2, hier-gat kept one side for both
        (``reports/findings.md``). ``False``: as models saved before this option; the
        ``congested`` variants' presets turn it on
    :param control_log_std: initial log standard deviation of each control dimension
        (overrides SB3's scalar ``log_std_init``); e.g. a small one on a refinement whose
        noise would undo the manoeuvre it refines
    :param observation_layout: the env's ``ObservationLayout.to_dict()`` (training sets
        it; a saved model keeps it). ``None``: read from the observation's size, which
        misreads a mixture's (``ObservationLayout.size_is_ambiguous``)
    :param shared_corridor: the CVs of one env step draw their corridor lane together
        (one uniform number per global state, ``HybridDistribution``): the corridor is
        one choice of the platoon, as the head that makes it (the global graph's pool)
        is. ``False`` (as models saved before it): each CV draws its own, so the CVs of
        a step almost never share a side while the head is undecided, and no draw shows
        what a whole corridor on one side returns: trained so, the mixture's corridor
        head stayed near uniform (``reports/findings.md``). Only sampling
        changes: log-probabilities and the deterministic choice are the same. The mlp
        planner's corridor logits are each CV's own (its local observation): there the
        draws are tied (one number), not equal
    :param corridor_credit: ``all`` (as models saved before it): the corridor lane's
        log-probability and entropy count on every decision row. ``effect`` (the
        ``maneuver`` mode only): only where the drawn lane changes what the CV does, i.e.
        the CV yields and its lane is not the rightmost (lane 0 yields right whatever the
        corridor; ``envs.actions.ManeuverSpec``). Trained with ``all``, the corridor head
        of ``--preset quick`` on ``congested`` stayed at P(lane 0) = 0.48-0.58 in three of
        four seeds, half its rows carrying a lane that acts on nothing, and evaluation's
        argmax flipped between the rescue lane and none from one checkpoint to the next
        (``reports/findings.md``). Only training changes: sampling and the argmax are the
        same
    :param corridor_update: ``joint`` (as models saved before it): the corridor lane's
        log-probability is one term of each CV row's joint log-probability, trained with
        that row's per-step advantage. ``option``: it is left out of the joint one and
        MAPPO trains it as an option (``algos.options``): each draw credited with the
        team's return to the episode's end against the ``option_value`` head (this
        policy's, on the corridor head's input), with a clip and an entropy coefficient
        of its own. Sampling and the argmax are the same
    :param strategy_noise: how training's rollouts draw the strategy. ``independent`` (as
        models saved before it): each CV at each decision on its own. ``episode``: every
        CV of one env copy draws with one uniform number for the whole episode (inverse
        CDF; MAPPO holds the numbers, ``algos.exploration``), so the platoon explores
        *together and consistently*: with P(yield) 0.3, about 3 episodes in 10 have every
        CV yield at every decision. Independent draws never show a corridor: a lone CV's
        yield among accelerating ones changes nothing the EMV meets, so from a platoon
        that accelerates the per-row advantage says accelerate (seed 1 of the option grid
        at 200k agent-steps: accelerate +3.33 vs normal yield -0.08, 100-200 m ahead of
        the EMV) and from one that yields it says yield (the same run at 800k: -6.48 vs
        -5.09): two equilibria, and which one a seed starts in decided how long it failed
        (``reports/findings.md``). Each row's marginal is still its own categorical:
        log-probabilities, entropy, the argmax and evaluation's draws are unchanged
    :param corridor_lr_scale: the corridor head's learning rate / the actor's (a third
        optimizer param group, clipped with the actor's). 1 (default, as models saved
        before it): one actor group. The option's update (``corridor_update: option``)
        gets ~1 completed option per rollout, ~150 in a quick run: at the actor's
        learning rate the head's weight on the variant's fields (the closed lane as
        lane / lanes, 0 or 0.67) moves ~3e-4 per step, ~0.2 in a run, while the logits'
        gap between the cases' right sides is several units
    """

    default_variant = "hier-gat"
    #: ``forward`` returns value 0 for every row, skipping the critic; set by MAPPO while it
    #: collects a rollout, whose values it computes afterwards with :meth:`batched_values`
    defer_values: bool = False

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
        local_context: bool = False,
        control_log_std: tuple[float, ...] | None = None,
        corridor_context: bool = False,
        observation_layout: dict[str, Any] | None = None,
        shared_corridor: bool = False,
        corridor_credit: str = "all",
        corridor_update: str = "joint",
        strategy_noise: str = "independent",
        corridor_lr_scale: float = 1.0,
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
        if not corridor_lr_scale > 0:
            raise ValueError(f"corridor_lr_scale must be > 0, got {corridor_lr_scale!r}")
        self.corridor_lr_scale = float(corridor_lr_scale)
        if action_output_gain is not None and not action_output_gain > 0:
            raise ValueError(f"action_output_gain must be > 0 or None, got {action_output_gain!r}")
        self.action_output_gain = action_output_gain
        self.agent_aware_critic = bool(agent_aware_critic)
        self.layout = layout_from_space(observation_space, observation_layout)
        plan = 2 if self.hierarchical else 0
        # [accel, lane] or, with the lateral action modes, [accel, lane, lateral offset]
        self.control_dim = int(action_space.shape[0]) - plan if action_space.shape else 0
        if len(action_space.shape) != 1 or self.control_dim not in (2, 3):
            modes = (
                "hierarchical, hierarchical-lateral, hierarchical-residual or maneuver"
                if plan
                else "control, lateral or residual-lateral"
            )
            raise ValueError(
                f"policy variant {variant!r} needs the env's action_mode {modes} "
                f"(a {plan + 2}- or {plan + 3}-d action Box), got an action space of shape "
                f"{action_space.shape}"
            )
        self.n_lanes = round(float(action_space.high[1])) + 1 if self.hierarchical else 0
        if action_mode is not None:
            own = action_type(action_mode).space(max(self.n_lanes, 2))
            if own.shape != action_space.shape or not np.allclose(own.high, action_space.high):
                raise ValueError(
                    f"action_mode {action_mode!r} does not match the action space "
                    f"{action_space} (a model saved with other bounds for this mode?)"
                )
        self.action_mode = action_mode
        self.local_context = bool(local_context)
        self.corridor_context = bool(corridor_context)
        self.shared_corridor = bool(shared_corridor)
        if corridor_credit not in CORRIDOR_CREDIT:
            raise ValueError(
                f"corridor_credit must be one of {', '.join(CORRIDOR_CREDIT)}, got "
                f"{corridor_credit!r}"
            )
        mode = action_mode or action_mode_of_space(action_space)
        if corridor_credit == "effect" and mode != "maneuver":
            raise ValueError("corridor_credit: effect needs action_mode maneuver")
        self.corridor_credit = corridor_credit
        if corridor_update not in CORRIDOR_UPDATES:
            raise ValueError(
                f"corridor_update must be one of {', '.join(CORRIDOR_UPDATES)}, got "
                f"{corridor_update!r}"
            )
        if corridor_update == "option" and not self.hierarchical:
            raise ValueError(
                f"corridor_update: option needs a hierarchical variant, not {variant!r}"
            )
        self.corridor_update = corridor_update
        if strategy_noise not in STRATEGY_NOISE:
            raise ValueError(
                f"strategy_noise must be one of {', '.join(STRATEGY_NOISE)}, got {strategy_noise!r}"
            )
        if strategy_noise != "independent" and not self.hierarchical:
            raise ValueError(
                f"strategy_noise: {strategy_noise} needs a hierarchical variant, not {variant!r}"
            )
        self.strategy_noise = strategy_noise
        #: ``() -> (B,)`` uniform numbers of the rollout's vector entries, or ``None``
        #: (independent draws); set by MAPPO during its rollouts (``strategy_noise``)
        self.strategy_uniforms: Callable[[], torch.Tensor] | None = None
        #: a lane the planner's corridor is fixed to (evaluation's ``MODEL{corridor: K}``,
        #: ``saved.model_spec``), the controller refining for it; ``None``: the head's
        self.fixed_corridor: int | None = None
        if control_log_std is not None:
            control_log_std = tuple(float(v) for v in control_log_std)
            if len(control_log_std) != self.control_dim:
                raise ValueError(
                    f"control_log_std needs {self.control_dim} values (one per control "
                    f"dimension), got {control_log_std}"
                )
        self.control_log_std = control_log_std
        # half range of each command, from the space (residual corrections: twice the range)
        low, high = action_space.low[plan:], action_space.high[plan:]
        self._control_scale = tuple(float(v) for v in (high - low) / 2)
        kwargs.setdefault("ortho_init", False)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    # ------------------------------------------------------------------ building
    def _build(self, lr_schedule) -> None:
        """Planner, Controller and Critic, of the variant's kind (``policies.components``)."""
        parts = build_components(
            self.encoder_kind,
            self.arch,
            self.layout,
            n_lanes=self.n_lanes,
            control_scale=self._control_scale,
            edge_features=self.edge_features,
            agent_aware=self.agent_aware_critic,
            graph_config=self.graph_config,
            deduplicate=self.deduplicate,
            local_context=self.local_context,
            corridor_context=self.corridor_context,
        )
        self.planner, self.critic, self.controller = parts.planner, parts.critic, parts.controller
        self.uses_graphs = self.encoder_kind != "mlp"
        if self.corridor_update == "option":
            # the option's baseline: the team return of a corridor draw, from what the
            # corridor head reads (detached: it does not shape the planner's embedding)
            width = self.planner.corridor_head.in_features
            self.option_value = nn.Sequential(nn.Linear(width, 64), nn.Tanh(), nn.Linear(64, 1))
        self._init_action_outputs()
        if self.control_log_std is not None:
            self.log_std = nn.Parameter(torch.tensor(self.control_log_std, dtype=torch.float32))
        else:
            self.log_std = nn.Parameter(torch.full((self.control_dim,), float(self.log_std_init)))
        self.value_norm = ValueNormalizer()  # identity until an algorithm updates it
        self._make_optimizer(lr_schedule(1))

    @property
    def control_scale(self) -> torch.Tensor:
        """Half range of each command (the controller's tanh outputs times this)."""
        return self.controller.scale

    def _make_optimizer(self, lr: float) -> None:
        """Param groups actor, critic (and the corridor head's), each with its
        ``lr_scale`` (the critic's is ``critic_lr_scale``, with the ``option_value`` head
        if any; the corridor head's ``corridor_lr_scale``, a group of its own only when it
        is not 1); MAPPO clips the critic apart and schedules each."""
        critic = {id(p) for p in self.critic.parameters()}
        if hasattr(self, "option_value"):
            critic |= {id(p) for p in self.option_value.parameters()}
        head = set()
        if self.hierarchical and self.corridor_lr_scale != 1.0:
            head = {id(p) for p in self.planner.corridor_head.parameters()}
        groups = [
            {"params": [p for p in self.parameters() if id(p) not in critic | head],
             "lr_scale": 1.0},
            {"params": [p for p in self.parameters() if id(p) in critic],
             "lr_scale": self.critic_lr_scale},
        ]  # fmt: skip
        if head:
            params = [p for p in self.parameters() if id(p) in head]
            groups.append({"params": params, "lr_scale": self.corridor_lr_scale})
        kwargs = dict(self.optimizer_kwargs)
        fused = self.optimizer_class is torch.optim.Adam and not {"fused", "foreach"} & set(kwargs)
        if fused:
            kwargs["fused"] = True  # one kernel per step: ~3.5x faster than the loop on CPU
        self.optimizer = self.optimizer_class(groups, lr=lr, **kwargs)
        if fused:  # torch restores a saved group's settings: keep it fused (older saves)
            self.optimizer.register_load_state_dict_pre_hook(_keep_fused)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group["lr_scale"]
        # SB3's own schedule (PPO.train / TRPO after PPO.load) sets one lr on every group
        self.optimizer.register_step_pre_hook(_keep_lr_scales)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """PyTorch's, reading models saved before the Planner / Controller / Critic split
        (their keys are renamed, :func:`remap_state_dict`) and models saved with the
        pooled-graph-only critic.

        Models saved before ``agent_aware_critic`` existed have a value head whose input is
        the pooled graph alone; their critic is rebuilt that way (and the optimizer with
        it, before SB3 loads the optimizer state) so that they load and act as before.
        """
        state_dict = remap_state_dict(state_dict)
        w = state_dict.get("critic.head.0.weight")
        legacy = self.critic.input_dim(
            self.critic.out_dim, False, self.critic.n_lanes, self.critic.variant
        )
        if self.agent_aware_critic and w is not None and w.shape[1] == legacy:
            self.agent_aware_critic = False
            self.critic.rebuild_head(agent_aware=False)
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
        outputs = [self.controller.head[-1]]
        if self.hierarchical:
            outputs += [self.planner.strategy_head, self.planner.corridor_head]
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
            corridor_lr_scale=self.corridor_lr_scale,
            action_output_gain=self.action_output_gain,
            agent_aware_critic=self.agent_aware_critic,
            action_mode=self.action_mode,
            local_context=self.local_context,
            control_log_std=self.control_log_std,
            corridor_context=self.corridor_context,
            observation_layout=self.layout.to_dict(),
            shared_corridor=self.shared_corridor,
            corridor_credit=self.corridor_credit,
            corridor_update=self.corridor_update,
            strategy_noise=self.strategy_noise,
            **self.arch,
        )
        return data

    # ------------------------------------------------------------------ parts
    def _global_graphs(self, obs: torch.Tensor) -> GlobalGraphs | None:
        """The batch's distinct global graphs (``None`` when no part reads graphs)."""
        if not self.uses_graphs:
            return None
        return global_graphs(obs, self.layout, self.graph_config, self.deduplicate)

    def valued(self, obs: torch.Tensor) -> torch.Tensor:
        """Rows the critic values (B,): active slots and, with the env's ``exited_slots:
        team``, the slots of CVs that have left (``ego_index`` -1); every other row's
        value is exactly 0 (see module)."""
        lay = self.layout  # the marker is exact: an empty slot's content never counts
        return (obs[:, lay.active][:, 0] > 0.5) | (obs[:, lay.ego_index][:, 0] == EXITED_EGO)

    def _values(self, obs: torch.Tensor, graphs: GlobalGraphs | None = None) -> torch.Tensor:
        """V per row (denormalised); exactly 0 for rows not :meth:`valued` (see module)."""
        if graphs is None:
            graphs = self._global_graphs(obs)
        v = self.value_norm.denormalize(self.critic(obs, self.layout, graphs))
        return v * self.valued(obs)[:, None].to(v.dtype)

    def _extra_context(self, obs: torch.Tensor) -> torch.Tensor | None:
        """What the strategy and control heads read beside their encoders' embeddings:
        the local observation (``local_context``: where the EMV is, beyond the
        controller's 30 m subgraph) and the scenario variant's fields (the incident, the
        second EMV, the junction's turn and signal); ``None`` when neither."""
        lay = self.layout
        parts = [obs[:, lay.local]] if self.local_context else []
        if lay.variant_size:
            parts.append(obs[:, lay.variant])
        return torch.cat(parts, dim=1) if parts else None

    def _corridor_groups(self, obs: torch.Tensor, graphs: GlobalGraphs | None) -> torch.Tensor:
        """(B,) index of each row's env step (its global state): the rows that draw one
        corridor together (``shared_corridor``)."""
        if graphs is not None and self.deduplicate:
            return graphs.inverse
        return unique_rows(obs[:, self.layout.shared])[1]

    def _plan(self, obs: torch.Tensor, emb: torch.Tensor, corridor_in: torch.Tensor):
        """The plan's distribution (no control yet) from the planner's embedding and the
        corridor head's input, and that input as the corridor head reads it."""
        if self.corridor_context and self.layout.variant_size:
            corridor_in = torch.cat([corridor_in, obs[:, self.layout.variant]], dim=1)
        return self._plan_dist(obs, *self.planner.plan_logits(emb, corridor_in)), corridor_in

    def _plan_dist(
        self, obs: torch.Tensor, strategy_logits: torch.Tensor, corridor_logits: torch.Tensor
    ) -> HybridDistribution:
        """The plan's distribution of these logits, with the masks the observation sets:
        decision steps, the lane held by ``corridor_commit``, where the corridor acts."""
        lay = self.layout
        acts = None
        if self.corridor_credit == "effect":  # the lanes the corridor's side acts on
            acts = obs[:, lay.local][:, LANE] * self.n_lanes > 0.5
        decision = obs[:, lay.decision][:, 0]
        return HybridDistribution(
            strategy_logits,
            corridor_logits,
            decision > 0.5,
            torch.cat([obs[:, lay.strategy], obs[:, lay.corridor]], dim=1),
            corridor_acts=acts,
            acting_strategies=YIELDS,
            # the env's corridor_commit: a decision with the lane held reads 0.75, not 1
            corridor_open=decision > 0.5 * (1.0 + COMMITTED_DECISION),
            corridor_separate=self.corridor_update == "option",
        )

    def _actor(self, obs: torch.Tensor, graphs: GlobalGraphs | None = None):
        """Build the distribution; returns (dist, controller_fn(plan) -> mean), the
        function ``None`` for a flat policy (its control mean is already set)."""
        lay = self.layout
        if graphs is None:
            graphs = self._global_graphs(obs)
        emb, corridor_in = self.planner.embed(obs, lay, graphs)
        extra = self._extra_context(obs)
        if not self.hierarchical:
            if extra is not None:
                emb = torch.cat([emb, extra], dim=1)
            dist = HybridDistribution()
            return dist.set_control(self.controller.mean(emb), self.log_std), None
        z = self.controller.context(obs, lay, graphs, emb)
        if extra is not None:
            z = torch.cat([z, extra], dim=1)
            emb = torch.cat([emb, extra], dim=1)
        dist, _ = self._plan(obs, emb, corridor_in)

        def controller(plan: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
            """Control mean of each row's ``plan`` (rows of the batch: ``rows``, else all)."""
            onehot = plan_onehot(plan, self.n_lanes)
            return self.controller.mean(z if rows is None else take_rows(z, rows), onehot)

        return dist, controller

    # ------------------------------------------------------------------ SB3 API
    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        """Actions, values and log-probabilities of a rollout batch.

        Only the active rows are evaluated: an inactive slot's observation is all zeros
        and the env ignores its action, so it gets the zero action, value 0 (as
        :meth:`predict_values` gives it) and log-probability 0 without running the
        planner, controller or critic (an exited slot under ``exited_slots: team`` gets
        the critic's value, nothing else). MAPPO masks such rows out of its losses (its
        value loss keeps the exited ones) and TRPO's buffer drops them; SB3's plain
        ``PPO.train`` knows no active slots (continue training a model with
        ``MAPPO.load``, see ``algos.mappo``).
        """
        active = obs[:, self.layout.active][:, 0] > 0.5
        uniforms = None
        if self.strategy_uniforms is not None and not deterministic:
            uniforms = self.strategy_uniforms().to(obs.device)
            if uniforms.shape[0] != obs.shape[0]:  # not the rollout's batch of entries
                uniforms = None
        if bool(active.all()):
            return self._forward_rows(obs, deterministic, uniforms)
        actions = obs.new_zeros((obs.shape[0], *self.action_space.shape))
        values, log_prob = obs.new_zeros((obs.shape[0], 1)), obs.new_zeros(obs.shape[0])
        if bool(active.any()):
            rows = active.nonzero()[:, 0]
            actions[rows], values[rows], log_prob[rows] = self._forward_rows(
                obs[rows], deterministic, None if uniforms is None else uniforms[rows]
            )
        exited = self.valued(obs) & ~active  # valued, never acted for (exited_slots: team)
        if bool(exited.any()) and not self.defer_values:
            rows = exited.nonzero()[:, 0]
            values[rows] = self._values(obs[rows])
        return actions, values, log_prob

    def _forward_rows(
        self, obs: torch.Tensor, deterministic: bool, uniforms: torch.Tensor | None = None
    ):
        graphs = self._global_graphs(obs)
        actions, log_prob = self._act(obs, deterministic, graphs, uniforms=uniforms)
        if self.defer_values:  # the rollout's values come later, in one batch
            return actions, obs.new_zeros((obs.shape[0], 1)), log_prob
        return actions, self._values(obs, graphs), log_prob

    def batched_values(self, obs: torch.Tensor, chunk: int = 8192) -> torch.Tensor:
        """V (B, 1) of many rows at once, e.g. a whole rollout (``obs`` on any device, each
        chunk of ``chunk`` rows moved to the policy's), :meth:`valued` rows only (any
        other row's value is 0); no gradient. Returned on ``obs``'s device."""
        out = obs.new_zeros((obs.shape[0], 1))
        rows = self.valued(obs).nonzero()[:, 0]
        with torch.no_grad():
            for start in range(0, rows.shape[0], chunk):
                part = rows[start : start + chunk]
                out[part] = self._values(obs[part].to(self.device)).to(out.device)
        return out

    def _act(
        self,
        obs: torch.Tensor,
        deterministic: bool,
        graphs=None,
        log_prob: bool = True,
        uniforms: torch.Tensor | None = None,
    ):
        """Actions (and their log-probabilities) of ``obs``; ``uniforms`` (B,): the numbers
        the strategies are drawn with (``strategy_noise``), ``None``: independent draws."""
        dist, controller = self._actor(obs, graphs)
        if controller is None:
            actions = dist.control(deterministic)
        else:
            tied = self.shared_corridor and not deterministic  # groups only where drawn
            groups = self._corridor_groups(obs, graphs) if tied else None
            plan = dist.plan(deterministic, groups, uniforms)
            if self.fixed_corridor is not None:
                plan[:, 1] = self.fixed_corridor
            dist.set_control(controller(plan), self.log_std)
            actions = torch.cat([plan.to(obs.dtype), dist.control(deterministic)], dim=1)
        return actions, (dist.log_prob(actions) if log_prob else None)

    def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor):
        graphs = self._global_graphs(obs)
        dist, controller = self._actor(obs, graphs)
        if controller is not None:
            dist.set_control(controller(dist.plan_from_actions(actions)), self.log_std)
        return self._values(obs, graphs), dist.log_prob(actions), dist.entropy()

    def predict_values(self, obs: torch.Tensor) -> torch.Tensor:
        return self._values(obs)

    # ------------------------------------------------------------------ corridor options
    def corridor_draws(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Of a rollout's rows, from the observations and the actions alone (no network
        runs): (B,) bool each, the rows whose corridor lane was drawn and counts
        (``HybridDistribution.corridor_drawn``), and the active rows whose lane was open
        (drawn, counted or not: not held by ``corridor_commit``)."""
        if not self.hierarchical:  # no corridor lane in a flat policy's action
            none = torch.zeros(obs.shape[0], dtype=torch.bool, device=obs.device)
            return none, none
        placeholder = obs.new_zeros((obs.shape[0], len(STRATEGIES) + self.n_lanes))
        dist = self._plan_dist(obs, *placeholder.split([len(STRATEGIES), self.n_lanes], 1))
        active = obs[:, self.layout.active][:, 0] > 0.5
        opened = dist.decision & dist.corridor_open & active
        return dist.corridor_drawn(actions) & active, opened

    def option_terms(self, obs: torch.Tensor) -> tuple[Categorical, torch.Tensor, torch.Tensor]:
        """Of corridor draws (rows ``obs``): the corridor head's categorical, the
        ``option_value`` head's value (B,) and the head's raw logits (B, lanes), before the
        categorical normalises them (``corridor_update: option``, ``algos.options``)."""
        graphs = self._global_graphs(obs)
        emb, corridor_in = self.planner.embed(obs, self.layout, graphs)
        extra = self._extra_context(obs)
        if extra is not None:
            emb = torch.cat([emb, extra], dim=1)
        dist, corridor_in = self._plan(obs, emb, corridor_in)
        value = self.option_value(corridor_in.detach())[:, 0]
        return dist.corridor, value, self.planner.corridor_head(corridor_in)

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
        """Trainable parameters per component (planner / controller / critic / total;
        ``heads``: the plan heads, plan embedding, control head and ``log_std``)."""

        def count(*mods: nn.Module | None) -> int:
            return sum(p.numel() for m in mods if m is not None for p in m.parameters())

        heads = [getattr(self.planner, n, None) for n in ("strategy_head", "corridor_head")]
        heads += [getattr(self.controller, "plan_embed", None), self.controller.head]
        out = {
            "planner": count(self.planner.encoder),
            "controller": count(self.controller.encoder),
            "heads": count(*heads) + self.log_std.numel(),
            "critic": count(self.critic),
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


# state-dict keys of models saved before the Planner / Controller / Critic split
_RENAMED = (
    ("planner_encoder.", "planner.encoder."),
    ("strategy_head.", "planner.strategy_head."),
    ("corridor_head.", "planner.corridor_head."),
    ("plan_embed.", "controller.plan_embed."),
    ("controller_encoder.", "controller.encoder."),
    ("control_head.", "controller.head."),
    ("critic_encoder.", "critic.encoder."),
    ("value_head.", "critic.head."),
    ("control_scale", "controller.scale"),
)


def remap_state_dict(state_dict: dict[str, Any]) -> dict[str, Any]:
    """``state_dict`` with the keys of the pre-split layout renamed (others unchanged)."""
    out = {}
    for key, value in state_dict.items():
        for old, new in _RENAMED:
            if key.startswith(old):
                key = new + key[len(old) :]
                break
        out[key] = value
    return out
