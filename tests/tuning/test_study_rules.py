"""How a study is run, without training: exact trial counts, distinct samplers per worker
and machine, stale trials, configuration errors kept on the trial. No SUMO."""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

from sb3_corridor.sim.config import ConfigError
from sb3_corridor.tuning import objective as objective_module
from sb3_corridor.tuning import study as study_module
from sb3_corridor.tuning.objective import CONFIG_ERROR, TuneSettings


def _settings(tmp_path, **kw) -> TuneSettings:
    return TuneSettings("mappo", str(tmp_path), 600, 600, 1, preset="quick", **kw)


def test_a_worker_counts_other_workers_running_trials(tmp_path, monkeypatch):
    """Two trials finished and one running elsewhere: a worker for 4 runs exactly one."""
    args = ("s", None, str(tmp_path), "random", "none", 0, 0)
    study = study_module.open_study(*args)
    for _ in range(2):
        study.tell(study.ask(), 1.0)
    study.ask()  # another worker's (or machine's) trial, still running
    ran = []
    monkeypatch.setattr(study_module, "objective", lambda t, s: ran.append(t.number) or 0.5)
    study_module._worker(_settings(tmp_path), args, 0, 4)
    assert ran == [3]


def test_a_worker_replaces_failed_trials_but_stops_on_a_configuration_error(tmp_path, monkeypatch):
    args = ("s", None, str(tmp_path), "random", "none", 0, 0)
    calls = []

    def flaky(trial, settings):
        calls.append(trial.number)
        if len(calls) == 1:
            raise RuntimeError("a crash")  # replaced by a new trial
        trial.set_user_attr(CONFIG_ERROR, "hyperparams: gamma must be ...")
        raise ConfigError("hyperparams: gamma must be ...")

    monkeypatch.setattr(study_module, "objective", flaky)
    study_module._worker(_settings(tmp_path), args, 0, 5)
    study = study_module.open_study(*args)
    assert calls == [0, 1]
    assert study_module.config_errors(study) == ["hyperparams: gamma must be ..."]


def test_sampler_seeds_differ_per_worker_and_per_machine(monkeypatch):
    seeds = {study_module.worker_seed(0, i) for i in range(4)}
    assert len(seeds) == 4
    here = study_module.worker_seed(0, 0)
    monkeypatch.setattr(study_module.socket, "gethostname", lambda: "other-machine")
    assert study_module.worker_seed(0, 0) != here  # the same command on another machine


def test_trials_left_running_by_a_killed_run_are_failed(tmp_path):
    study = study_module.open_study("s", None, str(tmp_path), "random", "none", 0)
    study.ask()
    assert study_module.fail_stale_trials(study) == [0]
    assert study.trials[0].state == TrialState.FAIL


def test_a_live_worker_s_trial_is_not_failed_a_dead_one_s_is(tmp_path):
    import os
    import socket

    def exists(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    dead = next(p for p in range(2**22 - 1, 1000, -1) if not exists(p))  # no such process
    study = study_module.open_study("s", None, str(tmp_path), "random", "none", 0)
    host = socket.gethostname()
    for pid in (os.getpid(), dead):
        study.ask().set_user_attr(study_module.WORKER_ATTR, f"{host}:{pid}")
    assert study_module.fail_stale_trials(study) == [1]
    assert [t.state for t in study.trials] == [TrialState.RUNNING, TrialState.FAIL]


def test_a_sampled_value_the_run_refuses_is_kept_on_the_trial(tmp_path, monkeypatch):
    monkeypatch.setitem(objective_module.SAMPLERS, "mappo", lambda trial: ({"n_epochs": -1}, {}))
    trial = optuna.create_study().ask()
    with pytest.raises(ConfigError, match="n_epochs must be"):
        objective_module.objective(trial, _settings(tmp_path))
    assert "n_epochs must be" in trial.user_attrs[CONFIG_ERROR]


def test_a_storage_that_does_not_open_is_one_line(tmp_path):
    with pytest.raises(study_module.StorageError, match="cannot open 'foo://bar'") as err:
        study_module.make_storage("foo://bar", tmp_path)
    assert "\n" not in str(err.value)
    # a missing folder of an SQLite file is created
    study_module.make_storage(f"sqlite:///{tmp_path}/new/dir/x.db", tmp_path)
    assert (tmp_path / "new" / "dir" / "x.db").exists()


def test_a_preset_with_path_shaping_keeps_it_sampled_and_exported(tmp_path):
    from sb3_corridor.tuning.objective import preset_shaping
    from sb3_corridor.tuning.samplers import SAMPLERS, params_to_hyperparams, with_shaping

    congested = _settings(tmp_path, scenario="congested")
    assert preset_shaping(congested) == pytest.approx(2.0)  # the maneuver design's weight
    assert preset_shaping(_settings(tmp_path, scenario="paper")) == 0.0  # paper's quick: none
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(0)).ask()
    env = with_shaping(trial, SAMPLERS["mappo"](trial)[1], 2.0)
    weights = env["reward_weights"]
    assert 0.4 <= weights["path_shaping"] <= 10.0 and len(weights) == 6
    _, exported = params_to_hyperparams("mappo", trial.params)
    assert exported["reward_weights"] == pytest.approx(weights)
    plain = optuna.create_study().ask()
    assert (
        "path_shaping"
        not in with_shaping(plain, SAMPLERS["mappo"](plain)[1], 0.0)["reward_weights"]
    )


def test_a_time_budget_stops_the_trial_at_its_first_evaluation_after_it(tmp_path, monkeypatch):
    seen = []

    class FakeRun:
        class evaluation:  # stands in for the run's evaluation callback
            best_score = 30.0

        def train(self, progress_bar, on_evaluation):
            for k, wall in enumerate((50.0, 110.0, 130.0, 190.0)):
                seen.append(wall)
                if not on_evaluation({"score": 40.0 - k, "timesteps": 100 * k, "wall_s": wall}):
                    return

    monkeypatch.setattr(objective_module, "trial_run", lambda *a, **k: FakeRun())
    trial = optuna.create_study(pruner=optuna.pruners.NopPruner()).ask()
    score = objective_module.objective(trial, _settings(tmp_path, time_budget=120.0))
    assert seen == [50.0, 110.0, 130.0] and score == 30.0


def test_the_median_pruner_waits_a_third_of_the_evaluations_by_default(tmp_path):
    from sb3_corridor.tuning.cli import pruner_warmup

    settings = TuneSettings("mappo", str(tmp_path), 800_000, 50_000, 1, preset="quick")
    assert pruner_warmup(None, settings) == 5 * 50_000  # 16 evaluations // 3
    assert pruner_warmup(0, settings) == 0 and pruner_warmup(2, settings) == 100_000
    with pytest.raises(ConfigError, match="--pruner-warmup must be >= 0"):
        pruner_warmup(-1, settings)
    pruner = study_module.make_pruner("median", 250_000)
    study = optuna.create_study(pruner=pruner)
    for value in (1.0, 1.0, 1.0):  # three finished trials: the pruner's startup
        trial = study.ask()
        trial.report(value, 50_000)
        trial.report(value, 250_000)
        study.tell(trial, value)
    worse = study.ask()
    worse.report(9.0, 50_000)
    assert not worse.should_prune()  # before the warm-up's end
    worse.report(9.0, 250_000)
    assert worse.should_prune()
