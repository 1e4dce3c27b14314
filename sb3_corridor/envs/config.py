"""Typed configuration of :class:`~sb3_corridor.envs.corridor_env.CorridorParallelEnv`."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from sb3_corridor.envs.actions import ACTION_MODES, ActionType, action_type
from sb3_corridor.envs.reward import RewardConstants, RewardWeights
from sb3_corridor.sim.backend import BACKENDS
from sb3_corridor.sim.config import ConfigError, ScenarioConfig
from sb3_corridor.sim.simulation import CV_MODES

if TYPE_CHECKING:
    from sb3_corridor.envs.observation import ObservationLayout

EXITED_SLOTS = ("stop", "team")  # an exited CV's slot: paid nothing / the team reward
VARIANT_FIELDS = ("shown", "shuffled")  # the incident field: the episode's / another draw's
CV_TERM_CREDIT = ("team", "own")  # the CV-mean reward terms: the team's mean / the slot's CV


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the environment; validated once at construction.

    :param scenario: road, traffic and EMV description
    :param reward_weights: weights of the five reward terms
    :param reward_constants: normalisers of the reward terms
    :param max_vehicles: padded vehicle rows M in observations (EMV included); fixed so
        that one policy can be evaluated on denser scenarios than it was trained on
    :param n_agent_slots: fixed number of agent slots (``None``: the scenario's largest
        possible number of CVs, at least 1)
    :param cv_mode: ``"controlled"`` (actions drive CVs) or ``"sumo"`` (CVs drive like HVs;
        actions are ignored; used by the ``nocontrol`` and ``bluelight`` baselines)
    :param backend: ``"auto"`` (libsumo, traci for a second simulation in one process),
        ``"libsumo"`` (one simulation per process) or ``"traci"``; see ``sim.backend``
    :param action_mode: ``"control"`` ([accel, lane]), ``"hierarchical"`` ([strategy,
        corridor lane, accel, lane]), ``"maneuver"`` (held manoeuvres the env executes,
        refined by the controller) and the others of ``envs.actions``
    :param planner_interval: env steps between the hierarchical planner's decisions
    :param time_penalty: constant subtracted from the team reward every step (default 0,
        the paper's reward). Every paper term is >= 0 outside collisions and the episode
        ends when the EMV leaves the segment, so without a penalty a slower EMV earns
        *more* return (more steps of positive reward): a learner is paid to delay it. A
        penalty above the largest per-step reward (about 8.5 with the paper's weights)
        makes every step cost and a quicker EMV exit pay. Training presets set it.
    :param schedule_file: optional JSON file ``{"vehicles": [lo, hi], "cv_rate": [lo, hi]}``
        re-read at each reset when it changes: how a curriculum reaches envs that live in
        other processes (``callbacks.curriculum``); its ranges must fit ``max_vehicles``
        and the agent slots
    :param mixture: names of ``envs.scenarios.MIXTURE_VARIANTS`` (``plain``,
        ``incident``, ``2emv``, ``junction``): each episode is one of them, drawn
        uniformly, on this config's scenario with that variant's options; every variant's
        observation field is in every episode (``observe_variants``), zeros where the
        episode lacks it. Empty: no mixture
    :param exited_slots: what a slot whose CV has left the network gets until the
        episode ends: ``"stop"`` (default) nothing, so its return ends at its exit (with
        ``time_penalty`` > 0 leaving early spares a CV the remaining steps' cost);
        ``"team"`` the team reward (without its ``path_shaping``), as the reference MAPPO
        keeps a dead agent on the team reward; its observation then keeps the global
        fields (``ego_index`` -1, see ``envs.observation``) so that the critic can value
        it, and its actions are still ignored. MAPPO only.
    :param corridor_commit: a CV's corridor lane is drawn once, on the first planner
        decision at which it knows the EMV, and held for the rest of the episode (the
        option form of the hierarchical planner: a high-level choice on a coarser time
        scale than the low-level ones); later decisions choose the strategy only, and
        their ``decision`` field reads ``COMMITTED_DECISION`` (0.75) instead of 1 so the
        policy knows its corridor draw does nothing there. ``False`` (as before): the lane
        is drawn afresh on every decision step, so a side is held for one planner interval
        (2.5 s) of a 20-40 s approach and a committed alternative is never sampled.
        ``"platoon"``: one lane for the whole platoon, the draw of the first decision at
        which any CV knows the EMV; every slot holds it from then on (its own draws are
        ignored and read 0.75), so the platoon's corridor is one decision per episode. Per
        CV (``true``) each CV commits at the decision its own first V2X message arrives
        by, with that step's draw; with ``shared_corridor`` the CVs of one step draw
        alike, so the two differ only where messages reach the CVs at different
        decisions. On ``congested`` every CV knows the EMV from the second decision
        (t = 2.5 s) on, and training with either gave the same runs to the digit
        (reports/findings.md, "Seeds that stop")
    :param cv_term_credit: how the two reward terms that are means over the CVs
        (``traffic_efficiency``, ``smoothness``) reach each slot: ``"team"`` (the paper's,
        default) the mean, the same for every slot; ``"own"`` the slot's own CV's term (its
        speed / ``normal_speed``, its ``-smoothness_scale |a|``). The slots' sum is the
        same at every step (the mean times the CVs present), so the platoon's total is
        unchanged; what changes is the credit: a CV that slows down for nothing pays for
        it itself, instead of a 1/N share of it lost in the other CVs' noise. With the
        team mean the per-slot return cannot tell an aggressive yield (slow to 1 m/s) from
        a normal one (reports/findings.md, "Seeds that stop"). What the mean would also
        carry and this drops: the speed a CV's braking costs the CVs behind it
    :param variant_fields: ``"shown"`` (default): the observation's ``incident`` field is
        the episode's incident; ``"shuffled"``: its lane is that of an independent draw
        from the same lanes (a generator of its own: the episode is unchanged), so the
        field says nothing about the episode. A control for a planner whose corridor
        follows the field (issue 40, item 2); the stopped cars stay in the graph as nodes
    """

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    reward_constants: RewardConstants = field(default_factory=RewardConstants)
    max_vehicles: int = 32
    n_agent_slots: int | None = None
    cv_mode: str = "controlled"
    backend: str = "auto"
    action_mode: str = "control"
    planner_interval: int = 5
    schedule_file: str | None = None
    time_penalty: float = 0.0
    mixture: tuple[str, ...] = ()
    exited_slots: str = "stop"
    corridor_commit: bool | str = False
    cv_term_credit: str = "team"
    variant_fields: str = "shown"

    def __post_init__(self) -> None:
        self._set_mixture()
        object.__setattr__(self, "reward_weights", RewardWeights.from_any(self.reward_weights))
        constants = RewardConstants.from_any(self.reward_constants)
        object.__setattr__(self, "reward_constants", constants)
        if isinstance(self.scenario, dict):
            object.__setattr__(self, "scenario", ScenarioConfig(**self.scenario))
        if self.cv_mode not in CV_MODES:
            raise ConfigError(f"cv_mode must be one of {CV_MODES}, got {self.cv_mode!r}")
        if self.action_mode not in ACTION_MODES:
            raise ConfigError(
                f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}"
            )
        if action_type(self.action_mode).lateral and not self.scenario.uses_sublanes:
            raise ConfigError(
                f"action_mode {self.action_mode!r} needs the sublane model: set sublane: true "
                "(or scenario: congested)"
            )
        if (
            not isinstance(self.planner_interval, int)
            or isinstance(self.planner_interval, bool)
            or self.planner_interval < 1
        ):
            raise ConfigError(
                f"planner_interval must be an int >= 1, got {self.planner_interval!r}"
            )
        if not (isinstance(self.time_penalty, (int, float)) and self.time_penalty >= 0):
            raise ConfigError(f"time_penalty must be a number >= 0, got {self.time_penalty!r}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if not (isinstance(self.corridor_commit, bool) or self.corridor_commit == "platoon"):
            raise ConfigError(
                f"corridor_commit must be true, false or platoon, got {self.corridor_commit!r}"
            )
        if self.corridor_commit and not action_type(self.action_mode).hierarchical:
            raise ConfigError(
                f"corridor_commit needs a hierarchical action_mode (its corridor lane), not "
                f"{self.action_mode!r}"
            )
        if self.exited_slots not in EXITED_SLOTS:
            raise ConfigError(
                f"exited_slots must be one of {', '.join(EXITED_SLOTS)}, got {self.exited_slots!r}"
            )
        if self.cv_term_credit not in CV_TERM_CREDIT:
            raise ConfigError(
                f"cv_term_credit must be one of {', '.join(CV_TERM_CREDIT)}, got "
                f"{self.cv_term_credit!r}"
            )
        if self.variant_fields not in VARIANT_FIELDS:
            raise ConfigError(
                f"variant_fields must be one of {', '.join(VARIANT_FIELDS)}, got "
                f"{self.variant_fields!r}"
            )
        scenarios = [self.scenario, *self._variants.values()]
        need = max(scen.max_rows for scen in scenarios)
        if not isinstance(self.max_vehicles, int) or self.max_vehicles < need:
            raise ConfigError(
                f"max_vehicles must be an int >= {need} (vehicles upper bound + the EMVs, "
                f"the upstream queue and the incident's vehicles), got {self.max_vehicles!r}"
            )
        if self.n_agent_slots is not None:
            if not isinstance(self.n_agent_slots, int) or self.n_agent_slots < 1:
                raise ConfigError(
                    f"n_agent_slots must be None or an int >= 1, got {self.n_agent_slots!r}"
                )
            most = max(scen.max_cvs for scen in scenarios)
            if self.n_agent_slots < most:
                raise ConfigError(
                    f"n_agent_slots must be >= {most} (the most CVs an episode can have), "
                    f"got {self.n_agent_slots}"
                )

    def _set_mixture(self) -> None:
        """Validate ``mixture`` and build its variants' scenarios (``variants``): each the
        config's scenario with the variant's options, all with one observation layout."""
        from sb3_corridor.envs.observation import ObservationEncoder, variant_fields
        from sb3_corridor.envs.scenarios import MIXTURE_VARIANTS

        set_ = object.__setattr__  # frozen dataclass
        names = self.mixture
        if (
            isinstance(names, str)
            or not isinstance(names, (list, tuple))
            or any(n not in MIXTURE_VARIANTS for n in names)
        ):
            raise ConfigError(
                f"mixture must be a list of {', '.join(MIXTURE_VARIANTS)}, got {names!r}"
            )
        set_(self, "mixture", tuple(dict.fromkeys(names)))
        if isinstance(self.scenario, dict):
            set_(self, "scenario", ScenarioConfig(**self.scenario))
        variants = {}
        for name in self.mixture:
            try:
                variants[name] = self.scenario.replace(**MIXTURE_VARIANTS[name])
            except ConfigError as err:
                raise ConfigError(f"mixture: variant {name!r}: {err}") from None
            if variants[name].lanes != self.scenario.lanes:
                raise ConfigError(
                    f"mixture: variant {name!r} has {variants[name].lanes} lanes, the "
                    f"scenario {self.scenario.lanes} (the action space needs one number)"
                )
        seen = set(self.scenario.observe_variants)
        for scen in variants.values():
            seen |= set(variant_fields(ObservationEncoder(scen, 1).layout))
        if variants:
            set_(self, "scenario", self.scenario.replace(observe_variants=tuple(seen)))
            variants = {k: v.replace(observe_variants=tuple(seen)) for k, v in variants.items()}
        set_(self, "_variants", variants)

    @property
    def variants(self) -> dict[str, ScenarioConfig]:
        """The mixture's scenarios by name (empty without a mixture)."""
        return self._variants

    @property
    def action(self) -> ActionType:
        """The action mode's type (``envs.actions``): its space and flags."""
        return action_type(self.action_mode)

    @property
    def control_dims(self) -> int:
        """Control commands of one action, without a hierarchical mode's plan entries."""
        act = self.action
        return act.space(max(self.scenario.lanes, 2)).shape[0] - 2 * act.hierarchical

    @property
    def layout(self) -> ObservationLayout:
        """The layout of this env's observations (every variant's, in a mixture)."""
        from sb3_corridor.envs.observation import ObservationLayout

        return ObservationLayout.for_scenario(self.scenario, self.max_vehicles)

    def variant_config(self, name: str) -> EnvConfig:
        """This config for the mixture's variant ``name``: its scenario, no mixture."""
        base = {f.name: getattr(self, f.name) for f in fields(self)}
        return EnvConfig(**{**base, "scenario": self._variants[name], "mixture": ()})

    def check_sampling(self, scenario: ScenarioConfig) -> None:
        """Raise ``ConfigError`` if episodes of ``scenario`` do not fit this env's shapes."""
        if scenario.max_rows > self.max_vehicles:
            raise ConfigError(
                f"vehicles {scenario.vehicles} do not fit max_vehicles={self.max_vehicles}"
            )
        if scenario.max_cvs > self.agent_slots:
            raise ConfigError(
                f"vehicles {scenario.vehicles} x cv_rate {scenario.cv_rate} can give "
                f"{scenario.max_cvs} CVs, more than the {self.agent_slots} agent slots"
            )

    @property
    def agent_slots(self) -> int:
        """The number of agent slots actually used (``n_agent_slots`` or derived)."""
        if self.n_agent_slots is not None:
            return self.n_agent_slots
        return max(1, self.scenario.max_cvs, *(v.max_cvs for v in self._variants.values()))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build from a flat mapping: scenario fields and env fields side by side.

        ``EnvConfig.from_kwargs(vehicles="9-12", cv_rate=0.67, max_vehicles=32)``

        ``scenario`` may be a preset name (``envs.scenarios``: ``"paper"``,
        ``"congested"``...): the preset's options come first, the other keyword
        arguments override them.
        """
        if isinstance(kwargs.get("scenario"), str):
            from sb3_corridor.envs.scenarios import scenario_options

            preset = scenario_options(kwargs.pop("scenario"))
            if "vehicles" in kwargs and "density" not in kwargs:
                preset.pop("density", None)  # an explicit vehicle count replaces the density
            kwargs = {**preset, **kwargs}
        env_names = {f.name for f in fields(cls)}
        scen_names = ScenarioConfig.field_names()
        unknown = set(kwargs) - env_names - scen_names
        if unknown:
            raise ConfigError(
                f"unknown environment option(s) {sorted(unknown)}; known: "
                f"{sorted((env_names - {'scenario'}) | scen_names)}"
            )
        scenario = kwargs.pop("scenario", None) or ScenarioConfig()
        if isinstance(scenario, dict):
            scenario = ScenarioConfig(**scenario)
        scen_kw = {k: kwargs.pop(k) for k in list(kwargs) if k in scen_names}
        if scen_kw:
            scenario = scenario.replace(**scen_kw)
        return cls(scenario=scenario, **kwargs)

    def replace(self, **kwargs: Any) -> EnvConfig:
        """A validated copy with flat changes (scenario or env fields).

        A scenario *name* among the changes starts from that preset instead
        (``from_kwargs``); nothing of this config is kept then.
        """
        if isinstance(kwargs.get("scenario"), str):
            return EnvConfig.from_kwargs(**kwargs)
        base = {f.name: getattr(self, f.name) for f in fields(self)}
        if any(k in ScenarioConfig.field_names() for k in kwargs):
            base["scenario"] = self.scenario.replace(
                **{k: kwargs.pop(k) for k in list(kwargs) if k in ScenarioConfig.field_names()}
            )
        base.update(kwargs)
        return EnvConfig.from_kwargs(**base)

    def to_dict(self) -> dict[str, Any]:
        """Flat plain-types dict (scenario fields and env fields side by side)."""
        out = self.scenario.to_dict()
        out.update(
            reward_weights=self.reward_weights.to_dict(),
            reward_constants=self.reward_constants.to_dict(),
            max_vehicles=self.max_vehicles,
            n_agent_slots=self.n_agent_slots,
            cv_mode=self.cv_mode,
            backend=self.backend,
            action_mode=self.action_mode,
            planner_interval=self.planner_interval,
            schedule_file=self.schedule_file,
            time_penalty=self.time_penalty,
        )
        if self.mixture:  # absent without one: the keys of every other config stay as they were
            out["mixture"] = list(self.mixture)
        if self.exited_slots != "stop":  # likewise
            out["exited_slots"] = self.exited_slots
        if self.corridor_commit:  # likewise
            out["corridor_commit"] = self.corridor_commit
        if self.cv_term_credit != "team":  # likewise
            out["cv_term_credit"] = self.cv_term_credit
        if self.variant_fields != "shown":  # likewise
            out["variant_fields"] = self.variant_fields
        return out
