"""A run's settings, resolved and checked in one place: :class:`RunSettings`.

Every way a training starts or goes on gets its settings from this module and nowhere
else: ``train`` (:func:`build_settings` from the preset and the flags), ``tune``'s trials
(the same, with the sampled values), a grid's runs (the same, with the spec's values; its
workers re-resolve the merged request with :func:`resolve_settings`) and ``--resume``
(:meth:`RunSettings.from_config`, from the run's ``config.yml`` alone). Below it,
``training.run.TrainingRun`` builds the env, the model and the callbacks from the
resolved values and re-reads nothing.

Resolution, in order (each a one-line ``ConfigError`` naming the field):

1. the yml blocks of the preset and the scenario, then the overrides
   (``training.hyperparams.merged_settings``; algorithm kwargs checked there);
2. the policy the algorithm can train (``ALGO_POLICIES``);
3. the env: the scenario's preset, the run's ``env_kwargs`` over it, the path shaping's
   discount tied to the algorithm's gamma (:func:`shaping_kwargs`), the action mode the
   algorithm's network acts in (``own_action_mode``), and with a curriculum the first
   stage's ranges and agent slots that hold every stage's largest episode;
4. the curriculum's stages (densities turned into vehicle counts on the run's road),
   each checked against the env's shapes;
5. the warm start (``pretrain``), the exited-slot mode, the policy's kwargs fitted to the
   env's action mode and observation layout;
6. the periodic evaluation (frequency, episodes, its env, its seeds) and the device.

This is BenchMARL's typed experiment config and rl-zoo's ``ExperimentManager`` in one
frozen object: what it holds is what the run uses, and :meth:`RunSettings.to_config` is
its ``config.yml``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sb3_corridor.device import resolve_device
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.curriculum import Stage, training_envs
from sb3_corridor.envs.scenarios import BASE_SCENARIO
from sb3_corridor.envs.vec import WorkerRestarts
from sb3_corridor.evaluation.stats import episode_seeds
from sb3_corridor.policies import POLICY_ALIASES, action_mode_for
from sb3_corridor.run_config import read_run_config
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.training.hyperparams import RUN_KEYS, merged_settings
from sb3_corridor.training.pretrain import PretrainSettings

# policies each algorithm trains (None: any CorridorPolicy alias)
ALGO_POLICIES: dict[str, tuple[str, ...] | None] = {
    "mappo": None,
    "trpo": None,
    "maac": ("maac",),
    "qmix": ("qmix",),
}
# env action mode of the algorithms that bring their own network (not a CorridorPolicy)
OWN_ACTION_MODE = {"maac": "committed-yield", "qmix": "discrete"}
EVAL_SEED_ROOT = 10_000  # evaluation seeds never overlap training episodes' seeds


def check_policy_name(algo: str, policy: str, field: str = "policy") -> None:
    """A ``ConfigError`` naming ``field`` when ``algo`` cannot train ``policy``."""
    allowed = ALGO_POLICIES[algo] or tuple(POLICY_ALIASES)
    if policy not in allowed:
        raise ConfigError(f"{field}: {algo} trains {', '.join(allowed)}, not {policy!r}")


def own_action_mode(algo: str, policy: str, algo_kwargs: dict[str, Any]) -> str:
    """The env action mode an algorithm's policy acts in (MAAC: its ``action_mode``
    policy option, ``yield`` with ``legacy``)."""
    if policy in POLICY_ALIASES:
        return action_mode_for(policy)
    if algo == "maac":
        if algo_kwargs.get("legacy"):
            return "yield"
        return (algo_kwargs.get("policy_kwargs") or {}).get("action_mode", OWN_ACTION_MODE[algo])
    return OWN_ACTION_MODE[algo]


@dataclass(frozen=True)
class EvalSettings:
    """The periodic evaluation of a run (``callbacks.PeriodicEvaluation``).

    :param freq: agent-steps between evaluations
    :param config: the env of the validation episodes (no curriculum file, no slot count)
    :param seeds: their seeds (``EVAL_SEED_ROOT`` + the run's seed, or ``eval.seed``)
    """

    freq: int
    config: EnvConfig
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class RunSettings:
    """Everything one training run uses, resolved and checked (module doc).

    :param algo: algorithm name (``mappo``, ``maac``, ``qmix``, ``trpo``)
    :param seed: training seed
    :param run: the run settings as merged from the preset and the overrides
        (``RUN_KEYS``): what ``config.yml`` says at its top level, re-resolved by a resume
    :param hyperparams: the algorithm kwargs as merged (before the policy's are fitted):
        with ``run``, the request a grid hashes
    :param algo_kwargs: the algorithm kwargs the model is built with (``policy_kwargs``
        fitted to the env's action mode and observation layout)
    :param env: the training env; the curriculum's schedule file is placed in the run's
        folder by ``TrainingRun``
    :param stages: the curriculum (empty: none)
    :param evaluation: the periodic evaluation
    :param pretrain: the warm start, or ``None``
    :param device: the policy's torch device, concrete (``cpu``, ``cuda:0``)
    """

    algo: str
    seed: int
    run: dict[str, Any]
    hyperparams: dict[str, Any]
    algo_kwargs: dict[str, Any]
    env: EnvConfig
    stages: tuple[Stage, ...]
    evaluation: EvalSettings
    pretrain: PretrainSettings | None
    device: str

    @property
    def scenario(self) -> str:
        """The scenario preset the env options apply on (runs saved before it: paper)."""
        return str(self.run.get("scenario", BASE_SCENARIO))

    @property
    def policy(self) -> str:
        """The policy name (a CorridorPolicy alias, or the algorithm's own)."""
        return str(self.run["policy"])

    @property
    def n_timesteps(self) -> int:
        """The budget in agent-steps."""
        return int(float(self.run["n_timesteps"]))

    @property
    def n_envs(self) -> int:
        """Simulations run side by side (one process each when more than one)."""
        return int(self.run.get("n_envs", 1))

    @property
    def save_freq(self) -> int:
        """Agent-steps between checkpoints."""
        return int(float(self.run.get("save_freq", 25_000)))

    @property
    def num_threads(self) -> int | None:
        """A fixed torch thread count of the trainer, or ``None`` (shared: ``threads``)."""
        value = self.run.get("num_threads")
        return int(value) if value else None

    def worker_restarts(self) -> WorkerRestarts:
        """A fresh count of the run's simulation restarts (``worker_restarts``)."""
        return WorkerRestarts.from_any(self.run.get("worker_restarts"))

    def with_budget(self, n_timesteps: float | None) -> RunSettings:
        """The same run with another budget (``--resume -n``); ``None``: unchanged."""
        if n_timesteps is None:
            return self
        return replace(self, run={**self.run, "n_timesteps": n_timesteps})

    def with_seed(self, seed: int | None) -> RunSettings:
        """The same run with another training seed, resolved again (the validation
        episodes follow the seed unless ``eval.seed`` fixes them); ``None``: unchanged."""
        if seed is None or seed == self.seed:
            return self
        return resolve_settings(self.algo, self.run, self.hyperparams, seed)

    def to_config(self) -> dict[str, Any]:
        """The contents of the run's ``config.yml`` (``run_config``): the request,
        the fitted algorithm kwargs and what they resolved to."""
        return {
            "algo": self.algo,
            "seed": self.seed,
            **copy.deepcopy(self.run),
            "hyperparams": copy.deepcopy(self.hyperparams),
            "algo_kwargs": copy.deepcopy(self.algo_kwargs),
            "env": self.env.to_dict(),
            "eval_env": self.evaluation.config.to_dict(),
            "stages": [
                {"start": s.start, "vehicles": list(s.vehicles), "cv_rate": list(s.cv_rate)}
                for s in self.stages
            ],
        }

    @classmethod
    def from_config(cls, run: str | Path, n_timesteps: float | None = None) -> RunSettings:
        """The settings a run was started with, from its ``config.yml`` alone (a folder or
        the file), re-resolved and re-checked; ``n_timesteps``: a new budget."""
        saved = read_run_config(run)
        missing = {"algo", "policy", "n_timesteps"} - saved.keys()
        if missing:
            raise ConfigError(f"config: {run} lacks {', '.join(sorted(missing))}")
        request = {k: v for k, v in saved.items() if k in RUN_KEYS}
        # runs saved before ``hyperparams`` kept the fitted kwargs only (re-fitting them
        # gives the same)
        hyperparams = dict(saved.get("hyperparams", saved.get("algo_kwargs")) or {})
        seed = int(saved.get("seed", 0))
        settings = resolve_settings(saved["algo"], request, hyperparams, seed)
        return settings.with_budget(n_timesteps)


def build_settings(
    algo: str,
    preset: str | None,
    scenario: str,
    *,
    conf_file: str | None = None,
    seed: int = 0,
    algo_overrides: dict[str, Any] | None = None,
    run_overrides: dict[str, Any] | None = None,
    eval_overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    uniform_curriculum: bool = False,
) -> RunSettings:
    """The settings of a new run: the yml blocks of ``preset`` on ``scenario``, the
    overrides of a user (``train``), a sampler (``tune``) or a spec (a grid) over them
    (``None`` values are ignored), resolved and checked (:func:`resolve_settings`).

    :param algo_overrides: algorithm kwargs (``-params``, sampled values)
    :param run_overrides: run settings (``n_timesteps``, ``n_envs``, ``policy``, ...)
    :param eval_overrides: periodic evaluation settings (``freq``, ``episodes``, ``seed``)
    :param env_kwargs: env options over the preset's ``env_kwargs``
    :param uniform_curriculum: sample every stage's ranges at once (``--no-curriculum``)
    """
    run, hyperparams = merged_settings(
        algo, preset, conf_file, scenario, algo_overrides, run_overrides, eval_overrides,
        env_kwargs,
    )  # fmt: skip
    if uniform_curriculum:
        run["curriculum"] = {"uniform": run.get("curriculum", "paper")}
    return resolve_settings(algo, run, hyperparams, seed)


def resolve_settings(
    algo: str, run: dict[str, Any], hyperparams: dict[str, Any], seed: int = 0
) -> RunSettings:
    """Resolve and check merged run settings and algorithm kwargs (module doc, steps 2-6):
    the one place a run's env, curriculum, policy kwargs and evaluation are derived."""
    run, hyperparams = copy.deepcopy(run), copy.deepcopy(hyperparams)
    if "policy" not in run or "n_timesteps" not in run:
        raise ConfigError("settings: a run needs a policy and n_timesteps")
    policy = run["policy"]
    check_policy_name(algo, policy)
    pretrain = PretrainSettings.from_any(run.get("pretrain"))
    WorkerRestarts.from_any(run.get("worker_restarts"))  # checked here, made per run
    ev = run.get("eval") or {}
    # validation episodes: the run's seed's, or a fixed list (``eval.seed``: a study's
    # trials, each with its own training seed, are then scored on the same episodes)
    eval_root = ev.get("seed", seed)
    if isinstance(eval_root, bool) or not isinstance(eval_root, int) or eval_root < 0:
        raise ConfigError(f"eval.seed must be an integer >= 0, got {eval_root!r}")
    eval_seeds = tuple(episode_seeds(EVAL_SEED_ROOT + eval_root, int(ev.get("episodes", 20))))
    device = resolve_device(str(run.get("device", "cpu")))  # runs saved before it: cpu
    env_kwargs = shaping_kwargs(run.get("env_kwargs") or {}, hyperparams)
    env, stages, eval_env = training_envs(
        env_kwargs,
        run.get("scenario", BASE_SCENARIO),  # runs saved before the field: paper
        run.get("curriculum", "paper"),
        own_action_mode(algo, policy, hyperparams),
        # their networks act in their own mode only; a mode in the yml's env_kwargs
        # comes from the MAPPO block they share (shared_with), not from them
        own_mode=algo in OWN_ACTION_MODE,
        eval_kwargs=ev.get("env_kwargs") or {},
    )
    _check_combination(algo, policy, env, pretrain)
    _check_shaping_gamma(env, hyperparams)
    algo_kwargs = hyperparams
    if policy in POLICY_ALIASES:  # after the checks above: they name the real problem
        algo_kwargs = {**hyperparams, "policy_kwargs": fitted_policy_kwargs(hyperparams, env)}
        check_policy_kwargs(algo, policy, algo_kwargs["policy_kwargs"], env)
    evaluation = EvalSettings(int(float(ev.get("freq", 50_000))), eval_env, eval_seeds)
    return RunSettings(
        algo=algo, seed=int(seed), run=run, hyperparams=hyperparams, algo_kwargs=algo_kwargs,
        env=env, stages=stages, evaluation=evaluation, pretrain=pretrain, device=device,
    )  # fmt: skip


def _algo_gamma(hyperparams: dict[str, Any]) -> float | None:
    """The algorithm's discount (SB3's default 0.99 where unnamed), ``None`` if it is not
    a number in (0, 1] (``algo_kwargs`` names that error)."""
    gamma = hyperparams.get("gamma", 0.99)
    number = isinstance(gamma, (int, float)) and not isinstance(gamma, bool)
    return float(gamma) if number and 0.0 < gamma <= 1.0 else None


def shaping_kwargs(env_kwargs: dict[str, Any], hyperparams: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with ``reward_constants.shaping_gamma`` set to the algorithm's gamma
    unless the run names it: ``path_shaping`` is potential-based (policy-invariant) only
    with the discount the learner uses (``envs.reward``), and a study that samples gamma
    (0.98 / 0.995) otherwise trained on a shaping tied to a preset's 0.99 (issue 40,
    cause 4). A copy; the run's own ``env_kwargs`` (its ``config.yml``) stay as given."""
    gamma, consts = _algo_gamma(hyperparams), env_kwargs.get("reward_constants")
    if gamma is None or not isinstance(consts, (dict, type(None))):
        return env_kwargs  # EnvConfig / algo_kwargs name what is wrong
    consts = dict(consts or {})
    if "shaping_gamma" in consts:
        return env_kwargs
    return {**env_kwargs, "reward_constants": {**consts, "shaping_gamma": gamma}}


def _check_shaping_gamma(env: EnvConfig, hyperparams: dict[str, Any]) -> None:
    """A named ``shaping_gamma`` other than the algorithm's gamma, with the shaping on: one
    line (the shaping would not be potential-based for that learner)."""
    gamma, named = _algo_gamma(hyperparams), env.reward_constants.shaping_gamma
    if env.reward_weights.path_shaping and gamma is not None and abs(named - gamma) > 1e-12:
        raise ConfigError(
            f"env_kwargs: reward_constants.shaping_gamma {named:g} is not the algorithm's "
            f"gamma {gamma:g} (path_shaping is potential-based only with the learner's "
            "discount); leave shaping_gamma out and it follows gamma"
        )


def _check_combination(
    algo: str, policy: str, env: EnvConfig, pretrain: PretrainSettings | None
) -> None:
    """One-line errors for settings that are valid alone and not together."""
    if algo in ("maac", "qmix") and env.layout.size_is_ambiguous:
        # their networks read the layout from the observation's size (a CorridorPolicy
        # is given it), which misreads a mixture's (ObservationLayout.from_size)
        raise ConfigError(
            f"scenario: {algo} cannot read this observation (a mixture's: the incident, "
            "second-EMV and junction fields together); train it with mappo or trpo"
        )
    if pretrain is not None:
        if env.action.residual:
            raise ConfigError(
                f"pretrain: action_mode {env.action_mode} already starts at the rule "
                "(its actions are corrections to it); drop pretrain or the residual mode"
            )
        if policy not in POLICY_ALIASES:
            raise ConfigError(
                f"pretrain: warm starts a CorridorPolicy ({', '.join(POLICY_ALIASES)}), "
                f"not {algo}'s {policy!r}"
            )
    if env.exited_slots != "stop" and (algo != "mappo" or policy not in POLICY_ALIASES):
        raise ConfigError(
            f"exited_slots: {env.exited_slots} needs mappo with a CorridorPolicy "
            f"({', '.join(POLICY_ALIASES)}), whose critic values exited slots; not "
            f"{algo}'s {policy!r}"
        )


def check_policy_kwargs(algo: str, policy: str, kwargs: dict[str, Any], env: EnvConfig) -> None:
    """Build the policy once on the env's spaces, before any simulation starts, so that a
    policy kwarg it refuses (an unknown value, a combination its variant cannot take) is a
    one-line ``ConfigError`` naming ``policy_kwargs`` rather than a traceback from inside
    SB3 once the simulations run. A few milliseconds: the networks are small. The corridor
    as an option is MAPPO's (``algos.options``): TRPO's closed-form distribution would
    train it jointly whatever the option says; so are the platoon's strategy numbers
    (``algos.exploration``)."""
    import gymnasium
    import numpy as np

    if algo != "mappo" and kwargs.get("corridor_update", "joint") != "joint":
        raise ConfigError(f"policy_kwargs: corridor_update: option needs mappo, not {algo}")
    if algo != "mappo" and kwargs.get("strategy_noise", "independent") != "independent":
        raise ConfigError(  # only MAPPO's rollouts hand the policy its episodes' numbers
            f"policy_kwargs: strategy_noise: {kwargs['strategy_noise']} needs mappo, not {algo}"
        )
    space = gymnasium.spaces.Box(-np.inf, np.inf, (env.layout.size,), np.float32)
    action_space = env.action.space(env.scenario.lanes)
    try:
        POLICY_ALIASES[policy](space, action_space, lambda _: 3e-4, **kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"policy_kwargs: {err}") from None


def fitted_policy_kwargs(hyperparams: dict[str, Any], env: EnvConfig) -> dict[str, Any]:
    """The CorridorPolicy's kwargs for the env: its ``action_mode`` (the mode the env runs
    in wins over a preset's, ``--env-kwargs action_mode:X`` on a preset that names another;
    the residual modes, which share the lateral modes' spaces, are always named), its
    ``observation_layout`` (its size alone misreads a mixture's), and a ``control_log_std``
    of the wrong length as a one-line ``ConfigError``."""
    mode = env.action_mode
    kwargs = dict(hyperparams.get("policy_kwargs") or {})
    if env.action.residual or kwargs.get("action_mode") not in (None, mode):
        kwargs["action_mode"] = mode
    std = kwargs.get("control_log_std")
    dims = env.control_dims
    if std is not None and len(std) != dims:
        raise ConfigError(
            f"policy_kwargs: control_log_std has {len(std)} values, action_mode {mode} has "
            f"{dims} control commands; pass -params 'policy_kwargs:{{control_log_std: "
            "null}' (or one value per command)"
        )
    kwargs["observation_layout"] = env.layout.to_dict()
    return kwargs
