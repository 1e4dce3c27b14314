"""A run folder's ``config.yml``: where it is and how it is read (YAML only, no torch).

``training.settings.RunSettings.to_config`` writes it; every reader of a run folder goes
through :func:`read_run_config` (``--resume`` and ``RunSettings.from_config``,
``SavedModel``, the returns of a run, the experiments' method and quality tables), so a
missing or broken file is the same one-line ``ConfigError`` everywhere.

What the file holds (top level): ``algo``, ``seed``, the run settings as merged from the
preset and the overrides (``training.hyperparams.RUN_KEYS``: ``scenario``, ``policy``,
``n_timesteps``, ``env_kwargs``, ``curriculum``, ``eval``, ...), ``hyperparams`` (the
algorithm's keyword arguments as merged), ``algo_kwargs`` (the same with the policy's
fitted to the env: what the model was built with), and what they resolved to:
``env`` and ``eval_env`` (``EnvConfig.to_dict``) and ``stages`` (the curriculum).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from sb3_corridor.sim.config import ConfigError

CONFIG_FILE = "config.yml"


def config_path(run: str | Path) -> Path:
    """``config.yml`` of a run folder, or ``run`` itself when it names a file."""
    run = Path(run)
    return run if run.suffix in (".yml", ".yaml") else run / CONFIG_FILE


def read_run_config(run: str | Path) -> dict[str, Any]:
    """The contents of a run's ``config.yml`` (a folder or the file); a ``ConfigError``
    naming the file when it is missing, unreadable or not a mapping."""
    path = config_path(run)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config: {path} does not exist") from None
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"config: {path} cannot be read: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config: {path} is not a mapping of settings")
    return data


def write_run_config(run_dir: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as ``run_dir``'s ``config.yml`` (the folder is created)."""
    path = Path(run_dir) / CONFIG_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
