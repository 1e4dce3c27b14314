"""Files shipped inside the package: hyperparameter presets and scenario configs.

Installed from a wheel, the package has no repository around it; these folders travel
with it as package data (``setup.cfg``), found with ``importlib.resources``. The
repository root links to them (``hyperparams/``, ``zoo_configs/``), so the rl-zoo
paths in the docs work from a checkout too.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

HYPERPARAMS_DIR = Path(str(files("sb3_corridor") / "hyperparams"))
ZOO_CONFIGS_DIR = Path(str(files("sb3_corridor") / "zoo_configs"))


def zoo_config(name_or_path: str) -> Path:
    """A scenario config by path, or a shipped one by name (``simple``, ``simple.yml``,
    ``zoo_configs/simple.yml``, from any directory); any other path is taken as given."""
    path = Path(name_or_path)
    if path.exists() or path.parent not in (Path("."), Path("zoo_configs")):
        return path
    shipped = ZOO_CONFIGS_DIR / (path.name if path.suffix else f"{path.name}.yml")
    return shipped if shipped.exists() else path
