"""What each CV knows of the EMV: its V2X broadcasts, late or lost (``ScenarioConfig.v2x``).

The EMV broadcasts its state (position, speed, acceleration, lane) every step. A CV
receives the message sent at step t at step t + ceil(``v2x_latency`` / step) if it was
within ``v2x_range`` of the EMV at sending time and the message was not dropped (an
independent draw per message and receiver with probability ``v2x_loss``). A CV's
observation then shows the EMV as of the last message it received, plus that message's
age (``envs.observation``: ``v2x_age``); before any message it does not see the EMV.

Why by hand: PettingZoo and SUMO have no V2X channel model, and SUMO's own (Veins / the
``device.btsender``) needs a network simulator. The draws come from a generator seeded
from the episode (``CorridorParallelEnv.reset``) and are taken whatever ``v2x_loss`` is,
so the same seed gives the same episode and a higher loss drops a superset of messages.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from sb3_corridor.envs._kernels import LOCAL_OFFSET, NODE_FEATURES, RAW_FEATURES
from sb3_corridor.envs.observation import V2X_AGE_SCALE, ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.simulation import Snapshot

_FIELDS = 5  # x, y, speed, accel, lane


class V2XChannel:
    """Per-episode broadcast history and each CV's last received EMV message.

    :param config: scenario (range, latency, loss, step length)
    :param n_cvs: CVs of this episode (receivers)
    :param rng: the episode's channel generator
    """

    def __init__(self, config: ScenarioConfig, n_cvs: int, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.lag = math.ceil(config.v2x_latency / config.step_length - 1e-9)
        # (time, state, in range) of the last lag + 1 broadcasts
        self._sent: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=self.lag + 1)
        self.known = np.zeros(n_cvs, dtype=bool)
        self.state = np.zeros((n_cvs, _FIELDS))  # the EMV as last received
        self.sent_at = np.full(n_cvs, -np.inf)

    def update(self, snap: Snapshot, rows: np.ndarray, emv_row: int = 0) -> None:
        """Broadcast the state of the EMV in ``emv_row`` of ``snap`` and deliver what
        arrives now."""
        e = emv_row
        emv = np.array([snap.x[e], snap.y[e], snap.speed[e], snap.accel[e], snap.lane[e]])
        dist = np.hypot(snap.x[rows] - snap.x[e], snap.y[rows] - snap.y[e])
        in_range = snap.present[rows] & (dist <= self.config.v2x_range)
        self._sent.append((snap.time, emv, in_range))
        drop = self.rng.uniform(size=len(rows)) < self.config.v2x_loss  # drawn every step
        if len(self._sent) <= self.lag:
            return
        t_send, state, reach = self._sent[0]
        got = reach & ~drop
        self.known |= got
        self.state[got] = state
        self.sent_at[got] = t_send

    def age(self, now: float) -> np.ndarray:
        """Age of each CV's information, normalised and capped at 1 (= nothing received)."""
        return np.where(self.known, np.minimum((now - self.sent_at) / V2X_AGE_SCALE, 1.0), 1.0)

    def apply(
        self, obs: np.ndarray, layout: ObservationLayout, snap: Snapshot, rows: np.ndarray,
        scale: tuple[float, float, float, float, int],
    ) -> None:  # fmt: skip
        """Overwrite the EMV fields of each active CV slot's observation with its belief.

        :param scale: (road_length, lane_width, speed_limit, accel_scale, lanes)
        """
        road, lane_w, v_lim, a_scale, lanes = scale
        n = len(rows)
        on = obs[:n, 0] > 0.5
        nodes = obs[:n, layout.nodes].reshape(n, layout.max_vehicles, NODE_FEATURES)
        raw = obs[:n, layout.raw].reshape(n, layout.max_vehicles, RAW_FEATURES)
        mask = obs[:n, layout.mask]
        ex, ey, ev, ea, el = self.state.T
        known = self.known & on
        p = LOCAL_OFFSET
        obs[:n, p] = np.where(known, (ex - snap.x[rows]) / road, 0.0)
        obs[:n, p + 1] = np.where(known, (ev - snap.speed[rows]) / v_lim, 0.0)
        obs[:n, p + 2] = np.where(known, el - snap.lane[rows], 0.0)
        node0 = np.stack(
            [ex / road, ey / lane_w, ev / v_lim, ea / a_scale, el / lanes,
             np.zeros(n), np.ones(n), np.zeros(n)], axis=1,
        )  # fmt: skip
        nodes[:, 0] = np.where(known[:, None], node0, 0.0)
        raw0 = np.stack([ex, ey, ev, el, np.full(n, snap.length[0])], axis=1)
        raw[:, 0] = np.where(known[:, None], raw0, 0.0)
        mask[:, 0] = known
        # the EMV-distance node feature of every vehicle row, from the belief
        xs = raw[:, :, 0]
        ys = raw[:, :, 1]
        dist = np.hypot(xs - ex[:, None], ys - ey[:, None]) / road
        real = mask > 0.5
        nodes[:, :, 7] = np.where(real & known[:, None], dist, 0.0)
        obs[:n, layout.nodes] = nodes.reshape(n, -1)
        obs[:n, layout.raw] = raw.reshape(n, -1)
        obs[:n, layout.v2x_age] = np.where(on, self.age(snap.time), 0.0)[:, None]
