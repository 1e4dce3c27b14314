"""Observation encoding against a brute-force reference (pure, no SUMO)."""

from __future__ import annotations

import numpy as np

from sb3_corridor.envs.observation import LOCAL_FEATURES, ObservationEncoder, ObservationLayout
from sb3_corridor.sim.config import ScenarioConfig
from tests.conftest import make_snapshot


def _reference_local(snap, i, cfg, rng=50.0):
    """One vehicle's 19-d observation, written as plainly as possible."""
    x, v, lane, ln = snap.x, snap.speed, snap.lane, snap.length
    out = [
        (x[0] - x[i]) / cfg.road_length,
        (v[0] - v[i]) / cfg.speed_limit,
        lane[0] - lane[i],
        x[i] / cfg.road_length,
        v[i] / cfg.speed_limit,
        lane[i] / cfg.lanes,
        snap.accel[i] / 4.0,
    ]
    for lane_ok in (lambda j: lane[j] == lane[i], lambda j: abs(lane[j] - lane[i]) == 1):
        for ahead in (True, False):
            best, best_j = np.inf, None
            for j in range(len(x)):
                if j == i or not snap.present[j] or not lane_ok(j):
                    continue
                if ahead and x[j] > x[i]:
                    gap = (x[j] - ln[j]) - x[i]
                elif not ahead and x[j] <= x[i]:
                    gap = (x[i] - ln[i]) - x[j]
                else:
                    continue
                if gap < best:
                    best, best_j = gap, j
            if best_j is None:
                out += [1.0, 0.0, 0.0]
            else:
                out += [np.clip(best / rng, -1, 1), (v[best_j] - v[i]) / cfg.speed_limit, 1.0]
    return np.array(out, dtype=np.float32)


def test_local_observation_matches_reference():
    cfg = ScenarioConfig(lanes=3, vehicles=12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = 9
        snap = make_snapshot(
            x=np.concatenate([[-20.0], rng.uniform(0, 200, n - 1)]),
            lane=rng.integers(0, 3, n),
            speed=rng.uniform(0, 12, n),
            length=rng.uniform(2, 8, n),
            accel=rng.uniform(-4, 4, n),
            present=rng.random(n) > 0.15,
        )
        snap.present[0] = True
        enc = ObservationEncoder(cfg, max_vehicles=13)
        rows = np.flatnonzero(snap.present[1:]) + 1
        obs, state = enc.encode(snap, rows, np.ones(len(rows), bool), n_slots=len(rows) + 2)
        got = obs[: len(rows), enc.layout.local]
        assert not obs[len(rows) :].any()  # slots without a CV stay zero
        want = np.stack([_reference_local(snap, i, cfg) for i in rows])
        assert got.shape == (len(rows), LOCAL_FEATURES)
        np.testing.assert_allclose(got, want, atol=1e-6)
        ref_nodes = np.zeros((13, 8), np.float32)
        for r in np.flatnonzero(snap.present):
            d = np.hypot(snap.x[r] - snap.x[0], snap.y[r] - snap.y[0])
            ref_nodes[r] = [
                snap.x[r] / 200,
                snap.y[r] / 3.5,
                snap.speed[r] / 13.89,
                snap.accel[r] / 4.0,
                snap.lane[r] / 3,
                snap.is_cv[r],
                r == 0,
                d / 200,
            ]
        got_nodes = state[: 13 * 8].reshape(13, 8)
        np.testing.assert_allclose(got_nodes, ref_nodes, atol=1e-6)
        np.testing.assert_array_equal(state[-13:][:n], snap.present)


def test_layout_roundtrip_and_padding():
    cfg = ScenarioConfig(vehicles=4)
    enc = ObservationEncoder(cfg, max_vehicles=8)
    snap = make_snapshot(
        x=[-50, 10, 40, 80, 120],
        lane=[0, 0, 1, 0, 1],
        is_cv=[False, True, True, False, False],
        present=[True, True, True, True, False],
    )
    rows = np.array([1, 2])
    obs, state = enc.encode(snap, rows, np.array([True, False]), n_slots=3)
    lay: ObservationLayout = enc.layout
    assert obs.shape == (3, lay.size) and state.shape == (lay.state_size,)
    parts = lay.unpack(obs)
    assert parts["active"].tolist() == [1.0, 0.0, 0.0]
    assert parts["ego_index"][0] == 1.0
    assert not obs[1].any() and not obs[2].any()  # inactive and empty slots are all-zero
    assert parts["mask"][0].tolist() == [1, 1, 1, 1, 0, 0, 0, 0]  # gone + padding rows masked
    nodes, raw = parts["nodes"][0], parts["raw"][0]
    assert not nodes[4:].any() and not raw[4:].any()
    assert nodes[0, 6] == 1.0 and nodes[1:4, 6].sum() == 0  # is_EMV
    assert nodes[1:3, 5].tolist() == [1.0, 1.0] and nodes[3, 5] == 0.0  # is_CV
    np.testing.assert_allclose(raw[:4, 0], [-50, 10, 40, 80])
    np.testing.assert_allclose(nodes[2, 7], np.hypot(90, 3.5) / 200, rtol=1e-6)
