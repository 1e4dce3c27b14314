"""A saved model and the env that fits it, from one reading (``sb3_corridor.saved``)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from sb3_corridor.algos import MAPPO
from sb3_corridor.algos.registry import load_model
from sb3_corridor.envs.actions import model_action_mode
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.pretrained import index, model_file
from sb3_corridor.saved import SavedModel

SHIPPED = [f"pretrained:{name}" for name in index()]


@pytest.mark.parametrize("policy", SHIPPED)
def test_a_shipped_model_reads_as_what_it_loads_as(policy):
    saved = SavedModel.read(policy)
    model = saved.load()
    assert isinstance(model, MAPPO) and saved.algo_class is MAPPO
    assert saved.action_mode == model_action_mode(model)
    assert saved.trained_env == {"scenario": index()[saved.name]["scenario"]}
    # the env it makes has the model's spaces exactly (built, not started: no SUMO here)
    env = saved.make_env()
    try:
        trained = EnvConfig.from_kwargs(scenario=index()[saved.name]["scenario"])
        assert env.config.scenario == trained.scenario
        assert env.observation_space(env.possible_agents[0]) == model.observation_space
        assert env.action_space(env.possible_agents[0]) == model.action_space
    finally:
        env.close()


def test_a_scenario_override_keeps_the_model_fit():
    saved = SavedModel.read("pretrained:congested-hier-gat")
    config = saved.env_config(cv_rate=0.33, vehicles="6-9")
    assert config.scenario.cv_rate == (0.33, 0.33)
    assert (config.action_mode, config.max_vehicles) == (saved.action_mode, saved.max_vehicles)
    with pytest.raises(ValueError, match="trained with V2X observations"):
        saved.env_config(EnvConfig())  # paper has no V2X fields


def test_a_run_folder_model_gets_its_training_env(tmp_path):
    """``best_model.zip`` in a run folder: the scenario of its ``config.yml``."""
    shutil.copy(model_file("pretrained:congested-hier-gat"), tmp_path / "best_model.zip")
    trained = EnvConfig.from_kwargs(scenario="congested", cv_rate=0.67)
    config_yml = {"algo": "mappo", "eval_env": trained.to_dict()}
    (tmp_path / "config.yml").write_text(yaml.safe_dump(config_yml))
    config = SavedModel.read(tmp_path / "best_model.zip").env_config()
    assert config.scenario == trained.scenario and not config.corridor_commit
    # a model trained with its corridor committed is run so, on any scenario given
    committed = trained.replace(action_mode="maneuver", corridor_commit=True)
    config_yml["eval_env"] = committed.to_dict()
    (tmp_path / "config.yml").write_text(yaml.safe_dump(config_yml))
    saved = SavedModel.read(tmp_path / "best_model.zip")
    assert saved.env_config().corridor_commit
    assert saved.env_config(EnvConfig.from_kwargs(scenario="congested-heavy")).corridor_commit


def test_predict_on_its_env_observations():
    """The README's call: a shipped model acts on observations of the env it makes."""
    saved = SavedModel.read("pretrained:paper-hier-gat")
    model = saved.load()
    obs = np.zeros((3, *model.observation_space.shape), np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (3, *model.action_space.shape)


def test_the_file_is_read_once_for_loading(monkeypatch):
    """``load`` reuses what ``read`` rebuilt: the zip's data is not parsed again."""
    from sb3_corridor.algos import registry

    saved = SavedModel.read("pretrained:paper-hier-gat")
    calls = []
    monkeypatch.setattr(registry, "read_model_data", lambda p: calls.append(p) or {})
    saved.load()
    assert calls == []
    monkeypatch.undo()
    assert model_action_mode(load_model(saved.path)) == saved.action_mode


@pytest.mark.parametrize(
    ("policy", "needle"),
    [
        ("pretrained:nope", "no pretrained model 'nope'"),
        ("/nonexistent/model.zip", "does not exist"),
    ],
)
def test_a_bad_name_is_one_line(policy, needle):
    with pytest.raises(ValueError, match=needle):
        SavedModel.read(policy)


@pytest.mark.slow
@pytest.mark.parametrize("policy", SHIPPED)
def test_a_shipped_model_acts_in_its_vec_env(policy):
    """Real SUMO: the vector env the model makes steps with the model's actions."""
    saved = SavedModel.read(policy)
    model = saved.load()
    vec = saved.make_vec_env()
    try:
        obs = vec.reset()
        for _ in range(3):
            actions, _ = model.predict(obs, deterministic=True)
            obs, *_ = vec.step(actions)
        assert obs.shape == (vec.num_envs, *model.observation_space.shape)
    finally:
        vec.close()


def test_a_model_s_options_parse_like_a_baseline_s():
    from sb3_corridor.saved import model_spec

    assert model_spec("run/best_model.zip") == ("run/best_model.zip", {})
    assert model_spec("run/best_model.zip{corridor: 1}") == ("run/best_model.zip", {"corridor": 1})
    assert model_spec("pretrained:congested-hier-gat{corridor: 0}")[1] == {"corridor": 0}
    assert model_spec("heuristic{reaction_distance: 300}")[1] == {}  # a baseline's own
    for bad, match in (
        ("m.zip{corridor: 1", "write the options as a mapping"),
        ("m.zip{side: 1}", r"unknown option\(s\) \['side'\]"),
        ("m.zip{corridor: -1}", "corridor must be a lane index >= 0"),
        ("m.zip{corridor: left}", "corridor must be a lane index >= 0"),
    ):
        with pytest.raises(ValueError, match=match):
            model_spec(bad)


def test_a_model_with_its_corridor_fixed_plays_that_lane():
    """``{corridor: K}``: the planner's corridor entry of every action is K, the rest the
    model's own for that plan (fixed to the lane it picks anyway: its own actions); a lane
    the scenario lacks is one line."""
    from types import SimpleNamespace

    import torch

    from sb3_corridor.evaluation.runner import _PolicyRunner

    fixed = SavedModel.read("pretrained:congested-hier-gat{corridor: 1}")
    assert fixed.corridor == 1 and fixed.name == "congested-hier-gat"
    assert SavedModel.read("pretrained:congested-hier-gat").corridor is None
    with pytest.raises(ValueError, match="corridor 2 is not one of the scenario's 2 lanes"):
        SavedModel.read("pretrained:congested-hier-gat{corridor: 2}").env_config()
    made = fixed.make_env()  # built, not started: no SUMO
    try:
        space = made.observation_space(made.possible_agents[0])
        space.seed(0)
        torch.manual_seed(0)
        obs = {}
        for a in made.possible_agents:
            row = space.sample()
            row[made.layout.active] = 1.0
            row[made.layout.decision] = 1.0
            obs[a] = row
        env = SimpleNamespace(possible_agents=made.possible_agents, agents=made.possible_agents,
                              config=made.config, layout=made.layout)  # fmt: skip
        for lane in (0, 1):
            runner = _PolicyRunner(f"pretrained:congested-hier-gat{{corridor: {lane}}}")
            acts = runner.actions(env, obs)
            assert {float(v[1]) for v in acts.values()} == {float(lane)}
        own = _PolicyRunner("pretrained:congested-hier-gat").actions(env, obs)
        a = made.possible_agents[0]
        lane = int(own[a][1])  # fixed to the lane it chose itself: its own actions
        same = _PolicyRunner(f"pretrained:congested-hier-gat{{corridor: {lane}}}")
        np.testing.assert_allclose(same.actions(env, obs)[a], own[a])
        other = _PolicyRunner(f"pretrained:congested-hier-gat{{corridor: {1 - lane}}}")
        assert other._model.policy.fixed_corridor == 1 - lane  # the controller refines for it
    finally:
        made.close()
