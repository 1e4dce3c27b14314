"""Hyperparameter samplers, rl-zoo3 style: a trial -> algorithm kwargs and env kwargs.

rl-zoo3's ``sample_ppo_params`` draws the PPO arguments; its Optuna path never draws env
arguments, so the five reward weights of the paper (Sec. III-D) are sampled here too, each
log-uniformly within a factor 5 of the paper's value. ``time_penalty`` is kept from the
preset (it only shifts every step's reward). A preset with the per-slot ``path_shaping``
term (the maneuver design on ``congested``) keeps it, its weight sampled within a factor 5
of the preset's (:func:`with_shaping`): the five weights alone would set it to 0.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna

from sb3_corridor.envs.reward import TERMS, RewardWeights

Sampled = tuple[dict[str, Any], dict[str, Any]]  # (algo kwargs, env kwargs)


def sample_reward_weights(trial: optuna.Trial) -> list[float]:
    """The 5 reward weights, log-uniform in [w / 5, 5 w] around the paper's."""
    default = RewardWeights()
    return [
        trial.suggest_float(f"w_{n}", getattr(default, n) / 5, getattr(default, n) * 5, log=True)
        for n in TERMS
    ]


def with_shaping(trial: optuna.Trial, env: dict[str, Any], preset_shaping: float) -> dict[str, Any]:
    """``env`` with its five sampled reward weights as a mapping and, when the preset has
    a ``path_shaping`` weight (> 0), that weight sampled log-uniform in [w / 5, 5 w]."""
    weights = env.get("reward_weights")
    if weights is None:
        return env
    named = dict(zip(TERMS, weights, strict=True))
    if preset_shaping > 0:
        named["path_shaping"] = trial.suggest_float(
            "w_path_shaping", preset_shaping / 5, preset_shaping * 5, log=True
        )
    return {**env, "reward_weights": named}


def _on_policy(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 3e-5, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98, 1.0]),
    }


def sample_mappo_params(trial: optuna.Trial) -> Sampled:
    """MAPPO: PPO's main arguments (zoo ranges, trimmed) + the critic learning rate."""
    algo = _on_policy(trial)
    algo.update(
        critic_learning_rate=trial.suggest_float("critic_learning_rate", 1e-4, 3e-3, log=True),
        n_epochs=trial.suggest_categorical("n_epochs", [3, 5, 10]),
        clip_range=trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        ent_coef=trial.suggest_float("ent_coef", 1e-4, 5e-2, log=True),
    )
    return algo, {"reward_weights": sample_reward_weights(trial)}


def sample_trpo_params(trial: optuna.Trial) -> Sampled:
    """TRPO: the critic learning rate, GAE and the KL target."""
    algo = _on_policy(trial)
    algo["target_kl"] = trial.suggest_categorical("target_kl", [0.005, 0.01, 0.02, 0.05])
    return algo, {"reward_weights": sample_reward_weights(trial)}


def sample_maac_params(trial: optuna.Trial) -> Sampled:
    """MAAC: learning rate, rollout length, entropy."""
    algo = _on_policy(trial)
    algo.update(
        n_steps=trial.suggest_categorical("n_steps", [16, 32, 64]),
        ent_coef=trial.suggest_float("ent_coef", 1e-4, 5e-2, log=True),
    )
    return algo, {"reward_weights": sample_reward_weights(trial)}


def sample_qmix_params(trial: optuna.Trial) -> Sampled:
    """QMIX: learning rate, batch, target update, exploration."""
    algo = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "batch_size": trial.suggest_categorical("batch_size", [16, 32, 64]),
        "target_update_interval": trial.suggest_categorical(
            "target_update_interval", [5_000, 20_000, 50_000]
        ),
        "exploration_fraction": trial.suggest_float("exploration_fraction", 0.1, 0.5),
    }
    return algo, {"reward_weights": sample_reward_weights(trial)}


SAMPLERS: dict[str, Callable[[optuna.Trial], Sampled]] = {
    "mappo": sample_mappo_params,
    "trpo": sample_trpo_params,
    "maac": sample_maac_params,
    "qmix": sample_qmix_params,
}


class _PresetTrial:
    """Answers a sampler's suggestions with a preset's own values (hand-written: Optuna's
    ``FixedTrial`` needs the parameter names up front, which only the sampler knows);
    a value the search space does not hold is listed in ``outside``."""

    def __init__(self, values: dict[str, Any]) -> None:
        self.values, self.params, self.outside = values, {}, []

    def suggest_float(self, name: str, low: float, high: float, **_: Any) -> float:
        value = self.values.get(name)
        if not isinstance(value, (int, float)) or not low <= value <= high:
            self.outside.append(f"{name}={value!r}")
            value = low
        self.params[name] = float(value)
        return float(value)

    def suggest_categorical(self, name: str, choices: Any) -> Any:
        value = self.values.get(name)
        if value not in choices:
            self.outside.append(f"{name}={value!r}")
            value = choices[0]
        self.params[name] = value
        return value


def preset_params(
    algo: str, algo_kwargs: dict[str, Any], weights: RewardWeights
) -> tuple[dict[str, Any], list[str]]:
    """The trial parameters that reproduce a preset (its algorithm kwargs and reward
    weights), and the ones the search space cannot hold (then the preset is not a trial
    of the study): what ``tune`` enqueues as the study's first trial, its baseline."""
    values = {**algo_kwargs, **{f"w_{n}": getattr(weights, n) for n in (*TERMS, "path_shaping")}}
    trial = _PresetTrial(values)
    _, env = SAMPLERS[algo](trial)  # type: ignore[arg-type]
    with_shaping(trial, env, weights.path_shaping)  # type: ignore[arg-type]
    return trial.params, trial.outside


def params_to_hyperparams(algo: str, params: dict[str, Any]) -> Sampled:
    """Rebuild (algo kwargs, env kwargs) from a finished trial's ``params``."""
    trial = optuna.trial.FixedTrial(params)
    algo_kwargs, env = SAMPLERS[algo](trial)
    return algo_kwargs, with_shaping(trial, env, float(params.get("w_path_shaping", 0.0)))
