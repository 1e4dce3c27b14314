"""Action spaces of the corridor env.

``action_mode="control"`` (default): ``Box([-4, -1], [4, 1])`` = [acceleration m/s^2,
lane command] per CV, for flat policies.

``action_mode="hierarchical"``: ``Box([0, 0, -4, -1], [3, lanes - 1, 4, 1])`` =
[strategy, corridor lane, acceleration, lane command] for the hierarchical planner +
controller. The first two entries are integers written as floats (SB3 has no hybrid
action space; its clipping to the Box bounds leaves in-range integers untouched). They
are read only on the planner's decision steps (every ``planner_interval`` env steps) and
held by the env in between; the observation's ``decision`` / ``strategy`` / ``corridor``
fields tell a stateless policy which step it is and what is held. They do not drive SUMO:
only the acceleration and lane command do, exactly as in control mode.

The strategies are the paper's (Sec. III-C): 0 aggressive yield, 1 normal yield, 2 hold
position, 3 accelerate; their meaning is learned through the controller, which is
conditioned on them.
"""

from __future__ import annotations

import gymnasium
import numpy as np

ACCEL_LIMIT = 4.0  # [m/s^2] command range of the acceleration action
STRATEGIES = ("aggressive_yield", "normal_yield", "hold", "accelerate")
ACTION_MODES = ("control", "hierarchical")


def make_action_space(mode: str, lanes: int) -> gymnasium.spaces.Box:
    """The per-agent action ``Box`` of ``mode`` on a road with ``lanes`` lanes."""
    control_low = [-ACCEL_LIMIT, -1.0]
    if mode == "control":
        low, high = control_low, [ACCEL_LIMIT, 1.0]
    elif mode == "hierarchical":
        low = [0.0, 0.0, *control_low]
        high = [float(len(STRATEGIES) - 1), float(lanes - 1), ACCEL_LIMIT, 1.0]
    else:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")
    return gymnasium.spaces.Box(np.array(low, np.float32), np.array(high, np.float32))
