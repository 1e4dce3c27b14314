"""Action spaces of the corridor env (``EnvConfig.action_mode``).

``control`` (default): ``Box([-4, -1], [4, 1])`` = [acceleration m/s^2, lane command] per
CV, for flat policies.

``hierarchical``: ``Box([0, 0, -4, -1], [3, lanes - 1, 4, 1])`` = [strategy, corridor
lane, acceleration, lane command] for the hierarchical planner + controller. The first
two entries are integers written as floats (SB3 has no hybrid action space; its clipping
to the Box bounds leaves in-range integers untouched). They are read only on the
planner's decision steps (every ``planner_interval`` env steps) and held by the env in
between; the observation's ``decision`` / ``strategy`` / ``corridor`` fields tell a
stateless policy which step it is and what is held. They do not drive SUMO: only the
acceleration and lane command do, exactly as in control mode.

The strategies are the paper's (Sec. III-C): 0 aggressive yield, 1 normal yield, 2 hold
position, 3 accelerate; their meaning is learned through the controller, which is
conditioned on them.

``yield``: ``Discrete(2)``, the binary action of the MAAC / DQJL baseline: 0 keep going,
1 yield, executed by the rule maneuvers of ``envs.maneuvers`` (the same ones the rule
heuristic uses).

``discrete``: ``Discrete(15)`` = 5 acceleration levels (``DISCRETE_ACCELS``) x 3 lane
commands (right, keep, left), index ``5 * lane + accel``, for value-based baselines
(QMIX); "discrete acceleration levels" as the paper's related work describes.
"""

from __future__ import annotations

import gymnasium
import numpy as np

ACCEL_LIMIT = 4.0  # [m/s^2] command range of the acceleration action
STRATEGIES = ("aggressive_yield", "normal_yield", "hold", "accelerate")
ACTION_MODES = ("control", "hierarchical", "yield", "discrete")
DISCRETE_MODES = ("yield", "discrete")
DISCRETE_ACCELS = (-3.0, -1.5, 0.0, 1.5, 3.0)
DISCRETE_LANES = (-1.0, 0.0, 1.0)


def make_action_space(mode: str, lanes: int) -> gymnasium.spaces.Space:
    """The per-agent action space of ``mode`` on a road with ``lanes`` lanes."""
    control_low = [-ACCEL_LIMIT, -1.0]
    if mode == "control":
        low, high = control_low, [ACCEL_LIMIT, 1.0]
    elif mode == "hierarchical":
        low = [0.0, 0.0, *control_low]
        high = [float(len(STRATEGIES) - 1), float(lanes - 1), ACCEL_LIMIT, 1.0]
    elif mode == "yield":
        return gymnasium.spaces.Discrete(2)
    elif mode == "discrete":
        return gymnasium.spaces.Discrete(len(DISCRETE_ACCELS) * len(DISCRETE_LANES))
    else:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")
    return gymnasium.spaces.Box(np.array(low, np.float32), np.array(high, np.float32))


def discrete_commands(actions: np.ndarray) -> np.ndarray:
    """[accel, lane command] (n, 2) of ``discrete``-mode action indices (n,)."""
    idx = np.asarray(actions, dtype=int)
    lane, accel = np.divmod(idx, len(DISCRETE_ACCELS))
    return np.stack([np.asarray(DISCRETE_ACCELS)[accel], np.asarray(DISCRETE_LANES)[lane]], axis=1)


def action_mode_of_space(space: gymnasium.spaces.Space) -> str:
    """The action mode whose space ``space`` is (the inverse of :func:`make_action_space`)."""
    if isinstance(space, gymnasium.spaces.Discrete):
        if space.n == 2:
            return "yield"
        if space.n == len(DISCRETE_ACCELS) * len(DISCRETE_LANES):
            return "discrete"
    elif isinstance(space, gymnasium.spaces.Box) and space.shape in ((2,), (4,)):
        return "hierarchical" if space.shape == (4,) else "control"
    raise ValueError(f"{space} is not an action space of the corridor env")
