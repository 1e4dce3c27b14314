"""One training run: env, model, callbacks, resume. Used by ``python -m sb3_corridor.train``."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import torch as th
import yaml
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor

from sb3_corridor.algos.registry import ALGORITHMS
from sb3_corridor.callbacks import (
    CurriculumCallback,
    PeriodicEvaluation,
    ResumableCheckpoint,
    ThreadShare,
    read_state,
)
from sb3_corridor.callbacks.checkpoint import REPLAY_FILE
from sb3_corridor.callbacks.curriculum import parse_stages, uniform_stage
from sb3_corridor.device import resolve_device
from sb3_corridor.envs.actions import action_type
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.scenarios import BASE_SCENARIO
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.evaluation.stats import episode_seeds
from sb3_corridor.policies import POLICY_ALIASES, action_mode_for
from sb3_corridor.sim.config import ConfigError, ScenarioConfig
from sb3_corridor.threads import configure as configure_threads
from sb3_corridor.training.hyperparams import RUN_KEYS
from sb3_corridor.training.pretrain import PretrainSettings, pretrain

# env action mode of the algorithms that bring their own network (not a CorridorPolicy)
OWN_ACTION_MODE = {"maac": "committed-yield", "qmix": "discrete"}
EVAL_SEED_ROOT = 10_000  # evaluation seeds never overlap training episodes' seeds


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


def save_config(run_dir: Path, data: dict[str, Any]) -> None:
    """Write ``config.yml`` (what the run was started with)."""
    os.makedirs(run_dir, exist_ok=True)
    (run_dir / "config.yml").write_text(yaml.safe_dump(data, sort_keys=False))


def run_folder(log_folder: str, algo: str, name: str, resume: str | None) -> tuple[Path, bool]:
    """(run folder, resuming?) following rl-zoo's ``<algo>/<name>_<N>`` numbering: the next
    free number for a new run, ``resume`` itself, or the latest run for ``"latest"``."""
    base = Path(log_folder) / algo
    ids = sorted(
        int(p.name.rsplit("_", 1)[1]) for p in base.glob(f"{name}_*")
        if p.name.rsplit("_", 1)[1].isdigit()
    ) if base.exists() else []  # fmt: skip
    if resume is None:
        return base / f"{name}_{(ids[-1] if ids else 0) + 1}", False
    if resume != "latest":
        return Path(resume), True
    if not ids:
        raise ConfigError(f"resume: no run of {algo}/{name} in {base} to resume")
    return base / f"{name}_{ids[-1]}", True


def saved_settings(run_dir: Path) -> tuple[str, int, dict[str, Any], dict[str, Any]]:
    """(algo, seed, run settings, algorithm kwargs) a run was started with, from config.yml."""
    saved = yaml.safe_load((run_dir / "config.yml").read_text()) or {}
    missing = {"algo", "policy", "n_timesteps"} - saved.keys()
    if missing:
        raise ConfigError(f"resume: {run_dir}/config.yml lacks {', '.join(sorted(missing))}")
    run = {k: v for k, v in saved.items() if k in RUN_KEYS}
    return saved["algo"], int(saved.get("seed", 0)), run, dict(saved.get("algo_kwargs") or {})


def resolve_curriculum(spec: Any, scenario: ScenarioConfig | None = None) -> tuple:
    """Stages from the yml ``curriculum`` value (``paper``, ``none``, list, {uniform: ...});
    ``scenario`` turns stage densities into vehicle ranges."""
    if isinstance(spec, dict) and "uniform" in spec:
        inner = spec["uniform"]
        return uniform_stage(resolve_curriculum(inner if inner != "none" else "paper", scenario))
    if spec in (None, "paper"):
        return parse_stages(None)
    if spec == "none":
        return ()
    if isinstance(spec, list):
        return parse_stages(spec, scenario)
    raise ConfigError(f"curriculum must be 'paper', 'none' or a list of stages, got {spec!r}")


class TrainingRun:
    """Build (or resume) a run in ``run_dir`` from merged hyperparameters.

    :param algo: algorithm name (``mappo``, ``maac``, ``qmix``, ``trpo``)
    :param run: run settings (scenario, policy, n_timesteps, n_envs, env_kwargs, curriculum,
        eval, save_freq, num_threads); ``scenario`` names the preset the env options apply on
    :param algo_kwargs: keyword arguments of the algorithm class
    :param run_dir: output folder
    :param seed: random seed
    :param resume: continue from ``run_dir``'s last checkpoint
    :param allow_pickle: load the checkpoint with SB3's own loader (runs code stored in
        the file); weights only otherwise
    """

    def __init__(
        self,
        algo: str,
        run: dict[str, Any],
        algo_kwargs: dict[str, Any],
        run_dir: Path,
        seed: int = 0,
        resume: bool = False,
        verbose: int = 1,
        allow_pickle: bool = False,
    ) -> None:
        self.algo, self.run, self.algo_kwargs = algo, run, algo_kwargs
        self.allow_pickle = allow_pickle
        self.run_dir, self.seed, self.verbose = Path(run_dir), seed, verbose
        self.total = int(float(run["n_timesteps"]))
        # the policy's device (SB3's argument; the simulations are CPU processes). Runs
        # saved before the setting trained on the CPU, and resume there by default
        self.device = resolve_device(str(run.get("device", "cpu")))
        self.state = read_state(self.run_dir) if resume else None
        if resume and self.state is None:
            raise ConfigError(f"resume: {self.run_dir} has no checkpoint to resume from")
        env_kwargs = dict(run.get("env_kwargs") or {})
        scenario = run.get("scenario", BASE_SCENARIO)  # runs saved before the field: paper
        if scenario != BASE_SCENARIO:  # the preset first, the run's env options over it
            env_kwargs = {"scenario": scenario, **env_kwargs}
        base = EnvConfig.from_kwargs(**env_kwargs).scenario
        self.stages = resolve_curriculum(run.get("curriculum", "paper"), base)
        policy = run["policy"]
        own = own_action_mode(algo, policy, algo_kwargs)
        if algo in OWN_ACTION_MODE:
            # their networks act in their own mode only; a mode in the yml's env_kwargs
            # comes from the MAPPO block they share (shared_with), not from them
            env_kwargs["action_mode"] = own
        env_kwargs.setdefault("action_mode", own)
        if self.stages:
            # the first stage samples until the schedule file exists; slots must hold every
            # stage's largest episode (each stage is checked against them below)
            env_kwargs.setdefault("vehicles", list(self.stages[0].vehicles))
            env_kwargs.setdefault("cv_rate", list(self.stages[0].cv_rate))
            # a mixture's variants too (the second EMV's upstream queue adds CVs)
            bases = [base, *EnvConfig.from_kwargs(**env_kwargs).variants.values()]
            stage_cvs = (b.replace(vehicles=s.vehicles, cv_rate=s.cv_rate).max_cvs
                         for s in self.stages for b in bases)  # fmt: skip
            env_kwargs.setdefault("n_agent_slots", max(stage_cvs))
            env_kwargs["schedule_file"] = str(self.run_dir / "curriculum.json")
        self.config = EnvConfig.from_kwargs(**env_kwargs)
        for stage in self.stages:
            for scen in (self.config.scenario, *self.config.variants.values()):
                self.config.check_sampling(
                    scen.replace(vehicles=stage.vehicles, cv_rate=stage.cv_rate)
                )
        if algo in ("maac", "qmix") and self.config.layout.size_is_ambiguous:
            # their networks read the layout from the observation's size (a CorridorPolicy
            # is given it), which misreads a mixture's (ObservationLayout.from_size)
            raise ConfigError(
                f"scenario: {algo} cannot read this observation (a mixture's: the incident, "
                "second-EMV and junction fields together); train it with mappo or trpo"
            )
        self.pretrain = PretrainSettings.from_any(run.get("pretrain"))
        if self.pretrain is not None and action_type(self.config.action_mode).residual:
            raise ConfigError(
                f"pretrain: action_mode {self.config.action_mode} already starts at the rule "
                "(its actions are corrections to it); drop pretrain or the residual mode"
            )
        if self.pretrain is not None and run["policy"] not in POLICY_ALIASES:
            raise ConfigError(
                f"pretrain: warm starts a CorridorPolicy ({', '.join(POLICY_ALIASES)}), "
                f"not {algo}'s {run['policy']!r}"
            )
        if self.config.exited_slots != "stop" and (algo != "mappo" or policy not in POLICY_ALIASES):
            raise ConfigError(
                f"exited_slots: {self.config.exited_slots} needs mappo with a CorridorPolicy "
                f"({', '.join(POLICY_ALIASES)}), whose critic values exited slots; not "
                f"{algo}'s {policy!r}"
            )
        if policy in POLICY_ALIASES:  # after the checks above: they name the real problem
            self._fit_policy_kwargs()
        ev = run.get("eval") or {}
        self.eval_freq = int(float(ev.get("freq", 50_000)))
        self.eval_config = self.config.replace(
            schedule_file=None, n_agent_slots=None, **(ev.get("env_kwargs") or {})
        )
        # validation episodes: the run's seed's, or a fixed list (``eval.seed``: a study's
        # trials, each with its own training seed, are then scored on the same episodes)
        eval_root = ev.get("seed", seed)
        if isinstance(eval_root, bool) or not isinstance(eval_root, int) or eval_root < 0:
            raise ConfigError(f"eval.seed must be an integer >= 0, got {eval_root!r}")
        self.eval_seeds = episode_seeds(EVAL_SEED_ROOT + eval_root, int(ev.get("episodes", 20)))
        self.save_freq = int(float(run.get("save_freq", 25_000)))
        self.n_envs = int(run.get("n_envs", 1))

    def _fit_policy_kwargs(self) -> None:
        """The CorridorPolicy's ``action_mode`` and ``control_log_std`` for the env's action
        mode: the mode the env runs in wins over a preset's (``--env-kwargs action_mode:X``
        on a preset that names another); the residual modes, which share the lateral
        modes' spaces, are always named. A ``control_log_std`` of the wrong length is a
        one-line ``ConfigError`` before anything starts."""
        mode = self.config.action_mode
        kwargs = dict(self.algo_kwargs.get("policy_kwargs") or {})
        act = action_type(mode)
        if act.residual or kwargs.get("action_mode") not in (None, mode):
            kwargs["action_mode"] = mode
        std = kwargs.get("control_log_std")
        dims = act.space(max(self.config.scenario.lanes, 2)).shape[0] - 2 * act.hierarchical
        if std is not None and len(std) != dims:
            raise ConfigError(
                f"policy_kwargs: control_log_std has {len(std)} values, action_mode {mode} has "
                f"{dims} control commands; pass -params 'policy_kwargs:{{control_log_std: "
                "null}' (or one value per command)"
            )
        # the env's layout, given: its size alone misreads a mixture's
        kwargs["observation_layout"] = self.config.layout.to_dict()
        self.algo_kwargs = {**self.algo_kwargs, "policy_kwargs": kwargs}

    def _make_env(self):
        vec = make_vec_env(
            self.config, n_envs=self.n_envs, n_cpus=self.n_envs if self.n_envs > 1 else 0
        )
        # one file per (re)start: SB3's monitor writer truncates an existing file
        name = (
            "monitor.csv" if self.state is None else f"resume{self.state['timesteps']}.monitor.csv"
        )
        # a mixture's episodes also say their variant, so its learning can be read per variant
        keys = ("t_emv", "collided") + (("variant",) if self.config.mixture else ())
        return VecMonitor(vec, filename=str(self.run_dir / name), info_keywords=keys)

    def _build_model(self, env) -> Any:
        """A new model, or the one of the last checkpoint (and its replay buffer)."""
        cls = ALGORITHMS[self.algo]
        tb = str(self.run_dir / "tb")
        if self.state is None:
            try:
                return cls(
                    self.run["policy"],
                    env,
                    seed=self.seed,
                    tensorboard_log=tb,
                    verbose=self.verbose,
                    device=self.device,
                    **self.algo_kwargs,
                )
            except TypeError as err:  # an unknown or ill-typed hyperparameter
                raise ConfigError(f"hyperparams: {self.algo}: {err}") from None
        model, ckpt = self._load_checkpoint(cls, env, tb)
        replay = self.run_dir / "checkpoints" / REPLAY_FILE
        if hasattr(model, "load_replay_buffer") and replay.exists():
            try:
                model.load_replay_buffer(replay)
            except (OSError, ValueError, KeyError) as err:
                print(f"resume: {err}; continuing with an empty replay buffer", file=sys.stderr)
        if self.verbose:
            print(f"resuming {ckpt} at {model.num_timesteps} timesteps")
        return model

    def _warm_start(self, model, progress: bool) -> None:
        """``pretrain``: clone the rule into the actor, fit the critic (``training.pretrain``);
        the statistics go to ``pretrain.json``."""
        stats = pretrain(model, self.pretrain, self.config.scenario, progress)
        (self.run_dir / "pretrain.json").write_text(json.dumps(stats, indent=1))
        if self.verbose:
            shown = ", ".join(f"{k.split('/')[1]} {v:.3g}" for k, v in stats.items())
            print(f"warm start from {self.pretrain.rule}: {shown}")

    def _checkpoints(self) -> list[Path]:
        """The run's checkpoints, the one ``run_state.json`` names first, then the others
        newest first."""
        folder = self.run_dir / "checkpoints"

        def steps(path: Path) -> int:
            middle = path.name[len("model_") : -len("_steps.zip")]
            return int(middle) if middle.isdigit() else -1

        named = folder / self.state["checkpoint"]
        others = sorted(folder.glob("model_*_steps.zip"), key=steps, reverse=True)
        return [named] + [p for p in others if p != named]

    def _load_checkpoint(self, cls: type, env, tb: str) -> tuple[Any, Path]:
        """(model, its file) of the newest checkpoint that loads; says which it skipped.

        A checkpoint the weights-only loader refuses stops the resume (every other one
        was written the same way); one that does not load (truncated, or its spaces do
        not fit the run's env) is skipped for the next older one.
        """
        from sb3_corridor.algos.registry import load_model
        from sb3_corridor.algos.safe_load import UnsafeModelError

        failures = []
        for ckpt in self._checkpoints():
            if not ckpt.exists():
                failures.append(f"{ckpt.name} is missing")
                continue
            try:
                model = load_model(
                    ckpt,
                    allow_pickle=self.allow_pickle,
                    overrides=self.algo_kwargs,
                    algo_class=cls,
                    env=env,
                    tensorboard_log=tb,
                    device=self.device,
                )
            except UnsafeModelError as err:
                raise ConfigError(f"resume: {err}") from None
            except ValueError as err:
                failures.append(str(err).removeprefix("policy: "))
                continue
            if failures:
                print(
                    f"resume: skipped {'; '.join(failures)}; resuming from {ckpt.name}",
                    file=sys.stderr,
                )
            return model, ckpt
        raise ConfigError(f"resume: no checkpoint of {self.run_dir} loads ({'; '.join(failures)})")

    @classmethod
    def resume(
        cls,
        run_dir: str | Path,
        n_timesteps: float | None = None,
        verbose: int = 1,
        algo: str | None = None,
        allow_pickle: bool = False,
    ) -> TrainingRun:
        """The run in ``run_dir``, continued from its last checkpoint with the settings of
        its ``config.yml`` (``n_timesteps``: a new budget; ``algo``: the algorithm the
        caller expects, a ``ConfigError`` if the run is another's)."""
        run_dir = Path(run_dir)
        saved_algo, seed, run, algo_kwargs = saved_settings(run_dir)
        if algo not in (None, saved_algo):
            raise ConfigError(f"resume: {run_dir} is a {saved_algo} run, not {algo}")
        algo = saved_algo
        if n_timesteps is not None:
            run["n_timesteps"] = n_timesteps
        return cls(
            algo,
            run,
            algo_kwargs,
            run_dir,
            seed=seed,
            resume=True,
            verbose=verbose,
            allow_pickle=allow_pickle,
        )

    def train(self, progress_bar: bool = True, on_evaluation=None) -> Any:
        """Train to the budget (continuing a resumed run); returns the model.

        :param on_evaluation: ``PeriodicEvaluation``'s ``on_result`` (``False`` stops)
        """
        self.run_dir.parent.mkdir(parents=True, exist_ok=True)
        try:  # atomic: of two processes given the same new folder, one creates it
            self.run_dir.mkdir()
            created = True
        except FileExistsError:
            created = False
        if self.state is None:
            save_config(
                self.run_dir,
                {
                    "algo": self.algo,
                    "seed": self.seed,
                    **self.run,
                    "algo_kwargs": self.algo_kwargs,
                    "env": self.config.to_dict(),
                    "eval_env": self.eval_config.to_dict(),
                },
            )
        set_random_seed(self.seed)
        if self.run.get("num_threads"):
            # small networks updated between env steps (QMIX) lose to thread contention
            # with the simulation processes: python -m sb3_corridor.benchmark threads
            configure_threads(int(self.run["num_threads"]))
        if self.verbose:
            print(f"torch threads: {th.get_num_threads()}")
        env = None
        try:
            env = self._make_env()
            model = self._build_model(env)
            if self.pretrain is not None and self.state is None:
                self._warm_start(model, progress_bar)
        except BaseException:
            if env is not None:  # else the simulation processes keep the interpreter alive
                env.close()
            if created:  # a run that never started leaves no numbered folder behind
                shutil.rmtree(self.run_dir, ignore_errors=True)
            raise
        state = self.state or {}
        callbacks: list[Any] = [ThreadShare(verbose=self.verbose)]  # no-op for a fixed count
        curriculum = None
        if self.stages:
            curriculum = CurriculumCallback(
                self.stages,
                self.config.schedule_file,
                self.total,
                slots_per_env=self.config.agent_slots,
                episodes=state.get("episodes", 0),
                verbose=self.verbose,
            )
            callbacks.append(curriculum)
        evaluation = PeriodicEvaluation(
            self.eval_config,
            self.eval_seeds,
            self.eval_freq,
            str(self.run_dir),
            n_jobs=1,
            best_score=state.get("best_score", float("inf")),
            verbose=self.verbose,
            on_result=on_evaluation,
        )
        self.evaluation = evaluation
        callbacks.append(evaluation)

        def extra_state() -> dict[str, Any]:
            out: dict[str, Any] = {"best_score": evaluation.best_score}
            if curriculum is not None:
                out.update(curriculum.state())
            return out

        callbacks.append(ResumableCheckpoint(self.run_dir, self.save_freq, extra_state))
        remaining = self.total - model.num_timesteps
        try:
            if remaining > 0:
                model.learn(
                    total_timesteps=remaining,
                    callback=callbacks,
                    reset_num_timesteps=self.state is None,
                    tb_log_name=self.algo,
                    progress_bar=progress_bar,
                )
            if not (self.run_dir / "best_model.zip").exists():
                evaluation.init_callback(model)
                evaluation.evaluate()
            model.save(self.run_dir / "final_model.zip")
        finally:
            env.close()
        return model
