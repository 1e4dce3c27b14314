"""Algorithms by CLI name, and loading a saved model without knowing its algorithm."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_corridor import algos
from sb3_corridor.algos import ALGORITHM_CLASSES
from sb3_corridor.algos.maac import MAAC
from sb3_corridor.algos.mappo import MAPPO
from sb3_corridor.algos.qmix import QMIX

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    name: getattr(algos, cls) for name, (_, cls) in ALGORITHM_CLASSES.items()
}
# policy modules whose models need their own algorithm class to load and predict;
# CorridorPolicy models (MAPPO, TRPO) are PPO models for loading purposes
_BY_POLICY_MODULE = {"sb3_corridor.policies.maac": MAAC, "sb3_corridor.algos.qmix.policy": QMIX}


def model_class(path: str | Path) -> type[BaseAlgorithm]:
    """The class to load the SB3 zip at ``path`` with (read from its policy class)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        raise ValueError(f"policy: {path} is not a saved SB3 model ({err})") from None
    module = (data.get("policy_class") or {}).get("__module__", "")
    return _BY_POLICY_MODULE.get(module, MAPPO)


def load_model(path: str | Path, device: str = "cpu", **kwargs: Any) -> BaseAlgorithm:
    """Load any model trained by ``python -m sb3_corridor.train``."""
    return model_class(path).load(path, device=device, **kwargs)


def is_recurrent(model: BaseAlgorithm) -> bool:
    """Whether ``predict`` needs the LSTM state carried between steps."""
    return isinstance(model, MAAC)
