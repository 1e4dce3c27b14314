"""Optuna tuning: two worker processes on one study (embedded and PostgreSQL), pruning,
export of the best trial."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time

import optuna
import pytest

from ..workers import kill_a_simulation_worker

# the paper's scenario: the study mechanics on the fastest episodes (congested is the default)
TINY = ["--algo", "mappo", "--scenario", "paper", "--preset", "quick", "-n", "600",
        "--eval-freq", "600", "--eval-episodes", "1", "--n-envs", "1", "--no-progress"]  # fmt: skip


def _tune(*args):
    return subprocess.run(
        [sys.executable, "-m", "sb3_corridor.tune", *TINY, *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _check_study(study: optuna.Study, n: int) -> None:
    trials = study.get_trials(deepcopy=False)
    numbers = [t.number for t in trials]
    assert sorted(numbers) == list(range(n))  # none lost, none duplicated
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    keys = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(keys)) == n  # every worker sampled its own parameters
    assert all("w_emv_progress" in t.params for t in trials)  # env kwargs are tuned too


@pytest.mark.slow
def test_two_workers_share_an_embedded_study_and_export(tmp_path):
    from optuna.storages.journal import JournalFileBackend

    res = _tune("--n-trials", "4", "--n-jobs", "2", "-f", str(tmp_path), "--pruner", "none")
    assert res.returncode == 0, res.stderr[-1500:]
    journal = tmp_path / "tune" / "mappo" / "mappo_quick" / "journal.log"
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(journal)))
    study = optuna.load_study(study_name="mappo_quick", storage=storage)
    _check_study(study, 4)
    # rerunning continues the study: nothing is rerun when the target is met
    again = _tune("--n-trials", "4", "-f", str(tmp_path), "--pruner", "none")
    assert again.returncode == 0 and "4 finished trials" in again.stdout
    yml = tmp_path / "mappo.yml"
    shutil.copy(os.path.join(os.path.dirname(__file__), "../../hyperparams/mappo.yml"), yml)
    out = _tune("--n-trials", "0", "-f", str(tmp_path), "--export", str(yml))
    assert out.returncode == 0, out.stderr[-800:]
    from sb3_corridor.training.hyperparams import load_hyperparams

    tuned = load_hyperparams("mappo", "tuned", str(yml))
    best = study.best_trial.params
    assert tuned["learning_rate"] == pytest.approx(best["learning_rate"])
    weights = tuned["env_kwargs"]["reward_weights"]
    assert weights["emv_progress"] == pytest.approx(best["w_emv_progress"])
    assert float(tuned["n_timesteps"]) == 4.0e5  # the quick block it was tuned from
    assert "default:" in yml.read_text() and "# MAPPO hyperparameters" in yml.read_text()


@pytest.mark.slow  # a real SUMO worker of a trial is killed
def test_a_trial_whose_simulation_worker_is_killed_completes(tmp_path):
    """The trial's vec env restarts the worker (``envs.vec``): the trial is COMPLETE, not
    failed and replaced, and the study says it once."""
    cmd = [
        sys.executable,
        "-m",
        "sb3_corridor.tune",
        *TINY,
        "-n",
        "20000",
        "--n-envs",
        "2",
        "--eval-freq",
        "10000",
        "--n-trials",
        "1",
        "--pruner",
        "none",
        "-f",
        str(tmp_path),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    monitor = tmp_path / "tune" / "mappo" / "mappo_quick" / "trial_0" / "monitor.csv"

    def under_way() -> bool:  # the trial's first episodes are logged: it trains
        return monitor.exists() and len(monitor.read_text().splitlines()) > 3

    try:
        kill_a_simulation_worker(proc.pid, under_way)
        text = proc.communicate(timeout=600)[0]
    finally:
        proc.kill()
    assert proc.returncode == 0, text[-3000:]
    assert text.count("simulation worker died") == 1
    from optuna.storages.journal import JournalFileBackend

    journal = tmp_path / "tune" / "mappo" / "mappo_quick" / "journal.log"
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(journal)))
    trials = optuna.load_study(study_name="mappo_quick", storage=storage).get_trials()
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE]


@pytest.mark.slow
def test_a_pruned_trial_stops_its_training(tmp_path):
    from sb3_corridor.tuning.objective import TuneSettings, objective

    class AlwaysPrune(optuna.pruners.BasePruner):
        def prune(self, study, trial):
            return True

    settings = TuneSettings("mappo", str(tmp_path), 2400, 600, 1, preset="quick", n_envs=1)
    study = optuna.create_study(pruner=AlwaysPrune())
    study.optimize(lambda t: objective(t, settings), n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert list(trial.intermediate_values) == [
        trial.intermediate_values and min(trial.intermediate_values)
    ]
    import json

    evals = json.loads((tmp_path / "trial_0" / "evaluations.json").read_text())
    assert len(evals) == 1  # stopped after the first of 4 evaluations


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres(tmp_path):
    """A throwaway PostgreSQL server on loopback (skipped where PostgreSQL is missing)."""
    url = os.environ.get("SB3_CORRIDOR_TEST_POSTGRES")
    if url:
        yield url
        return
    initdb, pg_ctl = shutil.which("initdb"), shutil.which("pg_ctl")
    pytest.importorskip("psycopg")
    if not (initdb and pg_ctl):
        pytest.skip("PostgreSQL (initdb, pg_ctl) is not installed")
    import tempfile
    from pathlib import Path

    # not under tmp_path: pytest's base folder is private to its user
    data = Path(tempfile.mkdtemp(prefix="sb3c_pg_"))
    prefix = []
    if os.geteuid() == 0:  # initdb refuses root: run the server as the postgres user
        if shutil.which("runuser") is None:
            pytest.skip("running as root without runuser")
        shutil.chown(data, "postgres")
        prefix = ["runuser", "-u", "postgres", "--"]
    port = _free_port()
    run = lambda *a: subprocess.run([*prefix, *a], capture_output=True, text=True, timeout=120)  # noqa: E731
    init = run(initdb, "-D", str(data), "-A", "trust", "-U", "postgres")
    if init.returncode:
        shutil.rmtree(data, ignore_errors=True)
        pytest.skip(f"initdb failed: {init.stderr[-300:]}")
    start = run(pg_ctl, "-D", str(data), "-l", str(data / "log"), "-w", "-o",
                f"-p {port} -k {data} -h 127.0.0.1", "start")  # fmt: skip
    if start.returncode:
        pytest.skip(f"PostgreSQL did not start: {start.stderr[-300:]}")
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        run(pg_ctl, "-D", str(data), "-m", "fast", "stop")
        shutil.rmtree(data, ignore_errors=True)


@pytest.mark.slow
def test_two_workers_share_a_postgresql_study(tmp_path, postgres):
    res = _tune("--n-trials", "2", "--n-jobs", "2", "-f", str(tmp_path), "--storage", postgres,
                "--study-name", "pg_study", "--pruner", "none")  # fmt: skip
    assert res.returncode == 0, res.stderr[-1500:]
    time.sleep(0.1)
    _check_study(optuna.load_study(study_name="pg_study", storage=postgres), 2)


def test_export_replaces_a_tuned_block_and_keeps_the_rest(tmp_path):
    import yaml

    from sb3_corridor.tuning.export import export_block

    yml = tmp_path / "algo.yml"
    yml.write_text(
        "# header\ndefault:\n  a: 1\ntuned:\n  b: 2\n# inside\n  c: 3\n\n"
        "# the quick block\nquick:\n  n: 4\n"
    )
    for value in (5, 6):
        export_block(yml, {"b": value, "env_kwargs": {"w": [1.0, 2.0]}}, f"best trial #{value}")
    text = yml.read_text()
    assert yaml.safe_load(text) == {
        "default": {"a": 1},
        "quick": {"n": 4},
        "tuned": {"b": 6, "env_kwargs": {"w": [1.0, 2.0]}},
    }
    assert "# header" in text and "# the quick block" in text and "best trial #5" not in text
