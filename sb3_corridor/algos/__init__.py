"""Multi-agent algorithms on SB3: MAPPO (PPO), MAAC (recurrent actor-critic), QMIX, TRPO.

``ALGORITHM_CLASSES`` is the one list of algorithms by CLI name. The classes are imported
on first access (PEP 562 ``__getattr__``), so that the CLIs can validate ``--algo`` and
print their help without importing torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

ALGORITHM_CLASSES: dict[str, tuple[str, str]] = {  # CLI name -> (module, class)
    "mappo": ("sb3_corridor.algos.mappo", "MAPPO"),
    "maac": ("sb3_corridor.algos.maac", "MAAC"),
    "qmix": ("sb3_corridor.algos.qmix", "QMIX"),
    "trpo": ("sb3_corridor.algos.trpo", "TRPO"),
}
ALGORITHM_NAMES = tuple(ALGORITHM_CLASSES)
__all__ = ["ALGORITHM_CLASSES", "ALGORITHM_NAMES", "MAAC", "MAPPO", "QMIX", "TRPO"]


def __getattr__(name: str) -> Any:
    for module, cls in ALGORITHM_CLASSES.values():
        if cls == name:
            return getattr(import_module(module), cls)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
