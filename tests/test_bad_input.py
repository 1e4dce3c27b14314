"""Every bad input of the trust issue is one error line naming the field, exit != 0, no
traceback, before any simulation or worker starts (the fast tier's guard fails a test
that starts one). Seeds and budgets: ``test_cli_args.py``. In-process: ``main(argv)`` as
the ``python -m`` entry points call it."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_corridor import diagnose, tune
from sb3_corridor.benchmark.__main__ import main as benchmark
from sb3_corridor.evaluation import cli as evaluate
from sb3_corridor.experiments import cli as experiments
from sb3_corridor.training import cli as train


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A small model (4 vehicle rows), a text file named .zip, a truncated zip, a file."""
    from sb3_corridor.algos import MAPPO
    from tests.algos.scripted import ScriptedVecEnv

    folder = tmp_path_factory.mktemp("inputs")
    active = np.ones((3, 2), bool)
    env = ScriptedVecEnv(active, np.zeros((2, 2)), np.zeros(2, bool), "hierarchical")
    model = folder / "small.zip"
    MAPPO("hier-gat", env, n_steps=2, batch_size=4).save(model)
    text = folder / "text.zip"
    text.write_text("not a model")
    truncated = folder / "truncated.zip"
    truncated.write_bytes(model.read_bytes()[:2000])
    assert not zipfile.is_zipfile(text)
    plain = folder / "plain_file"
    plain.write_text("x")
    return {"model": model, "text": text, "truncated": truncated, "file": plain}


EVAL = ["--episodes", "1", "--no-progress", "--policy"]
CASES = [
    # (tool, argv, needle); <name> is a path of the ``files`` fixture
    (evaluate.main, [*EVAL, "<text>"], "is not a saved SB3 model"),
    (evaluate.main, [*EVAL, "<truncated>"], "is not a saved SB3 model"),
    (evaluate.main, ["--scenario", "paper", *EVAL, "<model>"], "max_vehicles"),  # 9-12 > 4 rows
    (evaluate.main, [*EVAL, "pretrained:nope"], "no pretrained model 'nope'"),
    (evaluate.main, [*EVAL, "heuristic{foo: 1}"], "no option 'foo'"),
    (
        evaluate.main,
        [*EVAL, "heuristic{slow_distance: x}"],
        "slow_distance must be a finite number",
    ),
    (evaluate.main, [*EVAL, "heuristic{oops"], "as a mapping"),
    (evaluate.main, [*EVAL, "throttle{reaction_distance: 1}"], "only heuristic takes options"),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "hv_sigma:abc"], "hv_sigma must be"),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "emv_depart_pos:abc"], "emv_depart_pos"),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "reward_weights:[5,2"], "reward_weights"),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "bluelight:abc"], "bluelight must be"),
    (
        evaluate.main,
        [*EVAL, "informed", "--scenario", "congested-incident", "--env-kwargs", "incident_lane:5"],
        "incident_lane must be",
    ),
    (
        evaluate.main,
        [*EVAL, "informed", "--scenario", "congested-2emv", "--env-kwargs", "emv_count:3"],
        "emv_count must be 1 or 2",
    ),
    (
        evaluate.main,
        [*EVAL, "informed", "--scenario", "congested-junction", "--env-kwargs", "emv_turn:up"],
        "emv_turn must be",
    ),
    (evaluate.main, [*EVAL, "preempt"], "preempt needs a junction"),
    (
        evaluate.main,
        [*EVAL, "heuristic", "--scenario", "congested-mix", "--env-kwargs", "mixture:[fog]"],
        "mixture must be a list of",
    ),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "planner_interval:true"], "planner_"),
    (evaluate.main, [*EVAL, "heuristic", "--env-kwargs", "backend:X"], "backend must be one of"),
    (
        evaluate.main,
        [*EVAL, "heuristic", "--env-kwargs", "backend:libsumo", "--backend", "traci"],
        "disagree",
    ),
    (
        evaluate.main,
        [*EVAL, "heuristic", "--env-kwargs", "reward_constants:{a: 1}"],
        "reward_constants: unknown field(s) ['a']",
    ),
    (evaluate.main, [*EVAL, "heuristic", "--json", "/nonexistent/x.json"], "argument --json"),
    (train.main, ["-params", "n_epochs:-1"], "n_epochs must be an int >= 1, got -1"),
    (train.main, ["-params", "gamma:2"], "gamma must be a number in (0, 1]"),
    (train.main, ["-params", "gae_lamda:0.9"], "mappo has no hyperparameter 'gae_lamda'"),
    (train.main, ["-params", "seed:3"], "'seed' is set by the run; use --seed"),
    (train.main, ["-params", "learning_rate:1e-3"], "write 1.0e-3, not 1e-3"),
    (train.main, ["--algo", "qmix", "--pretrain", "heuristic"], "warm starts a CorridorPolicy"),
    (train.main, ["--env-kwargs", "reward_weights:[5,2"], "is not a YAML value"),
    (train.main, ["--env-kwargs", "reward_constants:{normal_speed: -1}"], "normal_speed must"),
    (train.main, ["--env-kwargs", "emv_depart_pos:abc"], "emv_depart_pos must be"),
    (train.main, ["--pretrain", "dance"], "pretrain: unknown rule 'dance'"),
    (train.main, ["--env-kwargs", "exited_slots:all"], "exited_slots must be one of stop, team"),
    (
        train.main,
        ["--algo", "qmix", "--env-kwargs", "exited_slots:team"],
        "exited_slots: team needs mappo",
    ),
    (train.main, ["--pretrain", "{rule: heuristic, steps: 0}"], "steps must be an int >= 1"),
    (tune.main, ["--storage", "foo://bar", "--n-trials", "1"], "storage: cannot open 'foo://bar'"),
    (tune.main, ["--env-kwargs", "foo:1", "--n-trials", "1"], "unknown environment option"),
    (tune.main, ["--n-trials", "0", "--report", "tuning.txt"], "--report: expected a .md file"),
    (tune.main, ["--storage", "postgresql://u@127.0.0.1:9/db", "--n-trials", "1"], "cannot open"),
    (experiments.main, ["penetration", "--out", "<file>"], "is a file, expected a folder"),
    (experiments.main, ["penetration", "--scenario", "congested"], "tables run on 'paper' only"),
    (experiments.main, ["--episodes", "0", "penetration"], "--episodes must be >= 1"),
    (diagnose.main, ["traffic", "--json", "/nonexistent/x.json"], "argument --json"),
    (diagnose.main, ["plans", "m.zip", "--env-kwargs", "incident_lane"], "expected KEY:VALUE"),
    (train.main, ["-params", "policy_kwargs:{corridor_update: all}"], "policy_kwargs: corridor_"),
    (train.main, ["-params", "option_min:1"], "option_min must be an int >= 2"),
    (
        train.main,
        ["-params", "option_min:20"],
        "option_min (20) must be <= option_buffer_size (16)",
    ),
    (benchmark, ["env", "--json", "/nonexistent/x.json"], "argument --json"),
]


