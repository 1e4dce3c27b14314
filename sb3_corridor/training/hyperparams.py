"""Read ``hyperparams/<algo>.yml`` (zoo style) and merge default <- preset <- overrides.

For a scenario other than ``paper`` (``--scenario congested``) the blocks are ``default``
<- ``<scenario>`` <- ``<scenario>-<preset>``: a scenario brings its own curriculum,
evaluation range and presets, since the paper presets' vehicle counts do not fit it.

A file with ``shared_with: <other>`` takes its run settings (``RUN_KEYS``: budget,
simulations, curriculum, evaluation, env options, checkpoints) from ``<other>.yml``'s
block of the same name (its ``default`` if it has none), then applies its own blocks on
top: baselines train under the same conditions as the method without copying them.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from sb3_corridor.resources import HYPERPARAMS_DIR
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.training.algo_kwargs import check_algo_kwargs

RUN_KEYS = {
    "scenario",
    "policy",
    "n_timesteps",
    "n_envs",
    "env_kwargs",
    "curriculum",
    "eval",
    "save_freq",
    "num_threads",  # torch threads of the trainer process (compute, not a training condition)
    "device",  # torch device of the policy: auto | cpu | cuda[:N] (sb3_corridor.device)
    "pretrain",  # warm start from a rule before RL (training.pretrain)
    "worker_restarts",  # dead simulation processes restarted: {limit, window_s} (envs.vec)
}


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def block_names(preset: str | None, scenario: str = "paper") -> list[str]:
    """The blocks merged over ``default``, in order, for ``preset`` on ``scenario``.

    A variant of the ``congested`` family (``congested-incident``, ``congested-heavy``)
    trains on the family's blocks (``congested``, ``congested-<preset>``); its own blocks
    (``<scenario>``, ``<scenario>-<preset>``) follow where the file has them
    (:func:`load_hyperparams` leaves out the ones it lacks).
    """
    if scenario == "paper":
        return [preset] if preset else []
    family = "congested" if scenario.startswith("congested-") else scenario
    names = [family, f"{family}-{preset}"] if preset else [family]
    if family != scenario:
        names += [scenario, f"{scenario}-{preset}"] if preset else [scenario]
    return names


def load_hyperparams(
    algo: str, preset: str | None = None, conf_file: str | None = None, scenario: str = "paper"
) -> dict[str, Any]:
    """The merged hyperparameters of ``algo`` for ``preset`` (``None``: ``default`` only)
    on ``scenario``."""
    path = Path(conf_file) if conf_file else HYPERPARAMS_DIR / f"{algo}.yml"
    blocks = _read(path)
    names = block_names(preset, scenario)
    family = len(block_names(preset, "congested" if scenario != "paper" else "paper"))
    # a variant's own blocks are optional; the family's are not
    names = names[:family] + [n for n in names[family:] if n in blocks]
    shared = blocks.get("shared_with")
    if shared:
        base_path = path.with_name(f"{shared}.yml")
        base_blocks = _read(base_path)
        # a block only this file has (e.g. 'tuned') runs on the base file's other blocks
        base = _block(base_blocks, [n for n in names if n in base_blocks], base_path)
        own = _block(blocks, [n for n in names if n in blocks or n not in base_blocks], path)
        return _merge({k: v for k, v in base.items() if k in RUN_KEYS}, own)
    return _block(blocks, names, path)


def preset_block(algo: str, preset: str | None, conf_file: str | None = None) -> dict[str, Any]:
    """The raw ``preset`` block of the algorithm's file (``{}`` for none)."""
    if not preset:
        return {}
    path = Path(conf_file) if conf_file else HYPERPARAMS_DIR / f"{algo}.yml"
    return copy.deepcopy(_read(path).get(preset) or {})


def _read(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise ConfigError(f"conf-file: {path} does not exist")
    try:
        blocks = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"conf-file: {path} is not valid YAML: {err}") from None
    if "default" not in blocks:
        raise ConfigError(f"conf-file: {path} has no 'default' block")
    return blocks


def _block(blocks: dict[str, Any], names: list[str], path: Path) -> dict[str, Any]:
    params = blocks["default"]
    for name in names:
        if name not in blocks:
            raise ConfigError(
                f"preset: {name!r} is not a block of {path}; "
                f"choose from {sorted(k for k in blocks if k not in ('default', 'shared_with'))}"
            )
        params = _merge(params, blocks[name])
    return params


def split_params(params: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run settings, algorithm keyword arguments)."""
    run = {k: v for k, v in params.items() if k in RUN_KEYS}
    algo = {k: v for k, v in params.items() if k not in RUN_KEYS}
    return run, algo


def merged_settings(
    algo: str,
    preset: str | None,
    conf_file: str | None,
    scenario: str,
    algo_overrides: dict[str, Any] | None = None,
    run_overrides: dict[str, Any] | None = None,
    eval_overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run settings, algorithm kwargs) of a new run: the yml blocks of ``preset`` and
    ``scenario``, then the overrides (``None`` values are ignored). The one place presets
    are merged with what a user (``train``) or a sampler (``tune``) asks for; called by
    ``training.settings.build_settings``, which resolves the result.

    :param algo_overrides: algorithm keyword arguments (``-params``, sampled values); a
        run setting among them is a ``ConfigError``; a mapping (``policy_kwargs``) is
        merged into the preset's key by key, as the yml blocks merge (``-params
        'policy_kwargs:{corridor_update: option}'`` keeps the preset's other policy kwargs)
    :param run_overrides: run settings (``n_timesteps``, ``n_envs``, ``policy``, ...)
    :param eval_overrides: periodic evaluation settings (``freq``, ``episodes``)
    :param env_kwargs: env options over the preset's ``env_kwargs``
    """
    run, algo_kwargs = split_params(load_hyperparams(algo, preset, conf_file, scenario))
    run["scenario"] = scenario
    for key, value in (algo_overrides or {}).items():
        if key in run:
            raise ConfigError(f"hyperparams: {key!r} is a run setting; use its own flag")
        algo_kwargs[key] = _merge({key: algo_kwargs.get(key)}, {key: value})[key]
    run.update({k: v for k, v in (run_overrides or {}).items() if v is not None})
    given = {k: v for k, v in (eval_overrides or {}).items() if v is not None}
    run["eval"] = {**(run.get("eval") or {}), **given}
    run["env_kwargs"] = {**(run.get("env_kwargs") or {}), **(env_kwargs or {})}
    check_algo_kwargs(algo, algo_kwargs)
    return run, algo_kwargs
