"""The tuning objective: a short training run, scored by its periodic evaluation.

The score is the evaluation's (``callbacks.evaluation``): mean T_EMV on the fixed eval
seeds plus ``time_limit`` x collision rate, so a trial never wins by colliding. Every
evaluation is reported to the trial; the pruner may stop the run there. With a
``time_budget`` a trial also stops at its first evaluation after that much wall clock
(training and evaluations, ``wall_s``): the study then compares what each configuration
reaches in the same minutes, the speed that matters here, not in the same agent-steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna

from sb3_corridor.envs.reward import RewardWeights
from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.training.run import TrainingRun
from sb3_corridor.training.settings import build_settings
from sb3_corridor.tuning.samplers import SAMPLERS, with_shaping


@dataclass(frozen=True)
class TuneSettings:
    """What every trial of a study shares (picklable: it travels to worker processes)."""

    algo: str
    study_dir: str
    n_timesteps: int
    eval_freq: int
    eval_episodes: int
    preset: str | None = None
    conf_file: str | None = None
    scenario: str = DEFAULT_SCENARIO
    n_envs: int | None = None
    device: str | None = None  # torch device of each trial (None: the yml's, else cpu)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    time_budget: float | None = None  # [s] of wall clock per trial; None: n_timesteps only


CONFIG_ERROR = "config_error"  # user attribute of a trial that failed on its configuration


def trial_run(
    settings: TuneSettings,
    number: int,
    sampled_algo: dict[str, Any] | None = None,
    sampled_env: dict[str, Any] | None = None,
) -> TrainingRun:
    """The training run of trial ``number`` (nothing starts: ``train`` does); with no
    sampled values, the study's fixed settings alone (checked before any trial runs).

    :raises ConfigError: a preset, env option or hyperparameter that is not valid
    """
    run = build_settings(
        settings.algo,
        settings.preset,
        settings.scenario,
        conf_file=settings.conf_file,
        seed=settings.seed + number,
        algo_overrides=sampled_algo or {},
        run_overrides={
            "n_timesteps": settings.n_timesteps,
            "save_freq": settings.eval_freq,
            "n_envs": settings.n_envs or None,
            "device": settings.device,
        },
        # every trial is scored on the same validation episodes (the study's seed's)
        eval_overrides={
            "freq": settings.eval_freq,
            "episodes": settings.eval_episodes,
            "seed": settings.seed,
        },
        env_kwargs={**settings.env_kwargs, **(sampled_env or {})},
    )
    return TrainingRun(run, Path(settings.study_dir) / f"trial_{number}", verbose=0)


def preset_weights(settings: TuneSettings) -> tuple[dict[str, Any], RewardWeights]:
    """The algorithm kwargs and reward weights of the study's preset (with its env options)."""
    preset = build_settings(
        settings.algo, settings.preset, settings.scenario, conf_file=settings.conf_file,
        env_kwargs=settings.env_kwargs,
    )  # fmt: skip
    return preset.hyperparams, preset.env.reward_weights


def preset_shaping(settings: TuneSettings) -> float:
    """The ``path_shaping`` weight of the study's preset (with its env options)."""
    return preset_weights(settings)[1].path_shaping


def baseline_trial(settings: TuneSettings) -> tuple[dict[str, Any], list[str]]:
    """The study's first trial: the preset's own parameters (``samplers.preset_params``)."""
    from sb3_corridor.tuning.samplers import preset_params

    return preset_params(settings.algo, *preset_weights(settings))


def objective(trial: optuna.Trial, settings: TuneSettings) -> float:
    """Train with the trial's hyperparameters; returns the best evaluation score.

    A configuration error (a sampled value the env or the algorithm refuses) is kept on
    the trial (user attribute ``config_error``) before it fails, so the study's caller can
    tell it from a crash and exit non-zero.
    """
    sampled_algo, sampled_env = SAMPLERS[settings.algo](trial)
    sampled_env = with_shaping(trial, sampled_env, preset_shaping(settings))
    pruned = False
    budget = settings.time_budget

    def report(entry: dict[str, Any]) -> bool:
        nonlocal pruned
        trial.report(entry["score"], entry["timesteps"])
        pruned = trial.should_prune()
        out_of_time = budget is not None and entry.get("wall_s", 0.0) >= budget
        return not (pruned or out_of_time)

    try:
        training = trial_run(settings, trial.number, sampled_algo, sampled_env)
        training.train(progress_bar=False, on_evaluation=report)
    except ConfigError as err:
        trial.set_user_attr(CONFIG_ERROR, str(err))
        raise
    if pruned:
        raise optuna.TrialPruned()
    return float(training.evaluation.best_score)
