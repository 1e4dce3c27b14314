"""One training run: env, model, callbacks, resume, from resolved ``RunSettings``.

Used by ``python -m sb3_corridor.train``, ``tune``'s trials and a grid's workers; the
settings come from ``training.settings`` (nothing here resolves or re-fits them).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import Any

import torch as th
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
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.run_config import write_run_config
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.threads import configure as configure_threads
from sb3_corridor.training.pretrain import pretrain
from sb3_corridor.training.settings import RunSettings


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


class TrainingRun:
    """Build (or resume) a run in ``run_dir`` from resolved settings.

    :param settings: what the run uses (``training.settings``: nothing here re-reads or
        re-fits it); the curriculum's schedule file goes into ``run_dir``
    :param run_dir: output folder
    :param resume: continue from ``run_dir``'s last checkpoint
    :param allow_pickle: load the checkpoint with SB3's own loader (runs code stored in
        the file); weights only otherwise
    """

    def __init__(
        self,
        settings: RunSettings,
        run_dir: str | Path,
        resume: bool = False,
        verbose: int = 1,
        allow_pickle: bool = False,
    ) -> None:
        self.settings = settings
        self.algo, self.run, self.algo_kwargs = settings.algo, settings.run, settings.algo_kwargs
        self.allow_pickle = allow_pickle
        self.run_dir, self.seed, self.verbose = Path(run_dir), settings.seed, verbose
        self.total = settings.n_timesteps
        self.device = settings.device
        self.state = read_state(self.run_dir) if resume else None
        if resume and self.state is None:
            raise ConfigError(f"resume: {self.run_dir} has no checkpoint to resume from")
        self.stages = settings.stages
        self.config = settings.env
        if self.stages:  # the envs read the stage's ranges from the run's own folder
            self.config = self.config.replace(schedule_file=str(self.run_dir / "curriculum.json"))
        self.pretrain = settings.pretrain
        self.eval_freq = settings.evaluation.freq
        self.eval_config = settings.evaluation.config
        self.eval_seeds = list(settings.evaluation.seeds)
        self.save_freq = settings.save_freq
        self.n_envs = settings.n_envs

    def _make_env(self):
        vec = make_vec_env(
            self.config,
            n_envs=self.n_envs,
            n_cpus=self.n_envs if self.n_envs > 1 else 0,
            restarts=self.settings.worker_restarts(),
        )
        self.vec = vec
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
                    self.settings.policy,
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
        settings = RunSettings.from_config(run_dir, n_timesteps)
        if algo not in (None, settings.algo):
            raise ConfigError(f"resume: {run_dir} is a {settings.algo} run, not {algo}")
        return cls(settings, run_dir, resume=True, verbose=verbose, allow_pickle=allow_pickle)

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
            write_run_config(self.run_dir, self.settings.to_config())
        set_random_seed(self.seed)
        if self.settings.num_threads:
            # small networks updated between env steps (QMIX) lose to thread contention
            # with the simulation processes: python -m sb3_corridor.benchmark threads
            configure_threads(self.settings.num_threads)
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

        restarted = int(state.get("worker_restarts", 0))  # before this (re)start

        def extra_state() -> dict[str, Any]:
            out: dict[str, Any] = {
                "best_score": evaluation.best_score,
                "worker_restarts": restarted + self.vec.restart_count,
            }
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
