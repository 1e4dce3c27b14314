"""Reward terms and corridor-zone occupancy against plain references (pure, no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.envs.reward import (
    RewardConstants,
    RewardWeights,
    reward_terms,
    step_statistics,
    team_reward,
)
from sb3_corridor.sim.config import ScenarioConfig
from tests.conftest import make_snapshot


def _reference_blockers(snap, road_length=200.0, zone=50.0):
    end = min(snap.x[0] + zone, road_length)
    return sum(
        1
        for j in range(1, len(snap.x))
        if snap.present[j]
        and snap.lane[j] == snap.lane[0]
        and snap.x[j] > snap.x[0]
        and snap.x[j] - snap.length[j] < end
    )


def test_corridor_zone_counts_and_background_lag_match_reference():
    cfg = ScenarioConfig()
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 20))
        snap = make_snapshot(
            x=np.concatenate([[rng.uniform(-50, 200)], rng.uniform(0, 260, n - 1)]),
            lane=rng.integers(0, 2, n),
            length=rng.uniform(2, 8, n),
            speed=rng.uniform(0, 16, n),
            present=np.concatenate([[True], rng.random(n - 1) > 0.1]),
        )
        stats = step_statistics(snap, cfg, np.arange(1, n), 50.0)
        assert stats.n_block == _reference_blockers(snap)
        bg = snap.present[1:]  # background lag: sum of max(0, 1 - v / v_free)
        lag = np.maximum(1.0 - snap.speed[1:][bg] / snap.free_speed[1:][bg], 0.0).sum()
        assert stats.background_lag == pytest.approx(lag)


def test_zone_edges():
    cfg = ScenarioConfig()
    # EMV at 100 in lane 0; vehicles: rear exactly at 150 (out), rear at 149 (in),
    # alongside overlapping (front ahead, in), other lane (out), behind (out)
    snap = make_snapshot(
        x=[100, 154.5, 153.5, 102.0, 120.0, 95.0],
        lane=[0, 0, 0, 0, 1, 0],
        length=[6.5, 4.5, 4.5, 4.5, 4.5, 4.5],
    )
    assert step_statistics(snap, cfg, np.arange(1, 6), 50.0).n_block == 2
    # the zone is cut at the segment end: a vehicle downstream of L does not block
    snap2 = make_snapshot(x=[190, 230], lane=[0, 0])
    assert step_statistics(snap2, cfg, np.array([1]), 50.0).n_block == 0


def test_on_the_sublane_model_the_zone_is_the_emv_s_lateral_path():
    """A rescue lane: the EMV between the lanes, vehicles pressed to their lane edges do
    not block it, one that stays at its lane centre beside the EMV's path does; by lane
    the zone counts every vehicle of the EMV's lane, rescue lane or not."""
    sub = ScenarioConfig(sublane=True)
    w = 3.5  # make_snapshot's lane width; EMV 2.16 m wide at the lane boundary
    snap = make_snapshot(
        x=[100, 120, 125, 130, 135],
        lane=[0, 0, 1, 0, 1],
        lat=[0.5 * w - 0.01, -0.8, 0.8, 0.0, -0.2],  # edges, centre (lane 0), near centre
        width=[2.16, 1.8, 1.8, 1.8, 1.8],
    )
    # lane 0 centre 1.75 vs EMV 3.49: |dy| 1.74 < 1.98 blocks; lane 1 at 5.05: 1.56 blocks
    assert step_statistics(snap, sub, np.arange(1, 5), 50.0).n_block == 2
    assert step_statistics(snap, ScenarioConfig(), np.arange(1, 5), 50.0).n_block == 2
    edges = make_snapshot(
        x=[100, 120, 125], lane=[0, 0, 1], lat=[0.5 * w - 0.01, -0.8, 0.8],
        width=[2.16, 1.8, 1.8],
    )  # fmt: skip
    assert step_statistics(edges, sub, np.arange(1, 3), 50.0).n_block == 0
    assert step_statistics(edges, ScenarioConfig(), np.arange(1, 3), 50.0).n_block == 1


def test_terms_and_weighted_sum():
    cfg = ScenarioConfig()
    snap = make_snapshot(
        x=[50, 60, 70, 120],
        lane=[0, 0, 0, 1],
        speed=[6.0, 3.0, 6.0, 9.0],
        accel=[0.0, -2.0, 1.0, 3.0],
        is_cv=[False, True, True, False],
    )
    snap.collisions = [("v0", "v1")]
    consts = RewardConstants()
    stats = step_statistics(snap, cfg, np.array([1, 2]), consts.corridor_length)
    terms = reward_terms(snap, cfg, consts, stats)
    assert terms["emv_progress"] == pytest.approx(0.5)
    assert terms["corridor_clearance"] == pytest.approx(1 - 2 / 5)
    assert terms["collision"] == -10.0
    assert terms["traffic_efficiency"] == pytest.approx(4.5 / 4.5)
    assert terms["smoothness"] == pytest.approx(-0.1 * 1.5)
    w = RewardWeights()
    expected = 5 * 0.5 + 2 * 0.6 + 1 * -10 + 0.5 * 1.0 + 0.2 * -0.15
    assert team_reward(terms, w) == pytest.approx(expected)
    assert RewardWeights.from_any([5, 2, 1, 0.5, 0.2]) == w
