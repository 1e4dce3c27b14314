"""Episode sampling (paper Appendix B): pure NumPy, no SUMO."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.scenario import resolve_overlaps, sample_episode, truncated_normal


def _assert_feasible(spec, cfg: ScenarioConfig) -> None:
    rear = spec.front - spec.length
    assert (rear >= -1e-9).all() and (spec.front <= cfg.road_length + 1e-9).all()
    for ln in np.unique(spec.lane):
        idx = np.flatnonzero(spec.lane == ln)
        order = idx[np.argsort(spec.front[idx])]
        gaps = (spec.front[order][1:] - spec.length[order][1:]) - spec.front[order][:-1]
        assert (gaps >= cfg.min_gap - 1e-9).all(), gaps


@pytest.mark.parametrize("vehicles", [1, 9, 18, 38])
def test_samples_never_overlap_and_stay_on_the_segment(vehicles):
    cfg = ScenarioConfig(vehicles=vehicles)
    rng = np.random.default_rng(0)
    for _ in range(50):
        spec = sample_episode(cfg, rng)
        assert spec.n_vehicles == vehicles
        _assert_feasible(spec, cfg)


def test_distributions_respect_truncation_and_cv_share():
    cfg = ScenarioConfig(vehicles="9-12", cv_rate="0.33-0.67")
    rng = np.random.default_rng(1)
    for _ in range(100):
        spec = sample_episode(cfg, rng)
        assert 9 <= spec.n_vehicles <= 12
        assert ((spec.speed >= 2) & (spec.speed <= 7)).all()
        assert ((spec.length >= 2) & (spec.length <= 8)).all()
        assert 0.33 <= spec.cv_rate <= 0.67
        assert spec.n_cvs == round(spec.cv_rate * spec.n_vehicles)
        assert set(np.unique(spec.lane)) <= {0, 1}


def test_same_seed_same_episode_and_different_seed_differs():
    cfg = ScenarioConfig()
    a = sample_episode(cfg, np.random.default_rng(7))
    b = sample_episode(cfg, np.random.default_rng(7))
    c = sample_episode(cfg, np.random.default_rng(8))
    assert np.array_equal(a.front, b.front) and np.array_equal(a.is_cv, b.is_cv)
    assert not (a.front.shape == c.front.shape and np.allclose(a.front, c.front))


def test_resolve_overlaps_pushes_a_stacked_lane_apart():
    front = np.array([10.0, 10.0, 10.0])
    out = resolve_overlaps(front, np.zeros(3, int), np.full(3, 5.0), 200.0, 2.5)
    assert np.allclose(np.sort(out), [10.0, 17.5, 25.0])


def test_truncated_normal_stays_in_bounds():
    x = truncated_normal(np.random.default_rng(0), 4.5, 1.0, 2.0, 7.0, 10_000)
    assert x.min() >= 2.0 and x.max() <= 7.0
    assert abs(x.mean() - 4.5) < 0.05
