"""Episode metric definitions on synthetic EMV tracks (pure, no SUMO)."""

from __future__ import annotations

import pytest

from sb3_corridor.envs.metrics import EpisodeMetrics
from sb3_corridor.envs.reward import StepStatistics
from tests.conftest import make_snapshot


def _drive(xs, blocked, dt=0.5, speed=12.0):
    m = EpisodeMetrics(road_length=200.0, emv_speed=12.0)
    snap = make_snapshot(x=[xs[0], 100.0], lane=[0, 1], speed=[speed, 4.5])
    m.start(snap)
    for k in range(1, len(xs)):
        snap.time = k * dt
        snap.x[0] = xs[k]
        m.update(snap, StepStatistics(int(blocked[k]), 1, 4.5, 0.0), has_cvs=True)
    return m.summary(snap.time)


def test_t_emv_is_interpolated_at_both_lines():
    xs = [-50 + 6.0 * k for k in range(60)]  # 12 m/s
    s = _drive(xs, [False] * 60)
    assert s["emv_finished"]
    assert s["t_emv"] == pytest.approx(200.0 / 12.0)
    assert s["t_corridor"] == 0.0 and s["emv_blocked_time"] == 0.0


def test_t_corridor_is_time_until_the_zone_stays_clear():
    xs = [-50 + 6.0 * k for k in range(60)]
    blocked = [False] * 60
    entry_step = 9  # x crosses 0 between steps 8 (-2 m) and 9 (+4 m)
    for k in (entry_step + 2, entry_step + 3, entry_step + 10):
        blocked[k] = True
    s = _drive(xs, blocked)
    entry_t = 8 * 0.5 + 0.5 * (2.0 / 6.0)
    # last blocked step is entry_step + 10, cleared at the next step
    assert s["t_corridor"] == pytest.approx((entry_step + 11) * 0.5 - entry_t)
    assert s["t_corridor"] <= s["t_emv"]


def test_censored_when_truncated():
    xs = [-50 + 3.0 * k for k in range(40)]  # never reaches 200 m
    s = _drive(xs, [False] * 40, speed=6.0)
    assert not s["emv_finished"]
    assert s["t_emv"] == pytest.approx(39 * 0.5 - (50 / 3.0) * 0.5)
    assert s["emv_blocked_time"] > 0


def test_an_emv_that_never_entered_is_censored_from_its_free_flow_arrival():
    """A second EMV held up behind a jam at the segment's start counts as slow, not as
    missing: dropped, it would make blocking the entrance look fast."""
    xs = [-60.0] * 40  # 60 m upstream, never moves: free-flow arrival at 60 / 12 = 5 s
    s = _drive(xs, [False] * 40, speed=0.0)
    assert not s["emv_finished"]
    assert s["t_emv"] == pytest.approx(39 * 0.5 - 5.0)
    assert s["t_corridor"] == s["t_emv"]
