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
