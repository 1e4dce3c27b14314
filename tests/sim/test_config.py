"""Validation of scenario / env configuration: one clear error per bad value."""

from __future__ import annotations

import pytest

from sb3_corridor.envs import EnvConfig
from sb3_corridor.sim.config import ConfigError, ScenarioConfig, parse_range


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"road_length": -10.0}, "road_length"),
        ({"road_length": float("nan")}, "road_length"),
        ({"lanes": 0}, "lanes"),
        ({"lanes": 1.5}, "lanes"),
        ({"cv_rate": 1.2}, "cv_rate"),
        ({"cv_rate": "-0.1-0.5"}, "cv_rate"),
        ({"vehicles": 39}, "vehicles"),  # 2 lanes x floor(200 / 10.5) = 38 fit
        ({"vehicles": "a-b"}, "vehicles"),
        ({"vehicles": "9-6"}, "vehicles"),
        ({"vehicles": -1}, "vehicles"),
        ({"emv_speed": 0.0}, "emv_speed"),
        ({"step_length": 0.0}, "step_length"),
        ({"time_limit": -1.0}, "time_limit"),
        ({"emv_depart_pos": -200.0}, "emv_depart_pos"),
        ({"emv_depart_pos": 10.0}, "emv_depart_pos"),
        ({"emv_lane": 2}, "emv_lane"),
        ({"lane_width": 2.0}, "lane_width"),
        ({"speed_range": (2.0, 20.0)}, "speed_range"),
        ({"hv_sigma": 2.0}, "hv_sigma"),
    ],
)
def test_bad_scenario_value_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        ScenarioConfig(**kwargs)
    assert str(err.value).startswith(field)


def test_capacity_bound_is_tight():
    assert ScenarioConfig(vehicles=38).capacity == 38
    with pytest.raises(ConfigError, match="at most 38"):
        ScenarioConfig(vehicles=39)


@pytest.mark.parametrize(
    ("text", "cast", "expected"),
    [
        ("6-9", int, (6, 9)),
        ("7", int, (7, 7)),
        (3, int, (3, 3)),
        ([1, 2], int, (1, 2)),
        ("0.33-0.67", float, (0.33, 0.67)),
        ("0.5:1", float, (0.5, 1.0)),
        (0.2, float, (0.2, 0.2)),
    ],
)
def test_parse_range(text, cast, expected):
    assert parse_range(text, "x", cast) == expected


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_vehicles": 5}, "max_vehicles"),
        ({"n_agent_slots": 3, "vehicles": 9}, "n_agent_slots"),
        ({"n_agent_slots": 0}, "n_agent_slots"),
        ({"backend": "fast"}, "backend"),
        ({"cv_mode": "auto"}, "cv_mode"),
        ({"reward_weights": [1, 2]}, "reward_weights"),
        ({"reward_weights": {"speed": 1.0}}, "reward_weights"),
    ],
)
def test_bad_env_value_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        EnvConfig.from_kwargs(**kwargs)
    assert str(err.value).startswith(field)


def test_unknown_option_is_rejected_with_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown environment option.*'vehicels'"):
        EnvConfig.from_kwargs(vehicels=9)


def test_replace_keeps_validation_and_derived_slots():
    cfg = EnvConfig.from_kwargs(vehicles=9, cv_rate=1.0)
    assert cfg.agent_slots == 9
    bigger = cfg.replace(vehicles="12-18")
    assert bigger.agent_slots == 18
    with pytest.raises(ConfigError):
        cfg.replace(lanes=0)


def test_bad_time_penalty():
    with pytest.raises(ConfigError, match="time_penalty"):
        EnvConfig.from_kwargs(time_penalty=-1)


def test_bad_cv_max_speed():
    with pytest.raises(ConfigError, match="cv_max_speed"):
        ScenarioConfig(cv_max_speed=20.0)
