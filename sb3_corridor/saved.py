"""A saved model and the env that fits it, from one reading of its file.

Every tool that takes a model (``evaluate``, ``experiments``, ``plot``, ``diagnose``)
and the Python API go through :class:`SavedModel`: it resolves ``pretrained:<name>``,
reads the zip's JSON ``data`` once (nothing unpickled), checks it against the
weights-only loader, and tells what the model needs of an env before any weight is
loaded: its algorithm class, action mode, observation size (``max_vehicles``), whether
it reads V2X fields, and the scenario it was trained on (a shipped model's index entry,
or ``config.yml`` of the run folder it lies in). ``load`` then builds the model with
that class, ``env_config`` / ``make_env`` / ``make_vec_env`` an env it can act in::

    from sb3_corridor.saved import SavedModel

    saved = SavedModel.read("pretrained:congested-hier-gat")
    model = saved.load()                          # a MAPPO model, weights only
    vec = saved.make_vec_env(cv_rate=0.67)        # congested, its action mode and size
    actions, _ = model.predict(vec.reset(), deterministic=True)
    vec.close()
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_corridor.baselines.registry import options_mapping
from sb3_corridor.envs.actions import ACTION_TYPES, action_mode_of_space
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationEncoder, ObservationLayout, variant_fields
from sb3_corridor.pretrained import index, is_pretrained, model_file
from sb3_corridor.run_config import read_run_config
from sb3_corridor.sim.config import ConfigError

MODEL_OPTIONS = ("corridor",)  # what ``MODEL{...}`` may set (:func:`model_spec`)


def model_spec(policy: str) -> tuple[str, dict[str, Any]]:
    """``"RUN/best_model.zip{corridor: 0}"`` -> ``("RUN/best_model.zip", {"corridor": 0})``:
    a saved model with options, as a baseline takes them (``heuristic{...}``). The one
    option, ``corridor``, plays a hierarchical model with its planner's corridor lane
    fixed to that lane (issue 40, item 5: the best constant side beside the learned
    choice). A policy without a brace after ``.zip`` / ``pretrained:<name>`` has none.

    :raises ValueError: one line: not a mapping, an unknown option, a lane not an int >= 0
    """
    name, brace, rest = str(policy).partition("{")
    if not brace or not (name.endswith(".zip") or is_pretrained(name)):
        return str(policy), {}
    options = options_mapping(str(policy), brace + rest, f"{name}{{corridor: 0}}")
    unknown = sorted(set(options) - set(MODEL_OPTIONS))
    if unknown:
        raise ValueError(
            f"policy: {policy!r}: unknown option(s) {unknown}; a model takes {list(MODEL_OPTIONS)}"
        )
    lane = options.get("corridor")
    if "corridor" in options and (isinstance(lane, bool) or not isinstance(lane, int) or lane < 0):
        raise ValueError(f"policy: {policy!r}: corridor must be a lane index >= 0, got {lane!r}")
    return name, options


def model_path(policy: str) -> str:
    """The file of a saved-model policy: a path, or a shipped ``pretrained:<name>`` (its
    options, :func:`model_spec`, left out)."""
    policy = model_spec(policy)[0]
    return model_file(policy) if is_pretrained(policy) else policy


def _trained_env(policy: str, path: Path) -> dict[str, Any] | None:
    """The flat env options the model was trained (evaluated) on, where known."""
    if is_pretrained(policy):
        return {"scenario": index()[policy.split(":", 1)[1]]["scenario"]}
    config = path.parent / "config.yml"  # a training run's folder (best_model.zip, checkpoints)
    for candidate in (config, path.parent.parent / "config.yml"):
        if candidate.is_file():
            try:
                saved = read_run_config(candidate)
            except ConfigError:
                return None
            env = saved.get("eval_env") or saved.get("env")
            return dict(env) if isinstance(env, dict) else None
    return None


@dataclass(frozen=True)
class SavedModel:
    """What a saved model is and needs, read from its file without building it.

    :param policy: as given: a ``.zip`` path or ``pretrained:<name>``
    :param path: the file
    :param algo_class: the class it loads with (MAPPO for CorridorPolicy models)
    :param action_mode: the env's ``action_mode`` its actions are for
    :param max_vehicles: the observation's vehicle rows it was trained with
    :param v2x: whether its observation has the V2X fields (``congested``)
    :param trained_env: flat env options it was trained on (``None``: unknown)
    :param allow_pickle: loads with SB3's own loader (runs code from the file)
    :param variant: the scenario variant's fields its observation ends with (``incident``,
        ``follower``, ``junction``: ``ObservationLayout``); none for a plain scenario
    :param corridor: the policy's ``{corridor: K}`` option (:func:`model_spec`): play with
        the planner's corridor lane fixed to K; ``None``: its own
    """

    policy: str
    path: Path
    algo_class: type
    action_mode: str
    max_vehicles: int
    v2x: bool
    trained_env: dict[str, Any] | None = None
    allow_pickle: bool = False
    _objects: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    variant: tuple[str, ...] = ()
    corridor: int | None = None

    @classmethod
    def read(cls, policy: str | os.PathLike, allow_pickle: bool = False) -> SavedModel:
        """Read ``policy`` (a path or ``pretrained:<name>``, either with ``{corridor: K}``).

        :raises ValueError: one line: no such file or shipped model, not a saved model,
            refused by the weights-only loader, or not trained on the corridor env
        """
        from sb3_corridor.algos.registry import class_for, safe_objects
        from sb3_corridor.algos.safe_load import read_model_data, space_from_entry

        policy = str(policy)
        base, options = model_spec(policy)
        path = Path(model_path(policy))
        if not path.is_file():
            raise ValueError(f"policy: model file {str(path)!r} does not exist")
        data = read_model_data(path)
        algo_class = class_for(data)
        objects = None if allow_pickle else safe_objects(path, data, algo_class, None)
        spaces = {}
        for key in ("observation_space", "action_space"):
            if objects is not None and key in objects:
                spaces[key] = objects[key]
            else:
                try:
                    spaces[key] = space_from_entry(data[key], key)
                except (KeyError, TypeError, ValueError):
                    raise ValueError(f"policy: {path} has no readable {key}") from None
        mode = (data.get("policy_kwargs") or {}).get("action_mode")
        if mode not in ACTION_TYPES:
            try:
                mode = action_mode_of_space(spaces["action_space"])
            except ValueError:
                raise ValueError("policy: the model was not trained on the corridor env") from None
        given = (data.get("policy_kwargs") or {}).get("observation_layout")
        try:
            # what training gave the policy; older models: read from the size
            layout = ObservationLayout.read(int(spaces["observation_space"].shape[-1]), given)
        except (ValueError, TypeError, IndexError):
            raise ValueError("policy: the model was not trained on corridor observations") from None
        variant = variant_fields(layout)
        corridor = options.get("corridor")
        if corridor is not None and not ACTION_TYPES[mode].hierarchical:
            raise ValueError(
                f"policy: {policy!r}: corridor fixes a planner's corridor lane; a model of "
                f"the {mode} action mode has none"
            )
        return cls(
            policy, path, algo_class, mode, layout.max_vehicles, layout.v2x,
            _trained_env(base, path), allow_pickle, objects, variant, corridor,
        )  # fmt: skip

    @property
    def name(self) -> str:
        """The shipped model's name, or the file's stem."""
        base = model_spec(self.policy)[0]
        return base.split(":", 1)[1] if is_pretrained(base) else self.path.stem

    def load(self, device: str = "cpu", **kwargs: Any):
        """The model (``algos.registry.load_model``: weights only unless ``allow_pickle``);
        ``kwargs`` go to SB3's ``load`` (``env``, ``tensorboard_log``, ...)."""
        from sb3_corridor.algos.registry import load_model

        return load_model(
            self.path, device=device, allow_pickle=self.allow_pickle,
            algo_class=self.algo_class, custom_objects=self._objects, **kwargs,
        )  # fmt: skip

    def env_config(self, config: EnvConfig | None = None, **kwargs: Any) -> EnvConfig:
        """An env config this model can act in.

        :param config: the scenario to run it on (default: the one it was trained on,
            else the default ``EnvConfig``); its action mode and ``max_vehicles`` are
            replaced by the model's, the number of agent slots may differ (the policy is
            per agent)
        :param kwargs: flat env options applied first (``cv_rate=0.67``, ``scenario=...``)
        :raises ValueError: the scenario's V2X fields differ from the model's
        """
        if config is None:
            config = EnvConfig.from_kwargs(**(self.trained_env or {}))
        if kwargs:
            config = config.replace(**kwargs)
        if self.v2x != config.scenario.v2x:
            raise ValueError(
                f"policy: the model was trained {'with' if self.v2x else 'without'} V2X "
                f"observations and the scenario has v2x: {str(config.scenario.v2x).lower()}; "
                "evaluate it on a scenario like the one it was trained on"
            )
        config = config.replace(action_mode=self.action_mode, max_vehicles=self.max_vehicles)
        commit = (self.trained_env or {}).get("corridor_commit")
        if commit:  # it decides its lane once (per CV, or for the platoon)
            config = config.replace(corridor_commit=commit)
        fields = variant_fields(ObservationEncoder(config.scenario, 1).layout)
        mixed = self.trained_on_mixture and set(fields) <= set(self.variant)
        if self.variant and self.variant != fields and not mixed:
            raise ValueError(
                f"policy: the model was trained with the {', '.join(self.variant)} "
                f"observation field(s), this scenario has {', '.join(fields) or 'none'}; "
                "evaluate it on a scenario like the one it was trained on"
            )
        if mixed and self.variant != fields:  # a mixture's model on one variant: others 0
            config = config.replace(observe_variants=self.variant)
        if self.corridor is not None and self.corridor >= config.scenario.lanes:
            raise ValueError(
                f"policy: {self.policy!r}: corridor {self.corridor} is not one of the "
                f"scenario's {config.scenario.lanes} lanes"
            )
        return config

    @property
    def trained_on_mixture(self) -> bool:
        """Whether it was trained on a mixture of variants (``EnvConfig.mixture``): then it
        runs on each of them, the fields a variant lacks kept as zeros as in training."""
        from sb3_corridor.envs.scenarios import SCENARIOS

        env = self.trained_env or {}
        name = env.get("scenario")
        preset = SCENARIOS.get(name, {}) if isinstance(name, str) else {}
        return bool(env.get("mixture") or preset.get("mixture"))

    def observation_size(self, config: EnvConfig) -> int | None:
        """The observation size the model takes on ``config`` (its :meth:`env_config`), or
        ``None`` when it takes the env's whole observation. A model trained on a plain
        scenario runs on a variant without the variant's fields (they end the
        observation): it acts as it would without knowing the variant."""
        env = ObservationEncoder(config.scenario, self.max_vehicles).layout
        if self.variant or not env.variant_size:
            return None
        return env.variant.start

    def make_env(self, config: EnvConfig | None = None, **kwargs: Any):
        """A ``CorridorParallelEnv`` of :meth:`env_config` (close it when done)."""
        from sb3_corridor.envs.corridor_env import CorridorParallelEnv

        return CorridorParallelEnv(self.env_config(config, **kwargs))

    def make_vec_env(
        self, config: EnvConfig | None = None, n_envs: int = 1, n_cpus: int = 0, **kwargs: Any
    ):
        """The flattened SB3 ``VecEnv`` of :meth:`env_config` (``envs.vec.make_vec_env``)."""
        from sb3_corridor.envs.vec import make_vec_env

        return make_vec_env(self.env_config(config, **kwargs), n_envs=n_envs, n_cpus=n_cpus)


def load(policy: str | os.PathLike, allow_pickle: bool = False, **kwargs: Any):
    """``SavedModel.read(policy).load(**kwargs)``: the model alone."""
    return SavedModel.read(policy, allow_pickle).load(**kwargs)
