"""Write a study's best trial as a zoo-style ``tuned`` block of ``hyperparams/<algo>.yml``."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import optuna
import yaml

from sb3_corridor.tuning.samplers import params_to_hyperparams


def best_block(
    algo: str, study: optuna.Study, base: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The best trial's hyperparameters as a hyperparams block over ``base`` (the preset
    block the trials started from), so ``--preset tuned`` trains what was tuned."""
    try:
        best = study.best_trial
    except ValueError:
        raise ValueError(f"export: study {study.study_name!r} has no completed trial") from None
    algo_kwargs, env_kwargs = params_to_hyperparams(algo, best.params)
    base = dict(base or {})
    return {**base, **algo_kwargs, "env_kwargs": {**base.get("env_kwargs", {}), **env_kwargs}}


def export_block(
    path: str | Path, block: dict[str, Any], comment: str, name: str = "tuned"
) -> Path:
    """Add (or replace) the top-level ``name`` block of a zoo YAML file, keeping the rest
    of the file (comments included) as it is; ``--preset tuned`` then applies it."""
    path = Path(path)
    text = path.read_text() if path.exists() else "default: {}\n"
    # drop an existing block: its key line, its comment lines and everything indented
    text = re.sub(rf"(?ms)^(# [^\n]*\n)*{re.escape(name)}:.*?(?=^\S|\Z)", "", text).rstrip()
    dumped = yaml.safe_dump({name: block}, sort_keys=False, default_flow_style=None)
    text += f"\n\n# {comment}\n{dumped}"
    path.write_text(text)
    yaml.safe_load(path.read_text())  # still valid YAML
    return path
