"""Compiled per-step kernels: observation encoding and the reward's step statistics.

Why hand-written and compiled: they run every env step on at most a few dozen vehicles,
where NumPy's per-call overhead (~50 + ~20 tiny array operations per step) cost several
times SUMO's own step. One Numba loop over the vehicles does the same work in a few
microseconds. ``tests/envs/test_observation.py`` and ``tests/envs/test_reward.py`` check
them against plain-Python references. Layout: ``envs.observation``; reward: ``envs.reward``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NODE_FEATURES = 8
RAW_FEATURES = 5
LOCAL_OFFSET = 5  # after ``active``, ``ego_index`` and the three plan fields
LOCAL_FEATURES = 19


@njit(cache=True, nogil=True)
def encode_into(
    obs: np.ndarray,  # (n_slots, size) float32, zeroed
    state: np.ndarray,  # (state_size,) float32, zeroed
    x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    lane: np.ndarray,
    length: np.ndarray,
    present: np.ndarray,
    is_cv: np.ndarray,
    rows: np.ndarray,  # snapshot row of each CV slot
    active: np.ndarray,  # bool per CV slot
    road_length: float,
    lane_width: float,
    speed_limit: float,
    accel_scale: float,
    lanes: int,
    neighbour_range: float,
    max_vehicles: int,
) -> None:
    """Fill ``state`` (nodes ‖ raw ‖ mask) and the observation rows of the active slots."""
    n = x.shape[0]
    raw_off = max_vehicles * NODE_FEATURES
    mask_off = max_vehicles * (NODE_FEATURES + RAW_FEATURES)
    x0, y0 = x[0], y[0]
    for r in range(n):
        if not present[r]:
            continue  # gone vehicles are padding
        b = r * NODE_FEATURES
        state[b] = x[r] / road_length
        state[b + 1] = y[r] / lane_width
        state[b + 2] = v[r] / speed_limit
        state[b + 3] = a[r] / accel_scale
        state[b + 4] = lane[r] / lanes
        state[b + 5] = 1.0 if is_cv[r] else 0.0
        state[b + 6] = 1.0 if r == 0 else 0.0
        state[b + 7] = np.sqrt((x[r] - x0) ** 2 + (y[r] - y0) ** 2) / road_length
        b = raw_off + r * RAW_FEATURES
        state[b] = x[r]
        state[b + 1] = y[r]
        state[b + 2] = v[r]
        state[b + 3] = lane[r]
        state[b + 4] = length[r]
        state[mask_off + r] = 1.0
    shared_off = LOCAL_OFFSET + LOCAL_FEATURES
    best = np.empty(4)
    best_j = np.empty(4, dtype=np.int64)
    for s in range(rows.shape[0]):
        if not active[s]:
            continue  # inactive slot: all-zero observation
        i = rows[s]
        o = obs[s]
        o[0] = 1.0
        o[1] = i
        for q in range(state.shape[0]):
            o[shared_off + q] = state[q]
        p = LOCAL_OFFSET
        o[p] = (x[0] - x[i]) / road_length
        o[p + 1] = (v[0] - v[i]) / speed_limit
        o[p + 2] = lane[0] - lane[i]
        o[p + 3] = x[i] / road_length
        o[p + 4] = v[i] / speed_limit
        o[p + 5] = lane[i] / lanes
        o[p + 6] = a[i] / accel_scale
        # nearest neighbour per category: 0 same lane ahead, 1 same behind,
        # 2 adjacent lane ahead, 3 adjacent behind (bumper-to-bumper gap)
        best[:] = np.inf
        best_j[:] = -1
        for j in range(n):
            if j == i or not present[j]:
                continue
            dl = abs(lane[j] - lane[i])
            if dl > 1:
                continue
            if x[j] > x[i]:
                gap = (x[j] - length[j]) - x[i]
                c = 2 * dl
            else:
                gap = (x[i] - length[i]) - x[j]
                c = 2 * dl + 1
            if gap < best[c]:
                best[c] = gap
                best_j[c] = j
        for c in range(4):
            q = p + 7 + 3 * c
            if best_j[c] < 0:
                o[q] = 1.0
                o[q + 1] = 0.0
                o[q + 2] = 0.0
            else:
                o[q] = min(max(best[c] / neighbour_range, -1.0), 1.0)
                o[q + 1] = (v[best_j[c]] - v[i]) / speed_limit
                o[q + 2] = 1.0


@njit(cache=True, nogil=True)
def step_statistics(
    x: np.ndarray,
    length: np.ndarray,
    lane: np.ndarray,
    present: np.ndarray,
    speed: np.ndarray,
    accel: np.ndarray,
    cv_rows: np.ndarray,
    road_length: float,
    corridor_length: float,
    free_speed: np.ndarray,
    y: np.ndarray,
    width: np.ndarray,
    lateral: bool,
) -> tuple[int, int, float, float, float]:
    """(vehicles in the corridor zone, CVs present, sum of their speeds, sum of |accel|,
    sum over present background vehicles of max(0, 1 - v / v_free)). Rows with
    ``v_free`` 0 (an incident's stopped vehicles) are neither traffic nor blockers.

    The zone runs from the EMV's front to ``corridor_length`` ahead, cut at the segment
    end; a vehicle is in it when its front is ahead of the EMV's front, its rear before
    the zone's end, and it is in the EMV's path: in its lane, or with ``lateral`` (the
    sublane model, where a rescue lane opens *inside* the lanes) overlapping the EMV's
    width at its lateral position. Without sublanes every vehicle keeps its lane centre,
    so both tests agree there.
    """
    x_emv = x[0]
    end = min(x_emv + corridor_length, road_length)
    n_block = 0
    lag = 0.0
    for j in range(1, x.shape[0]):
        if not present[j] or free_speed[j] <= 0.0:  # 0: an incident's stopped vehicle
            continue
        overlap = abs(y[j] - y[0]) < 0.5 * (width[j] + width[0])
        in_path = overlap if lateral else lane[j] == lane[0]
        if in_path and x[j] > x_emv and x[j] - length[j] < end:
            n_block += 1
        lag += max(0.0, 1.0 - speed[j] / free_speed[j])
    n_cv = 0
    v_sum = 0.0
    a_sum = 0.0
    for r in cv_rows:
        if present[r]:
            n_cv += 1
            v_sum += speed[r]
            a_sum += abs(accel[r])
    return n_block, n_cv, v_sum, a_sum, lag
