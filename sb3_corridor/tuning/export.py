"""Write a study's best trial as a zoo-style ``tuned`` block of ``hyperparams/<algo>.yml``."""

from __future__ import annotations

import os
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


def _without_block(text: str, name: str) -> str:
    """``text`` minus the top-level ``name:`` block (its key line, indented or blank lines
    and comments up to the next top-level key; comments right above that key stay) and
    minus the ``# best trial ...`` line an earlier export put above it."""
    lines = text.splitlines()
    out: list[str] = []
    k = 0
    while k < len(lines):
        line = lines[k]
        if line.split(":", 1)[0].strip("'\"") == name and not line[:1].isspace():
            if out and out[-1].startswith("# best trial"):
                out.pop()
            k += 1
            block: list[str] = []
            while k < len(lines) and (not lines[k].strip() or lines[k][:1] in (" ", "\t", "#")):
                block.append(lines[k])
                k += 1
            if k < len(lines):  # keep the comments that introduce the next key
                while block and block[-1].startswith("#"):
                    out_tail = block.pop()
                    lines.insert(k, out_tail)
            continue
        out.append(line)
        k += 1
    return "\n".join(out).rstrip()


def export_block(
    path: str | Path, block: dict[str, Any], comment: str, name: str = "tuned"
) -> Path:
    """Add (or replace) the top-level ``name`` block of a zoo YAML file, keeping the rest
    of the file (comments included); ``--preset tuned`` then applies it. The new text is
    checked (it must load and hold exactly ``block`` under ``name``) before it replaces
    the file, through a temporary file and a rename."""
    path = Path(path)
    text = path.read_text() if path.exists() else "default: {}\n"
    dumped = yaml.safe_dump({name: block}, sort_keys=False, default_flow_style=None)
    new = f"{_without_block(text, name)}\n\n# {comment}\n{dumped}"
    loaded = yaml.safe_load(new)
    if not isinstance(loaded, dict) or loaded.get(name) != block or "default" not in loaded:
        raise ValueError(f"export: could not write a valid {name!r} block into {path}")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(new)
    os.replace(tmp, path)
    return path
