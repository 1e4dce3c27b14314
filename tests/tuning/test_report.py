"""The study report (``tune --report``): the preset as trial 0, the verdict rule, the
Markdown of a study (no training: trials are made with Optuna's ``create_trial``)."""

from __future__ import annotations

import argparse

import optuna
import pytest
from optuna.distributions import FloatDistribution

from sb3_corridor.tuning.objective import TuneSettings, baseline_trial
from sb3_corridor.tuning.report import PRESET_ATTR, build, render, verdict
from sb3_corridor.tuning.samplers import SAMPLERS, params_to_hyperparams


def _settings(tmp_path, **kw) -> TuneSettings:
    base = dict(algo="mappo", study_dir=str(tmp_path), n_timesteps=8e5, eval_freq=50_000,
                eval_episodes=10, preset="quick", scenario="congested",
                time_budget=600.0)  # fmt: skip
    return TuneSettings(**{**base, **kw})


def test_the_baseline_trial_reproduces_the_preset(tmp_path):
    params, outside = baseline_trial(_settings(tmp_path))
    assert outside == []
    algo, env = params_to_hyperparams("mappo", params)  # what the enqueued trial trains
    assert algo["learning_rate"] == 3e-4 and algo["n_epochs"] == 5 and algo["ent_coef"] == 0.01
    assert env["reward_weights"]["path_shaping"] == 2.0  # the congested-quick preset's
    assert env["reward_weights"]["emv_progress"] == 5.0
    # every parameter the sampler draws is set, so Optuna's enqueued trial samples nothing
    study = optuna.create_study()
    study.enqueue_trial(params)
    trial = study.ask()
    assert SAMPLERS["mappo"](trial)[0] == algo


def test_a_preset_outside_the_search_space_is_said(tmp_path):
    settings = _settings(tmp_path, preset=None, scenario="paper")
    params, outside = baseline_trial(settings)
    assert not outside  # the default block is inside it ...
    from sb3_corridor.tuning import samplers

    algo = {**params_to_hyperparams("mappo", params)[0], "learning_rate": 1.0}
    _, outside = samplers.preset_params("mappo", algo, samplers.RewardWeights())
    assert outside == ["learning_rate=1.0"]  # ... a learning rate of 1 is not


@pytest.mark.parametrize(
    ("columns", "pooled", "adopt", "needle"),
    [
        ({"a": {"ci95": [-2, -1]}}, {"mean": -1.5, "ci95": [-2, -1]}, True, "by 1.50 s"),
        ({"a": {"ci95": [-2, 1]}}, {"mean": -0.5, "ci95": [-2, 1]}, False, "includes 0"),
        (
            {"a": {"ci95": [-3, -2]}, "b": {"ci95": [0.1, 0.5]}},
            {"mean": -1.0, "ci95": [-1.5, -0.5]},
            False,
            "slower than the preset at b",
        ),
        ({}, {"mean": None}, False, "no paired"),
    ],
)
def test_the_best_trial_is_adopted_only_if_it_wins_on_held_out_episodes(
    columns, pooled, adopt, needle
):
    ok, text = verdict(columns, pooled)
    assert ok is adopt and needle in text


def _study(scores: list[float]) -> optuna.Study:
    study = optuna.create_study()
    for i, score in enumerate(scores):
        study.add_trial(optuna.trial.create_trial(
            params={"learning_rate": 1e-4 * (i + 1), "ent_coef": 0.01 / (i + 1)},
            distributions={"learning_rate": FloatDistribution(1e-5, 1e-2, log=True),
                           "ent_coef": FloatDistribution(1e-4, 0.1, log=True)},
            value=score, intermediate_values={50_000: score + 1, 100_000: score},
            user_attrs={PRESET_ATTR: True} if i == 0 else {},
        ))  # fmt: skip
    return study


def test_the_report_names_the_best_trial_the_preset_and_why_no_check_ran(tmp_path, monkeypatch):
    from sb3_corridor.results import report

    meta = {"date": "today", "commit": "abc", "dirty": False, "machine": "here", "python": "3"}
    monkeypatch.setattr(report, "provenance", lambda argv: dict(meta))  # git: a subprocess
    study = _study([30.0, 25.0, 28.0, 35.0, 26.0])
    args = argparse.Namespace(sampler="tpe", pruner="median", heldout_episodes=100,
                              heldout_seed=1, n_jobs=2)  # fmt: skip
    md = tmp_path / "tuning.md"
    data = build(study, _settings(tmp_path), args, ["--n-trials", "0"], md)
    text = render(data)
    assert data["meta"]["command"] == "python -m sb3_corridor.tune --n-trials 0"
    assert "| parameter | preset (trial 0) | best (trial 1) |" in text
    assert "| **score** | 30.00 | 25.00 |" in text
    assert "5 complete" in text and "10 wall-clock minutes" in text
    assert "PED-ANOVA over the 5 complete trials" in text
    from sb3_corridor.tuning.report import write

    write(data, md)  # and the folder's index lists it beside the other reports
    index = (tmp_path / "README.md").read_text()
    assert "[Tuning: study " in index and "(tuning.md)" in index
    # the models of the trials are not there: the held-out check says so, nothing is claimed
    assert "model(s) not on this machine" in data["heldout"] and "adopted" not in text
    assert set(data["importances"]) == {"learning_rate", "ent_coef"}
    assert (tmp_path / data["figure"]).is_file()
    # a study whose best trial is the preset has nothing to adopt
    data = build(_study([20.0, 25.0, 28.0]), _settings(tmp_path), args, [], md)
    assert "the best trial is the preset itself" in data["heldout"]
    assert "too few" not in render(data)


def test_the_report_states_the_settings_the_trials_ran_with_not_its_own(tmp_path, monkeypatch):
    """A report command's -n or --eval-freq need not be the trials': the line stored in
    the study by the command that ran them is the one reported."""
    from sb3_corridor.results import report
    from sb3_corridor.tuning.report import SETTINGS_ATTR, settings_line

    monkeypatch.setattr(report, "provenance", lambda argv: {"date": "today"})
    args = argparse.Namespace(sampler="tpe", pruner="median", heldout_episodes=100,
                              heldout_seed=1, n_jobs=2)  # fmt: skip
    study = _study([30.0, 25.0])
    ran = settings_line(_settings(tmp_path), args, 150_000)
    assert "pruner median (from 1.5e+05 agent-steps on)" in ran
    study.set_user_attr(SETTINGS_ATTR, ran)
    other = TuneSettings("mappo", str(tmp_path), 1000, 500, 1, preset="quick")
    data = build(study, other, args, [], tmp_path / "t.md")
    assert data["settings"] == ran