@pytest.mark.parametrize(("main", "argv", "needle"), CASES)
def test_bad_input_is_one_line_before_anything_starts(
    main, argv, needle, files, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # nothing a test writes lands in the repository
    paths = {f"<{k}>": str(v) for k, v in files.items()}
    argv = [paths.get(a, a) for a in argv]
    if main in (train.main, tune.main):
        argv += ["-f", str(tmp_path / "logs")]
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert needle in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1, err
    assert not list((tmp_path / "logs").glob("*/*_[0-9]*")), "a failed start left a run folder"


@pytest.mark.parametrize("main", [train.main, tune.main])
def test_cuda_without_a_gpu_is_one_line(main, tmp_path, capsys, monkeypatch):
    """``--device cuda`` where torch sees no GPU: one line before any simulation starts."""
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        extra = ["--n-trials", "1"] if main is tune.main else []
        main(["--device", "cuda", "-f", str(tmp_path / "logs"), *extra])
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert "device: cuda asked for, but torch sees no CUDA GPU" in err and "Traceback" not in err
    assert not list((tmp_path / "logs").glob("*/*_[0-9]*"))


def test_a_log_folder_that_cannot_be_created_is_one_line(files, capsys):
    """``train -f`` under a plain file (or /proc): one line, no traceback, no run."""
    with pytest.raises(SystemExit) as exit_:
        train.main(["-f", str(files["file"] / "logs"), "-n", "100"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert "log-folder: cannot create" in err and "Traceback" not in err


def test_tune_with_no_trial_to_report_fails(tmp_path, capsys):
    """``tune --n-trials 0`` on a study without a finished trial has no answer: exit 1."""
    code = tune.main(["--n-trials", "0", "-f", str(tmp_path), "--study-name", "empty"])
    # the last line: optuna's log handler may still hold an earlier test's closed stderr
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 1
    assert last.startswith("error: study 'empty' has no completed trial")


def test_a_bad_thread_count_is_one_line(monkeypatch, tmp_path, capsys):
    """``SB3_CORRIDOR_THREADS=abc``: one argparse line naming the variable."""
    monkeypatch.setenv("SB3_CORRIDOR_THREADS", "abc")
    with pytest.raises(SystemExit) as exit_:
        train.main(["-f", str(tmp_path), "-n", "100"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert "SB3_CORRIDOR_THREADS must be an integer >= 1, 'auto' or 'off', got 'abc'" in err
