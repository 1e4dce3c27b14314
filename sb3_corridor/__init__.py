"""sb3_corridor: connected vehicles opening a corridor for an emergency vehicle.

Layers (dependencies point one way): ``sim`` (SUMO) <- ``envs`` (PettingZoo) <-
``baselines`` / ``evaluation``. Heavy dependencies are imported lazily by the layer that
needs them, so ``import sb3_corridor`` is cheap.
"""

__version__ = "0.1.0"
