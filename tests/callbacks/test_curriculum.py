"""Curriculum stages and their way into env processes (the schedule file)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.callbacks.curriculum import (
    PAPER_STAGES,
    CurriculumCallback,
    parse_stages,
    uniform_stage,
    write_schedule,
)
from sb3_corridor.envs import CorridorParallelEnv
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.sim.config import ConfigError


def test_paper_stages_scale_with_the_budget():
    cb = CurriculumCallback(PAPER_STAGES, "/dev/null", total_timesteps=1000, slots_per_env=9)
    assert [cb.stage_at(t) for t in (0, 299, 300, 699, 700, 1000)] == [0, 0, 1, 1, 2, 2]
    (only,) = uniform_stage(PAPER_STAGES)
    assert only.vehicles == (6, 18) and only.cv_rate == (0.0, 1.0)


def test_bad_stages_are_rejected():
    with pytest.raises(ConfigError, match="start at 0"):
        parse_stages([{"start": 0.5, "vehicles": "6-9", "cv_rate": 1.0}])
    with pytest.raises(ConfigError, match="start"):
        parse_stages([{"start": 1.5, "vehicles": "6-9", "cv_rate": 1.0}])


@pytest.mark.slow
def test_env_follows_the_schedule_file(tmp_path):
    path = str(tmp_path / "curriculum.json")
    env = CorridorParallelEnv(vehicles="3-12", cv_rate="0-1", n_agent_slots=12, schedule_file=path)
    try:
        env.reset(seed=0)  # no file yet: the config's ranges
        write_schedule(path, parse_stages([{"start": 0, "vehicles": 4, "cv_rate": 1.0}])[0])
        for seed in range(3):
            env.reset(seed=seed)
            assert env.episode_spec.n_vehicles == 4 and env.episode_spec.n_cvs == 4
        write_schedule(path, parse_stages([{"start": 0, "vehicles": 30, "cv_rate": 1.0}])[0])
        with pytest.raises(ConfigError, match=r"max_vehicles|agent slots"):
            env.reset(seed=0)
    finally:
        env.close()


@pytest.mark.slow
def test_schedule_reaches_envs_in_subprocesses(tmp_path):
    path = str(tmp_path / "curriculum.json")
    write_schedule(path, parse_stages([{"start": 0, "vehicles": 5, "cv_rate": 1.0}])[0])
    vec = make_vec_env(
        vehicles="3-12",
        cv_rate="0-1",
        n_agent_slots=12,
        n_envs=2,
        n_cpus=2,
        schedule_file=path,
        max_vehicles=13,
    )
    try:
        obs = vec.reset()
        mask = obs[:, -13:]
        active = obs[:, 0] > 0.5
        assert active.sum() == 2 * 5
        assert np.all(mask[active].sum(1) == 6)  # 5 vehicles + the EMV in both processes
    finally:
        vec.close()


def test_the_example_presets_follow_the_paper_levels():
    from pathlib import Path

    import yaml

    from sb3_corridor.envs.scenarios import PAPER_LEVELS, paper_vehicles

    root = Path(__file__).resolve().parents[2] / "zoo_configs"
    for name, level in (("simple", "light"), ("medium", "medium"), ("complex", "heavy")):
        preset = yaml.safe_load((root / f"{name}.yml").read_text())
        lo, hi = PAPER_LEVELS[level][1]
        assert str(preset["vehicles"]) == paper_vehicles(level), name
        assert [float(x) for x in str(preset["cv_rate"]).split("-")] == [lo, hi], name
