"""RunSettings: one resolution of a run's settings, written to config.yml and read back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from sb3_corridor.run_config import read_run_config, write_run_config
from sb3_corridor.sim.config import ConfigError
from sb3_corridor.training.settings import RunSettings, build_settings
from tests.training.test_train_cli import _train


@pytest.mark.parametrize(
    ("algo", "preset", "scenario", "extra"),
    [
        ("mappo", "quick", "congested", {}),
        ("mappo", None, "paper", {}),
        ("mappo", "quick", "congested-mix", {}),
        ("qmix", "quick", "congested", {}),
        ("maac", "quick", "congested-incident", {"uniform_curriculum": True}),
        ("mappo", "quick", "congested", {"run_overrides": {"pretrain": "heuristic"}}),
    ],
)
def test_config_yml_alone_gives_back_every_setting(tmp_path, algo, preset, scenario, extra):
    """Written and read back, the file resolves to the same settings: env, curriculum,
    fitted policy kwargs, evaluation episodes, warm start, device."""
    settings = build_settings(algo, preset, scenario, seed=4, **extra)
    write_run_config(tmp_path, settings.to_config())
    again = RunSettings.from_config(tmp_path)
    assert again == settings
    assert again.with_seed(5).seed == 5 and again.with_seed(None) is again
    assert again.with_budget(10).n_timesteps == 10 and again.with_budget(None) is again


def test_the_file_names_what_the_settings_resolved_to(tmp_path):
    settings = build_settings("mappo", "quick", "congested", seed=2)
    write_run_config(tmp_path, settings.to_config())
    saved = read_run_config(tmp_path)
    assert saved["env"] == settings.env.to_dict()
    assert saved["eval_env"] == settings.evaluation.config.to_dict()
    assert [s["start"] for s in saved["stages"]] == [s.start for s in settings.stages]
    assert saved["algo_kwargs"]["policy_kwargs"]["observation_layout"]  # fitted
    assert "observation_layout" not in (saved["hyperparams"].get("policy_kwargs") or {})


def test_params_merge_a_mapping_into_the_preset_s():
    """``-params 'policy_kwargs:{corridor_update: option}'`` adds one policy kwarg and keeps
    the preset's others (it replaced the mapping, silently dropping them); a bad option
    setting is one line naming it."""
    base = build_settings("mappo", "quick", "congested").algo_kwargs["policy_kwargs"]
    over = {"policy_kwargs": {"corridor_update": "option"}, "option_min": 3}
    settings = build_settings("mappo", "quick", "congested", algo_overrides=over)
    kwargs = settings.algo_kwargs["policy_kwargs"]
    assert kwargs == {**base, "corridor_update": "option"}
    assert settings.algo_kwargs["option_min"] == 3
    with pytest.raises(ConfigError, match="option_buffer_size must be an int >= 2"):
        build_settings("mappo", "quick", "congested", algo_overrides={"option_buffer_size": 1})


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"corridor_update": "episode"}, "policy_kwargs: corridor_update must be one of joint"),
        ({"planner_dim": 3}, "policy_kwargs: .*unexpected keyword argument 'planner_dim'"),
    ],
)
def test_a_policy_kwarg_the_policy_refuses_is_one_line_before_anything_runs(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        build_settings("mappo", "quick", "congested", algo_overrides={"policy_kwargs": kwargs})
    with pytest.raises(ConfigError, match="corridor_update: option needs mappo, not trpo"):
        over = {"policy_kwargs": {"corridor_update": "option"}}
        build_settings("trpo", "quick", "congested", algo_overrides=over)


def test_another_seed_moves_the_validation_episodes_with_it():
    settings = build_settings("mappo", "quick", "congested", seed=0)
    assert settings.with_seed(1).evaluation.seeds != settings.evaluation.seeds
    fixed = build_settings("mappo", "quick", "congested", eval_overrides={"seed": 7})
    assert fixed.with_seed(1).evaluation.seeds == fixed.evaluation.seeds  # eval.seed fixes them


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (None, "config.yml does not exist"),
        ("[1, 2]", "is not a mapping"),
        ("algo: mappo\n", "lacks n_timesteps, policy"),
        ("a: [\n", "cannot be read"),
    ],
)
def test_a_bad_config_file_is_one_line(tmp_path, text, needle):
    if text is not None:
        (tmp_path / "config.yml").write_text(text)
    with pytest.raises(ConfigError, match=needle):
        RunSettings.from_config(tmp_path)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--preset", "quick"], "drop --preset"),
        (["--env-kwargs", "lanes:3", "--policy", "mlp"], "drop --policy, --env-kwargs"),
        (["--resume"], "drop --resume"),
    ],
)
def test_from_run_refuses_flags_that_change_the_run(tmp_path, capsys, args, needle):
    from sb3_corridor.training import cli

    settings = build_settings("mappo", "quick", "congested")
    write_run_config(tmp_path, settings.to_config())
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--from-run", str(tmp_path), *args])
    assert exit_.value.code == 2 and needle in capsys.readouterr().err


def test_from_run_of_a_missing_run_is_one_line(tmp_path, capsys):
    from sb3_corridor.training import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main(["--from-run", str(tmp_path / "nowhere"), "-f", str(tmp_path)])
    assert exit_.value.code == 2 and "config.yml does not exist" in capsys.readouterr().err


TINY = ["--scenario", "paper", "--preset", "quick", "--policy", "mlp", "--n-envs", "1",
        "-n", "256", "-params", "n_steps:64", "batch_size:256", "n_epochs:1",
        "--eval-freq", "100000", "--eval-episodes", "1", "--num-threads", "1",
        "--no-progress", "-v", "0"]  # fmt: skip


@pytest.mark.slow  # real SUMO
def test_a_saved_config_alone_trains_the_same_run(tmp_path):
    """``--from-run`` of a finished run: the same first rollout (its episodes in
    monitor.csv) and the same weights after the update."""
    first = _train(*TINY, "--seed", "3", "-f", str(tmp_path))
    assert first.returncode == 0, first.stderr[-2000:]
    source = tmp_path / "mappo" / "quick_1"
    (source / "config.yml").rename(tmp_path / "saved.yml")  # the file alone, moved away
    again = _train("--from-run", str(tmp_path / "saved.yml"), "-f", str(tmp_path / "again"))
    assert again.returncode == 0, again.stderr[-2000:]
    copy = tmp_path / "again" / "mappo" / "saved_1"  # named after the file
    assert yaml.safe_load((copy / "config.yml").read_text())["seed"] == 3

    def episodes(run: Path) -> list[str]:
        rows = (run / "monitor.csv").read_text().splitlines()
        return [",".join(r.split(",")[:2] + r.split(",")[3:]) for r in rows[2:]]  # not time

    assert episodes(copy) and episodes(copy) == episodes(source)

    def weights(run: Path) -> dict:
        from sb3_corridor.algos.registry import load_model

        return load_model(run / "final_model.zip").policy.state_dict()

    a, b = weights(source), weights(copy)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    state = [json.loads((r / "run_state.json").read_text()) for r in (source, copy)]
    assert state[0]["timesteps"] == state[1]["timesteps"] > 0


def test_the_path_shaping_s_discount_follows_the_algorithm_s_gamma_unless_named():
    """potential-based shaping leaves the optimum alone only with the learner's discount: a
    study's sampled gamma reaches the env; a named different one is one line"""
    for gamma in (0.98, 0.995):
        tied = build_settings("mappo", "quick", "congested", algo_overrides={"gamma": gamma})
        assert tied.env.reward_weights.path_shaping > 0  # the maneuver design shapes
        assert tied.env.reward_constants.shaping_gamma == gamma
        assert "shaping_gamma" not in str(tied.to_config()["env_kwargs"])  # config as given
    named = {"reward_constants": {"shaping_gamma": 0.99}}
    kept = build_settings("mappo", "quick", "congested", env_kwargs=named)
    assert kept.env.reward_constants.shaping_gamma == 0.99
    with pytest.raises(
        ConfigError,
        match=r"shaping_gamma 0\.99 is not the algorithm's gamma 0\.98",
    ):
        build_settings(
            "mappo", "quick", "congested", algo_overrides={"gamma": 0.98}, env_kwargs=named
        )
    unshaped = build_settings("mappo", "quick", "paper", algo_overrides={"gamma": 0.98},
                              env_kwargs=named)  # fmt: skip
    assert unshaped.env.reward_weights.path_shaping == 0  # no shaping: nothing to tie


def test_the_platoon_s_strategy_numbers_are_mappo_s():
    kwargs = {"policy_kwargs": {"strategy_noise": "episode"}}
    with pytest.raises(ConfigError, match="strategy_noise: episode needs mappo, not trpo"):
        build_settings("trpo", "quick", "congested", algo_overrides=kwargs)
    on = build_settings("mappo", "quick", "congested", algo_overrides=kwargs)
    assert on.algo_kwargs["policy_kwargs"]["strategy_noise"] == "episode"
    assert on.algo_kwargs["policy_kwargs"]["corridor_credit"] == "effect"  # merged
