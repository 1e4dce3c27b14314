"""The ``maneuver`` action mode (held manoeuvres the env executes) and the per-slot
``path_shaping`` term: decoding without SUMO, then their effect on real SUMO."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.envs.actions import (
    ACCEL_LIMIT,
    MANEUVERS,
    action_mode_of_space,
    action_type,
    make_action_space,
)
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.reward import RewardConstants, RewardWeights, path_potential
from sb3_corridor.sim.config import ConfigError
from tests.conftest import make_snapshot


def test_the_space_holds_the_plan_and_two_refinements_and_is_told_from_hierarchical():
    space = make_action_space("maneuver", lanes=2)
    np.testing.assert_array_equal(space.low, [0, 0, -1, -1])
    np.testing.assert_array_equal(space.high, [3, 1, 1, 1])
    assert action_mode_of_space(space) == "maneuver"
    assert action_mode_of_space(make_action_space("hierarchical", lanes=2)) == "hierarchical"


def test_it_needs_the_sublane_model():
    with pytest.raises(ConfigError, match="sublane"):
        EnvConfig.from_kwargs(action_mode="maneuver")
    assert EnvConfig.from_kwargs(scenario="congested", action_mode="maneuver")


def test_yields_go_away_from_the_corridor_at_the_strategy_s_speed():
    # 3 lanes, corridor along the left edge of lane 1: lanes 0, 1 go right, lane 2 left
    strategy = np.array([0, 1, 1, 2, 3])
    corridor = np.ones(5)
    lane = np.array([2, 0, 1, 2, 0])
    speed = np.full(5, 5.0)
    accel, lateral = MANEUVERS.targets(strategy, corridor, lane, speed)
    np.testing.assert_array_equal(lateral, [1, -1, -1, 0, 0])
    assert accel[0] == MANEUVERS.slow_accel  # aggressive: slows towards hold_speed
    assert accel[1] == accel[4] == MANEUVERS.full_accel  # follows / speeds up
    assert accel[3] == 0.0  # hold keeps its speed
    slow, _ = MANEUVERS.targets(np.array([0]), np.zeros(1), np.zeros(1), np.array([0.5]))
    assert slow[0] == 0.0  # at hold_speed already


class _FakeEnv:
    """What ``ManeuverActionType.commands`` asks of the env."""

    def __init__(self, k: int, decision: bool) -> None:
        self.possible_agents = [f"cv_{i}" for i in range(k)]
        self.no_action = np.full(4, np.nan)
        self.decision_step = decision
        self.strategy, self.corridor = np.full(k, 2.0), np.zeros(k)

    def hold_plan(self, plan):
        self.strategy, self.corridor = np.rint(plan[:, 0]), np.rint(plan[:, 1])

    def held_plan(self, k):
        return self.strategy[:k], self.corridor[:k]

    def own_state(self, k):
        return np.array([0.0, 1.0])[:k], np.full(k, 5.0)


def test_the_plan_is_read_on_decision_steps_only_and_refinements_stay_small():
    mode = action_type("maneuver")
    env = _FakeEnv(2, decision=True)
    act = {"cv_0": np.array([1, 0, 1, -1.0]), "cv_1": np.array([1, 0, -1, 1.0])}
    cmd = mode.commands(env, act, 2)
    # lane 0 yields right, lane 1 (beyond the corridor lane 0) left; refined by <= 0.25
    np.testing.assert_allclose(cmd.lat, [-1.0, 1.0])
    np.testing.assert_allclose(cmd.accel, [ACCEL_LIMIT, ACCEL_LIMIT - 1.0])
    np.testing.assert_array_equal(cmd.lane, [0.0, 0.0])  # never a lane change
    env.decision_step = False
    held = mode.commands(env, {"cv_0": np.array([2, 1, 0, 1.0])}, 2)  # plan ignored: held
    assert held.lat[0] == pytest.approx(-1.0 + MANEUVERS.lateral_refine)
    assert np.isnan(held.accel[1]) and np.isnan(held.lat[1])  # no action: no command


def test_reward_config_keeps_the_paper_reward_and_names_the_shaping_term():
    w = RewardWeights()
    assert w.path_shaping == 0.0
    assert RewardWeights.from_any([5, 2, 1, 0.5, 0.2]) == w
    assert RewardWeights.from_any({"path_shaping": 2.0}).path_shaping == 2.0
    assert RewardWeights.from_any([5, 2, 1, 0.5, 0.2, 1.0]).path_shaping == 1.0
    c = RewardConstants()
    assert (c.corridor_capacity, c.corridor_margin) == (5, 0.0)
    with pytest.raises(ConfigError, match="shaping_gamma"):
        RewardConstants.from_any({"shaping_gamma": 0.0})


def test_path_potential_uses_the_emv_driver_s_width_test():
    cfg = EnvConfig.from_kwargs(scenario="congested").scenario
    half = 0.5 * (cfg.vehicle_width + cfg.emv_width) + cfg.min_gap_lat  # 2.28 m
    y_emv = 3.5
    # 1: ahead, 0.1 m inside the driver's clearance; 2: just outside it; 3: behind the EMV
    # rear; 4: beyond the look-ahead
    snap = make_snapshot(
        x=[50.0, 60.0, 60.0, 30.0, 50.0 + cfg.emv_lookahead + 10.0],
        lane=[0, 0, 0, 0, 0],
        lat=np.array([y_emv, y_emv - half + 0.1, y_emv - half - 0.1, y_emv, y_emv]) - 1.75,
        length=[7.0, 5.0, 5.0, 5.0, 5.0],
        width=[cfg.emv_width] + [cfg.vehicle_width] * 4,
        is_cv=[False, True, True, True, True],
    )
    np.testing.assert_array_equal(path_potential(snap, cfg, np.arange(1, 5)), [-1, 0, 0, 0])


def _play(env, seed: int, plan):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    shaping, rows = [], []
    while env.agents:
        if plan is None:  # random planner, random refinements
            acts = {
                a: np.array([rng.integers(4), rng.integers(2), *rng.normal(size=2)])
                for a in env.agents
            }
        else:
            acts = dict.fromkeys(env.agents, np.asarray(plan, float))
        _, rewards, _, _, infos = env.step(acts)
        shaping.append([infos[a]["reward_terms"]["path_shaping"] for a in env.possible_agents])
        rows.append(rewards)
    return env.last_episode_metrics, np.array(shaping)


@pytest.mark.slow
def test_every_cv_yielding_away_from_the_rule_s_corridor_lets_the_emv_through(make_env):
    env = make_env(
        EnvConfig.from_kwargs(
            scenario="congested", cv_rate=1.0, action_mode="maneuver", max_vehicles=72
        )
    )
    yielded, _ = _play(env, 1, [0, 0, 0, 0])  # aggressive yield, corridor left of lane 0
    wrong, _ = _play(env, 1, [0, 1, 0, 0])  # everyone to the right: no rescue lane
    random, _ = _play(env, 1, None)
    assert yielded["t_emv"] < 18.0 and not yielded["collided"]
    assert wrong["t_emv"] > 30.0 and random["t_emv"] > 30.0


def _shaped(gamma: float, **changes) -> EnvConfig:
    """``congested`` at 100 % CV in the maneuver mode, paying ``path_shaping`` alone."""
    return EnvConfig.from_kwargs(
        scenario="congested",
        cv_rate=1.0,
        action_mode="maneuver",
        max_vehicles=72,
        reward_weights={"path_shaping": 1.0},
        reward_constants={"shaping_gamma": gamma},
        **changes,
    )


@pytest.mark.slow
def test_path_shaping_pays_a_cv_for_leaving_the_emv_s_path_and_telescopes(make_env):
    gamma = 0.99
    env = make_env(_shaped(gamma))
    _, shaping = _play(env, 2, [0, 0, 0, 0])
    # its sign: +1 when a CV leaves the path, -gamma when it enters, (1 - gamma) while in it
    leave = np.isclose(shaping, 1.0)
    enter = np.isclose(shaping, -gamma)
    assert leave.any()
    steps = {0.0, 1.0, round(-gamma, 6), round(1 - gamma, 6)}
    assert set(np.round(np.unique(shaping), 6)) <= steps
    # potential-based: each slot's discounted sum is -Phi(s_0) (the last potential is 0)
    disc = ((gamma ** np.arange(len(shaping)))[:, None] * shaping).sum(0)
    started_in_path = np.isclose(disc, 1.0)
    assert np.all(started_in_path | np.isclose(disc, 0.0, atol=1e-9))
    assert started_in_path.any() and enter.sum() <= leave.sum()


@pytest.mark.slow
def test_at_the_time_limit_the_potential_stays_for_the_bootstrap(make_env):
    gamma = 0.99
    env = make_env(_shaped(gamma, time_limit=8.0))
    metrics, shaping = _play(env, 2, [2, 0, 0, 0])  # everyone holds: no one leaves the path
    assert not metrics["emv_finished"]  # cut by the clock
    # a CV still in the EMV's path at the cut gets gamma * (-1) - (-1), as on every step
    # before; with Phi(s_T) forced to 0 it was paid +1 for the clock running out
    assert np.isclose(shaping[-1], 1 - gamma).any()
    assert not np.isclose(shaping[-1], 1.0).any()


def test_the_clearance_margin_counts_the_driver_s_blockers_and_zero_is_the_kernel_s():
    from sb3_corridor.envs.reward import corridor_blockers, reward_terms, step_statistics

    cfg = EnvConfig.from_kwargs(scenario="congested").scenario
    rng = np.random.default_rng(0)
    n = 30
    snap = make_snapshot(
        x=np.concatenate([[40.0], rng.uniform(0, 200, n)]),
        lane=np.concatenate([[0], rng.integers(0, 2, n)]),
        lat=np.concatenate([[1.6], rng.uniform(-0.85, 0.85, n)]),
        width=[cfg.emv_width] + [cfg.vehicle_width] * n,
        is_cv=[False] + [True] * n,
    )
    stats = step_statistics(snap, cfg, np.arange(1, n + 1), 50.0)
    assert corridor_blockers(snap, cfg, 50.0, 0.0) == stats.n_block
    wider = corridor_blockers(snap, cfg, 50.0, cfg.min_gap_lat)
    assert wider >= stats.n_block
    consts = RewardConstants.from_any({"corridor_margin": 0.3, "corridor_capacity": 40})
    terms = reward_terms(snap, cfg, consts, stats)
    assert terms["corridor_clearance"] == pytest.approx(1 - wider / 40)


def test_corridor_commit_needs_a_hierarchical_mode_and_is_saved_only_when_on():
    with pytest.raises(ConfigError, match="corridor_commit needs a hierarchical action_mode"):
        EnvConfig.from_kwargs(scenario="congested", action_mode="lateral", corridor_commit=True)
    with pytest.raises(ConfigError, match="corridor_commit must be true, false or platoon"):
        EnvConfig.from_kwargs(scenario="congested", action_mode="maneuver", corridor_commit=1)
    on = EnvConfig.from_kwargs(scenario="congested", action_mode="maneuver", corridor_commit=True)
    assert on.to_dict()["corridor_commit"] is True
    assert "corridor_commit" not in on.replace(corridor_commit=False).to_dict()
    platoon = on.replace(corridor_commit="platoon")
    assert EnvConfig.from_kwargs(**platoon.to_dict()).corridor_commit == "platoon"
    with pytest.raises(ConfigError, match="corridor_commit must be true, false or platoon"):
        on.replace(corridor_commit="everyone")


@pytest.mark.slow
def test_a_committed_corridor_is_drawn_once_knowing_the_emv_and_then_held(make_env):
    """``corridor_commit``: the first decision at which a CV knows the EMV fixes its lane
    (at t = 0 none has its first V2X message yet: nothing is held); a later draw of the
    other lane is ignored, and those decisions read 0.75."""
    from sb3_corridor.envs.observation import COMMITTED_DECISION

    env = make_env(EnvConfig.from_kwargs(scenario="congested", cv_rate=1.0,
                                         action_mode="maneuver", corridor_commit=True))  # fmt: skip
    lay = env.layout
    obs, _ = env.reset(seed=3)
    assert env.platoon_corridor is None  # nothing committed yet
    seen = []
    # draws 0, 0, then 1; every third slot draws 1 first (a minority side)
    first = np.array([float(i % 3 == 0) for i in range(len(env.possible_agents))])
    for t in range(4 * env.config.planner_interval):
        batch = np.stack([obs[a] for a in env.possible_agents])
        seen.append(batch)
        lanes = first if t < 2 * env.config.planner_interval else np.ones_like(first)
        obs, *_ = env.step(
            {
                a: np.array([0.0, lanes[i], 0.0, 0.0])
                for i, a in enumerate(env.possible_agents)
                if a in env.agents
            }
        )
    start, second, later = (seen[i * env.config.planner_interval] for i in (0, 1, 3))

    def on(batch):
        return batch[:, lay.active][:, 0] > 0.5

    assert not (start[on(start), lay.v2x_age][:, 0] < 1.0).any()  # no message yet at t = 0
    np.testing.assert_array_equal(start[on(start), lay.decision][:, 0], 1.0)
    np.testing.assert_array_equal(second[on(second), lay.decision][:, 0], 1.0)  # none held
    knew = on(second) & (second[:, lay.v2x_age][:, 0] < 1.0)
    held = knew & on(later)  # committed to their first draw at the second decision
    assert held.any() and (first[held] == 0).sum() > (first[held] == 1).sum() > 0
    np.testing.assert_array_equal(later[held, lay.corridor][:, 0], first[held])
    np.testing.assert_array_equal(later[held, lay.decision][:, 0], COMMITTED_DECISION)
    assert env.platoon_corridor == 0  # the majority's side: what evaluation records


@pytest.mark.slow
def test_a_platoon_commit_gives_every_slot_the_first_knowing_draw(make_env):
    """``corridor_commit: platoon``: at the first decision at which any CV knows the EMV,
    that CV's draw becomes every slot's lane (the others' draws, of the other lane, are
    ignored), held from then on with every decision reading 0.75."""
    from sb3_corridor.envs.observation import COMMITTED_DECISION

    config = EnvConfig.from_kwargs(scenario="congested", cv_rate=1.0, action_mode="maneuver",
                                   corridor_commit="platoon")  # fmt: skip
    env = make_env(config)
    lay, agents, interval = env.layout, env.possible_agents, config.planner_interval
    obs, _ = env.reset(seed=3)

    def observed():
        batch = np.stack([obs[a] for a in agents])
        return batch, batch[:, lay.active][:, 0] > 0.5

    def play(lanes):
        return env.step({a: np.array([0.0, lanes[i], 0.0, 0.0]) for i, a in enumerate(agents)
                         if a in env.agents})[0]  # fmt: skip

    alternate = (np.arange(len(agents)) % 2).astype(float)
    for t in range(10 * interval):  # up to the first decision with a CV that knows the EMV
        batch, on = observed()
        knows = on & (batch[:, lay.v2x_age][:, 0] < 1.0)
        if t % interval == 0 and knows.any():
            break
        obs = play(alternate)
    drawn = alternate[np.flatnonzero(knows)[0]]
    assert (on & (alternate != drawn)).any()  # some active slots drew the other lane
    obs = play(alternate)
    for _ in range(interval - 1):
        obs = play(1.0 - alternate)
    batch, on = observed()
    np.testing.assert_array_equal(batch[on, lay.corridor][:, 0], drawn)
    np.testing.assert_array_equal(batch[on, lay.decision][:, 0], COMMITTED_DECISION)
    obs = play(1.0 - alternate)  # a later draw of the other lane changes nothing
    batch, on = observed()
    np.testing.assert_array_equal(batch[on, lay.corridor][:, 0], drawn)


def test_own_cv_terms_average_to_the_team_terms_and_a_bad_credit_is_one_line():
    from sb3_corridor.envs.reward import own_cv_terms, reward_terms, step_statistics

    cfg = EnvConfig.from_kwargs(scenario="congested").scenario
    consts = RewardConstants()
    snap = make_snapshot(
        x=[40.0, 60.0, 80.0, 90.0],
        lane=[0, 0, 1, 1],
        speed=[10.0, 2.0, 5.0, 0.5],
        accel=[0.0, -2.0, 1.0, 0.0],
        is_cv=[False, True, True, True],
    )
    rows = np.array([1, 2, 3])
    terms = reward_terms(snap, cfg, consts, step_statistics(snap, cfg, rows, 50.0))
    own = own_cv_terms(snap, rows, consts)
    np.testing.assert_allclose(own["traffic_efficiency"], np.array([2.0, 5.0, 0.5]) / 4.5)
    np.testing.assert_allclose(own["smoothness"], [-0.2, -0.1, 0.0])
    for name, values in own.items():
        assert values.mean() == pytest.approx(terms[name])
    with pytest.raises(ConfigError, match="cv_term_credit must be one of team, own"):
        EnvConfig.from_kwargs(scenario="congested", cv_term_credit="mine")
    on = EnvConfig.from_kwargs(scenario="congested", cv_term_credit="own")
    assert on.to_dict()["cv_term_credit"] == "own"
    assert EnvConfig.from_kwargs(**on.to_dict()).cv_term_credit == "own"
    assert "cv_term_credit" not in on.replace(cv_term_credit="team").to_dict()


@pytest.mark.slow
def test_own_cv_credit_moves_reward_between_slots_and_keeps_their_sum(make_env):
    """``cv_term_credit: own``: per step the slots' rewards sum to the team credit's sum,
    and a slot whose CV is slower than the mean is paid less than the team's reward."""
    paid = {}
    for credit in ("team", "own"):
        env = make_env(EnvConfig.from_kwargs(scenario="congested", cv_rate=0.67,
                                             action_mode="maneuver", max_vehicles=72,
                                             cv_term_credit=credit))  # fmt: skip
        env.reset(seed=3)
        rows, speeds, present = [], [], []
        for t in range(30):  # every strategy in turn: CVs at different speeds
            acts = {a: np.array([t % 4, 0, 0, 0], dtype=np.float32) for a in env.agents}
            _, rewards, *_ = env.step(acts)
            rows.append([rewards[a] for a in env.possible_agents])
            snap, cv_rows = env.simulation.snapshot, env.simulation.cv_rows
            speeds.append(snap.speed[cv_rows])
            present.append(snap.present[cv_rows])
        paid[credit] = np.array(rows)
        env.close()
    moved = paid["own"] - paid["team"]
    np.testing.assert_allclose(moved.sum(axis=1), 0.0, atol=1e-9)
    assert np.abs(moved).max() > 0.1
    here = np.flatnonzero(present[-1])
    last = speeds[-1][here]
    slow, fast = here[np.argmin(last)], here[np.argmax(last)]
    assert last.max() - last.min() > 1.0  # the strategies spread the speeds
    assert moved[-1, slow] < 0 < moved[-1, fast]
