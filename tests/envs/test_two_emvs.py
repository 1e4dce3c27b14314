"""The ``congested-2emv`` scenario: validation, the second EMV's draw, the per-EMV metrics,
the siren and the informed rule with two EMVs (pure, no SUMO), and real-SUMO episodes
(``slow``): deterministic, the lead passes to the second EMV when the first leaves, the
same EMVs under every policy of a seed."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.baselines import get_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import RescueLanePolicy
from sb3_corridor.envs.metrics import EpisodeMetrics
from sb3_corridor.envs.observation import ObservationEncoder, ObservationLayout
from sb3_corridor.envs.reward import StepStatistics
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.sim.scenario import draw_second_emv
from sb3_corridor.sim.siren import SirenResponse
from tests.conftest import make_snapshot, rollout
from tests.sim.test_siren_compliance import _Vehicle


def two(**kw) -> EnvConfig:
    return EnvConfig.from_kwargs(scenario="congested-2emv", **kw)


# ------------------------------------------------------------------ config, draw, layout
def test_the_preset_has_two_emvs_and_room_for_the_second_upstream():
    cfg = two().scenario
    assert cfg.emv_count == 2 and cfg.second_emv and cfg.emv_headway == (5.0, 25.0)
    assert not EnvConfig.from_kwargs(scenario="congested").scenario.second_emv


@pytest.mark.parametrize(
    "options, field",
    [
        ({"emv_count": 3}, "emv_count"),
        ({"emv_count": True}, "emv_count"),
        ({"emv_headway": "-1-5"}, "emv_headway"),
        ({"emv_headway": "5-40"}, "emv_headway"),  # 480 m behind: off the 400 m edge
        ({"upstream_length": 400.0}, "emv_headway"),  # 228.5 m of room, 300 needed
    ],
)
def test_bad_second_emv_options_name_the_field(options, field):
    with pytest.raises(ConfigError, match=field):
        two(**options)


def test_the_second_emv_is_drawn_only_when_there_is_one():
    one = EnvConfig.from_kwargs(scenario="congested").scenario
    rng = np.random.default_rng(0)
    assert draw_second_emv(one, rng) is None
    assert rng.integers(1 << 30) == np.random.default_rng(0).integers(1 << 30)
    cfg = two().scenario
    draws = [draw_second_emv(cfg, np.random.default_rng(s)) for s in range(200)]
    assert {lane for lane, _ in draws} == {0, 1}
    behind = np.array([b for _, b in draws])
    assert (behind >= 12.0 * 5.0).all() and (behind <= 12.0 * 25.0).all()


def test_every_combination_of_optional_fields_round_trips_through_the_layout():
    for v2x in (False, True):
        for incident in (False, True):
            for follower in (False, True):
                lay = ObservationLayout(16, v2x=v2x, incident=incident, follower=follower)
                assert ObservationLayout.from_size(lay.size) == lay


# ------------------------------------------------------------------ metrics
def test_the_pair_metrics_are_each_emvs_crossing_and_their_mean_and_max():
    m = EpisodeMetrics(200.0, 12.0, n_emvs=2)
    snap = make_snapshot([-10.0, 0.0, -100.0], [0, 0, 0])
    rows = (0, 2)
    m.start(snap, rows)
    stats = StepStatistics(0, 0, 0.0, 0.0)
    # EMV 1 enters at t=1 and leaves at t=21; EMV 2 enters at t=11 and leaves at t=41;
    # the rows swap when the first leaves
    for t in np.arange(0.5, 45.0, 0.5):
        x1, x2 = 10.0 * (t - 1.0), 10.0 * (t - 11.0) * 200.0 / 300.0
        rows = (0, 2) if x1 < 200.0 else (2, 0)
        snap.time = float(t)
        snap.x[rows[0]], snap.x[rows[1]] = x1, x2
        m.update(snap, stats, has_cvs=False, rows=rows)
        if m.emv_finished:
            break
    s = m.summary(float(t))
    assert s["t_emv_1"] == pytest.approx(20.0) and s["t_emv_2"] == pytest.approx(30.0)
    assert s["t_emv"] == pytest.approx(25.0) and s["t_emv_max"] == pytest.approx(30.0)
    assert s["emv_finished"]
    one = EpisodeMetrics(200.0, 12.0).summary(0.0)
    assert "t_emv_2" not in one and "t_emv_max" not in one


# ------------------------------------------------------------------ siren, informed rule
def test_a_complying_driver_moves_over_for_each_emv_in_turn():
    cfg = two().scenario
    api, ids = _Vehicle(), ["emv", "a", "emv2"]  # records alignment commands
    # driver "a" (lane 0, rear at 35.5 m); EMV 1 right behind it, EMV 2 far back
    snap = make_snapshot([20.0, 40.0, -200.0], [0, 0, 0], length=[6.5, 4.5, 6.5])
    resp = SirenResponse(cfg, np.array([1]))

    def run(times, x1, x2, rows=(0, 2)):
        for t in times:
            snap.time, snap.x[rows[0]], snap.x[rows[1]] = t, x1, x2
            resp.step(api, ids, snap, rows)

    run((0.0, 0.5, 1.0), 20.0, -200.0)  # heard at 0, acts at 1 s
    assert api.calls == [("a", "right")]
    run((1.5,), 60.0, -150.0)  # EMV 1 has passed: back to the centre, waiting for EMV 2
    assert api.calls[-1] == ("a", "center") and resp.stage[0] == 0
    run((2.0, 2.5, 3.0), 25.0, 260.0, rows=(2, 0))  # EMV 2 leads now, just behind "a"
    assert api.calls[-1] == ("a", "right")
    run((3.5,), 60.0, 260.0, rows=(2, 0))
    assert api.calls[-1] == ("a", "center") and resp.stage[0] == 2  # nobody else comes
    assert resp.n_reacted == 1


def _lateral(informed: bool, follower_behind: float | None) -> float:
    """The lateral command of a lane-0 CV the first EMV passed 40 m ago, with the second
    EMV ``follower_behind`` metres behind it (``None``: not known)."""
    cfg = two().scenario
    enc = ObservationEncoder(cfg, 4)
    snap = make_snapshot([140.0, 100.0], [0, 0])
    obs, _ = enc.encode(snap, np.array([1]), np.ones(1, dtype=bool), 1)
    obs[:, enc.layout.v2x_age] = 0.05
    if follower_behind is not None:
        obs[:, enc.layout.follower_info] = [1.0, -follower_behind / cfg.road_length, 0.0, 0.0]
    return float(RescueLanePolicy(informed=informed).act(obs, enc.layout, cfg)[0, 2])


def test_the_informed_rule_keeps_the_corridor_for_the_second_emv():
    assert _lateral(False, 80.0) == 0.0  # the rule returns to the centre
    assert _lateral(True, 80.0) == -1.0  # the informed rule stays at its edge
    assert _lateral(True, 250.0) == -1.0  # ... at any distance it has heard of it from
    assert _lateral(True, None) == 0.0


def test_the_informed_rule_reacts_to_the_first_emv_as_soon_as_it_hears_of_it():
    cfg = two().scenario
    enc = ObservationEncoder(cfg, 4)
    snap = make_snapshot([100.0 - 250.0, 100.0], [0, 0])  # the EMV 250 m behind the CV
    obs, _ = enc.encode(snap, np.array([1]), np.ones(1, dtype=bool), 1)
    obs[:, enc.layout.v2x_age] = 0.05
    act = {inf: RescueLanePolicy(informed=inf).act(obs, enc.layout, cfg)[0, 2] for inf in (0, 1)}
    assert act == {0: 0.0, 1: -1.0}  # the rule waits for 200 m, the informed rule yields


# ------------------------------------------------------------------ real SUMO
@pytest.mark.slow
def test_a_two_emv_episode_is_deterministic_and_the_lead_passes_to_the_second(make_env):
    env = make_env(get_baseline("heuristic").env_config(two(cv_rate=1.0)))
    rule = get_baseline("heuristic")
    seen = []

    def policy(env, obs):
        sim = env.simulation
        seen.append((sim.emv_rows, sim.snapshot.x[list(sim.emv_rows)].copy()))
        batch = np.stack([obs[a] for a in env.agents])
        return dict(zip(env.agents, rule.act(batch, env.layout, env.config.scenario),
                        strict=True))  # fmt: skip

    first = rollout(env, 4, policy)
    assert first["emv_finished"] and first["t_emv_1"] > 0 and first["t_emv_2"] > 0
    assert first["t_emv"] == pytest.approx((first["t_emv_1"] + first["t_emv_2"]) / 2)
    rows = [r for r, _ in seen]
    assert rows[0] == (0, rows[0][1]) and rows[-1] == (rows[0][1], 0)  # swapped once
    swap = next(i for i, r in enumerate(rows) if r != rows[0])
    assert seen[swap - 1][1][0] < 200.0 <= seen[swap][1][0]  # when the first left
    # the second EMV started emv2_behind metres behind the first
    assert seen[0][1][0] - seen[0][1][1] == pytest.approx(env.episode_spec.emv2_behind, abs=1.0)
    assert rollout(env, 4, policy) == first


@pytest.mark.slow
def test_the_second_emv_is_the_same_under_every_policy_of_a_seed(make_env):
    draws = []
    for name in ("nocontrol", "empty", "informed"):
        env = make_env(get_baseline(name).env_config(two()))
        env.reset(seed=9)
        draws.append((env.episode_spec.emv2_lane, env.episode_spec.emv2_behind))
        env.close()
    assert draws[0] == draws[1] == draws[2]


def test_the_queue_goes_on_upstream_ahead_of_the_first_emv():
    from sb3_corridor.sim.scenario import sample_episode

    cfg = two().scenario
    for seed in range(20):
        spec = sample_episode(cfg, np.random.default_rng(seed))
        up = spec.front < 0
        assert up.sum() > 0 and spec.n_vehicles - up.sum() <= cfg.vehicles[1]
        assert spec.front[up].min() - spec.length[up].max() >= cfg.emv_depart_pos
        assert (spec.front[up] <= -cfg.min_gap).all()
        for lane in range(cfg.lanes):
            front = np.sort(spec.front[up & (spec.lane == lane)])
            rear = (
                front
                - spec.length[up & (spec.lane == lane)][
                    np.argsort(spec.front[up & (spec.lane == lane)])
                ]
            )
            assert (rear[1:] - front[:-1] >= cfg.min_gap - 1e-9).all()
        assert spec.n_cvs <= cfg.max_cvs
    with pytest.raises(ConfigError, match="emv_depart_pos"):
        two(emv_depart_pos=-100.0)
    with pytest.raises(ConfigError, match="queue_upstream"):
        EnvConfig.from_kwargs(queue_upstream=50.0)  # paper traffic is not a jam


def test_max_vehicles_counts_the_upstream_queue_the_emvs_and_the_incident():
    cfg = two().scenario
    assert cfg.max_rows == cfg.vehicles[1] + cfg.upstream_vehicles_max + 2
    with pytest.raises(ConfigError, match="max_vehicles"):
        two(max_vehicles=cfg.vehicles[1] + 1)  # the old bound: too few rows
    inc = EnvConfig.from_kwargs(scenario="congested-incident").scenario
    assert inc.max_rows == inc.vehicles[1] + 1 + 2


@pytest.mark.slow
def test_each_emv_keeps_its_gap_driver_when_the_lead_passes(make_env):
    """The drivers are listed in EMV order, like ``emv_rows``: after the swap the first
    EMV's driver still steers the first EMV (its speed guard state goes with it)."""
    env = make_env(get_baseline("heuristic").env_config(two(cv_rate=1.0)))
    rule = get_baseline("heuristic")
    sim = None
    owners = []

    def policy(env, obs):
        nonlocal sim
        sim = env.simulation
        pairs = zip(sim._emv_drivers, sim.emv_rows, strict=True)
        owners.append({sim._ids[row]: id(d) for d, row in pairs})
        batch = np.stack([obs[a] for a in env.agents])
        return dict(zip(env.agents, rule.act(batch, env.layout, env.config.scenario),
                        strict=True))  # fmt: skip

    rollout(env, 4, policy)
    assert sim.emv_rows[0] != 0  # the lead passed to the second EMV
    assert owners[0] == owners[-1]  # each EMV id with the same driver throughout
