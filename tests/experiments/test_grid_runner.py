"""``python -m sb3_corridor.experiments grid``: spec validation, dry runs, a tiny grid on the
local backend and on a two-node Ray cluster of this machine, and a killed grid resumed."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sb3_corridor.grid.spec import load_spec, parse_spec
from sb3_corridor.sim.config import ConfigError

from ..workers import kill_a_simulation_worker

# a few hundred agent-steps of the smallest paper road, one simulation per run, one
# evaluation episode at the end of training, two episodes per report cell
TINY_HYPER = {"n_steps": 16, "batch_size": 48, "n_epochs": 1}
TINY = {
    "name": "tiny",
    "seeds": [0, 1],
    "budgets": [300],
    "scenarios": [
        {
            "name": "small",
            "scenario": "paper",
            "env_kwargs": {"vehicles": 6, "cv_rate": 1.0, "time_limit": 40.0},
        },
    ],
    "train": {
        "n_envs": 1,
        "curriculum": "none",
        "eval": {"freq": 100_000_000, "episodes": 1},
        "save_freq": 96,
    },
    "methods": {
        "mlp": {"algo": "mappo", "policy": "mlp", "preset": "quick", "hyperparams": TINY_HYPER}
    },
    "evaluation": {
        "cv_rates": [1.0],
        "episodes": 2,
        "seed": 3,
        "baselines": ["empty", "nocontrol", "heuristic"],
    },
}


def _spec(tmp_path: Path, data: dict, name: str = "spec.yml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({**data, "out": str(tmp_path / "out")}, sort_keys=False))
    return path


def _grid(*args: str) -> int:
    from sb3_corridor.experiments.cli import main

    return main(["grid", *args])


def _with(data: dict, path: str, value) -> dict:
    """A deep copy of ``data`` with the dotted ``path`` set to ``value``."""
    out = json.loads(json.dumps(data))
    node = out
    *parents, last = path.split(".")
    for key in parents:
        node = node[key]
    node[last] = value
    return out


# ---------------------------------------------------------------- fast: validation


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("methds", {}, "spec: unknown field(s) methds"),
        ("seeds", [0, 0], "seeds: a seed is listed twice"),
        ("seeds", [-1], "seeds[0]: expected an integer in [0, 4294967295)"),
        ("budgets", ["lots"], "budgets[0]: expected a number of agent-steps, got 'lots'"),
        ("methods.mlp.algo", "dqn", "methods.mlp.algo: unknown 'dqn'; choose from mappo"),
        ("methods.mlp.polcy", "mlp", "methods.mlp: unknown field(s) polcy"),
        ("methods.mlp.hyperparams", [1], "methods.mlp.hyperparams: expected a mapping"),
        ("scenarios", ["jammed"], "scenarios[0].scenario: unknown 'jammed'; choose from paper"),
        ("train.n_env", 2, "train: unknown field(s) n_env"),
        ("evaluation.cv_rates", [1.5], "evaluation.cv_rates[0]: expected a share in [0, 1]"),
        ("evaluation.episodes", 0, "evaluation.episodes: expected an integer >= 1, got 0"),
        ("evaluation.baselines", ["rule"], "evaluation.baselines[0]: unknown 'rule'"),
        ("evaluation.model", "last", "evaluation.model: expected 'best' or 'final'"),
        ("methods.heuristic", {"algo": "mappo"}, "methods.heuristic: the name of a baseline"),
        ("methods.a/b", {"algo": "mappo"}, "methods.a/b: expected a name of letters"),
        ("methods.mlp.train_on", "jammed", "methods.mlp.train_on.scenario: unknown 'jammed'"),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_field(path, value, needle):
    with pytest.raises(ConfigError) as err:
        parse_spec(_with(TINY, path, value), "spec.yml")
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("methods.mlp.hyperparams", {"n_epocs": 1}, "methods.mlp on small: hyperparams: mappo has"),
        ("methods.mlp.preset", "huge", "methods.mlp on small: preset: 'huge' is not a block"),
        ("methods.mlp.policy", "qmix", "methods.mlp.policy: mappo trains hier-gat"),
        ("scenarios", [{"scenario": "paper", "env_kwargs": {"lanes": 0}}], "lanes must be"),
        ("evaluation.env_kwargs", {"hv_sigma": -1}, "evaluation on small at cv_rate 1.0"),
    ],
)
def test_the_cli_refuses_a_bad_spec_before_anything_runs(tmp_path, capsys, path, value, needle):
    spec = _spec(tmp_path, _with(TINY, path, value))
    with pytest.raises(SystemExit) as exit_:
        _grid(str(spec), "--dry-run")
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and needle in err and "Traceback" not in err
    assert f"grid: error: {spec}: " in err
    assert not (tmp_path / "out").exists()


def test_a_missing_or_broken_spec_file_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="spec: cannot read"):
        load_spec(tmp_path / "nope.yml")
    bad = tmp_path / "bad.yml"
    bad.write_text("methods: [unclosed\n")
    with pytest.raises(ConfigError, match="is not valid YAML") as err:
        load_spec(bad)
    assert "\n" not in str(err.value)
    code = tmp_path / "code.yml"  # safe_load: a YAML tag that would build an object is refused
    code.write_text("!!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(ConfigError, match="is not valid YAML"):
        load_spec(code)


# ---------------------------------------------------------------- fast: dry runs


def _listing(capsys) -> dict[str, str]:
    """``{run id: its state}`` from a dry run's output."""
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("  ")]
    return {row[1]: (row[0], row[-1] if len(row) > 4 else "") for row in rows}, out


SHIPPED_SPECS = sorted((Path(__file__).parents[2] / "sb3_corridor/experiments/specs").glob("*.yml"))


@pytest.mark.slow  # no SUMO, but ~1 s a spec: kept out of the fast tier's minute
@pytest.mark.parametrize("spec", SHIPPED_SPECS, ids=lambda p: p.stem)
def test_every_shipped_spec_resolves_every_run(spec, tmp_path, capsys):
    """A preset change reaches every spec that trains on it: each run's settings resolve
    (a flat policy given a planner's option is one error line, and no grid would start)."""
    assert _grid(str(spec), "--dry-run", "--out", str(tmp_path / "out")) == 0
    assert "error" not in capsys.readouterr().err


def test_dry_run_lists_runs_and_a_changed_spec_changes_only_its_runs(tmp_path, capsys):
    data = _with(
        TINY,
        "methods.gat",
        {"algo": "mappo", "policy": "flat-gat", "preset": "quick", "hyperparams": TINY_HYPER},
    )
    spec = _spec(tmp_path, data)
    assert _grid(str(spec), "--dry-run") == 0
    first, out = _listing(capsys)
    assert "4 runs (4 todo)" in out and "3 to evaluate, 4 after training" in out
    assert set(first) == {
        "mlp_small_3e2_s0",
        "mlp_small_3e2_s1",
        "gat_small_3e2_s0",
        "gat_small_3e2_s1",
    }
    assert f"report: {tmp_path / 'out' / 'reports' / 'tiny-small.md'}" in out
    folders = {
        line.split()[1]: line.split()[-1] for line in out.splitlines() if line.startswith("  ")
    }
    assert not any(Path(f).exists() for f in folders.values())  # a dry run writes nothing
    # one method's hyperparameter changes: its runs get new folders, the others keep theirs
    spec = _spec(tmp_path, _with(data, "methods.gat.hyperparams.n_epochs", 2))
    assert _grid(str(spec), "--dry-run") == 0
    _, out = _listing(capsys)
    again = {
        line.split()[1]: line.split()[-1] for line in out.splitlines() if line.startswith("  ")
    }
    assert again["mlp_small_3e2_s0"] == folders["mlp_small_3e2_s0"]
    assert again["gat_small_3e2_s0"] != folders["gat_small_3e2_s0"]
    # a finished run and one with a checkpoint are listed as such
    done, ckpt = Path(again["mlp_small_3e2_s0"]), Path(again["mlp_small_3e2_s1"])
    done.mkdir(parents=True)
    (done / "final_model.zip").write_bytes(b"")
    (done / "best_model.zip").write_bytes(b"")
    ckpt.mkdir(parents=True)
    (ckpt / "run_state.json").write_text('{"timesteps": 192, "checkpoint": "model_192_steps.zip"}')
    assert _grid(str(spec), "--dry-run") == 0
    out = capsys.readouterr().out
    assert "4 runs (1 done, 1 resume, 2 todo)" in out
    assert "from 192 / 300 steps" in out
    # the same settings finished by an older version of the code: trained again, unless
    # --reuse-older-code keeps it
    from sb3_corridor.grid.plan import resolve_runs, write_manifest

    job = next(j for j in resolve_runs(load_spec(spec), check=False) if j.id == "gat_small_3e2_s1")
    old = job.run_dir.with_name(f"{job.id}-0123456789")
    write_manifest(old, {"status": "done", "settings": job.settings, "code": "0ld"})
    (old / "final_model.zip").write_bytes(b"")
    (old / "best_model.zip").write_bytes(b"")
    assert _grid(str(spec), "--dry-run") == 0
    assert "4 runs (1 done, 1 resume, 2 todo)" in capsys.readouterr().out
    assert _grid(str(spec), "--dry-run", "--reuse-older-code") == 0
    out = capsys.readouterr().out
    assert "4 runs (2 done, 1 resume, 1 todo)" in out and f"{old}  older code 0ld" in out


def test_the_shipped_ablation_spec_is_valid(capsys, tmp_path):
    from sb3_corridor.grid.spec import SPECS_DIR

    spec = load_spec("ablation")  # a shipped spec by name
    assert spec.source == str(SPECS_DIR / "ablation.yml")
    assert [m.key for m in spec.methods] == ["hier-gat", "flat-gat", "gcn", "mlp", "qmix", "maac"]
    assert spec.seeds == (0, 1, 2) and [s.scenario for s in spec.scenarios] == ["congested"]
    assert _grid("ablation", "--dry-run", "--out", str(tmp_path)) == 0  # not a real grid's
    assert "18 runs (18 todo)" in capsys.readouterr().out
    spec = load_spec("ablation-variants")  # where a fixed rule is wrong; the informed rule
    assert [s.scenario for s in spec.scenarios] == ["congested-incident", "congested-2emv",
                                                    "congested-junction"]  # fmt: skip
    assert "informed" in spec.evaluation.baselines
    assert _grid("ablation-variants", "--dry-run", "--out", str(tmp_path / "v")) == 0
    assert "10 runs (10 todo)" in capsys.readouterr().out
    assert spec.methods[-1].train_on.scenario == "congested-mix"  # one model, every column


class FakeBackend:
    """Finishes every run at once (seed 1's fail) and gives every cell a made-up result:
    the scheduler's bookkeeping without a simulation."""

    name, slots = "fake", 1

    def __init__(self, jobs: int = 1) -> None:
        self._running: list = []
        self.submitted: list[str] = []

    def run_slots(self, cpus: int) -> int:
        return 1

    def can_submit(self) -> bool:
        return not self._running

    def submit(self, job) -> None:
        self._running.append(job)
        self.submitted.append(job.id)

    def running(self) -> list:
        return list(self._running)

    def wait(self, timeout: float) -> list:
        from sb3_corridor.grid.plan import write_manifest

        job = self._running.pop()
        if job.seed == 1:
            write_manifest(job.run_dir, {"status": "failed", "error": "boom"})
            return [(job, {"status": "failed", "error": "boom"})]
        job.run_dir.mkdir(parents=True)
        for name in ("final_model.zip", "best_model.zip"):
            (job.run_dir / name).write_bytes(b"")
        write_manifest(
            job.run_dir,
            {"status": "done", "wall_s": 60.0, "wall_s_total": 60.0, "steps_trained": job.budget},
        )
        return [(job, {"status": "done", "wall_s": 60.0})]

    def evaluate(self, cells, seeds, allow_pickle=False):
        t = {"empty": 16.0, "nocontrol": 26.0, "heuristic": 18.0}
        for policy, config in cells:
            value = t.get(policy, 21.0)
            ep = {
                "t_emv": value,
                "t_corridor": value,
                "emv_blocked_time": 0.0,
                "traffic_efficiency": 1.0,
                "background_delay": 0.0,
                "collided": False,
                "emv_finished": True,
            }
            yield (
                (policy, config),
                {
                    "policy": policy,
                    "per_episode": [{**ep, "seed": s} for s in seeds],
                    "t_emv": {"mean": value},
                },
            )

    def close(self) -> None:
        pass


def test_a_failed_run_is_reported_with_its_log_and_the_rest_goes_on(tmp_path, capsys, monkeypatch):
    from sb3_corridor.grid import backends
    from sb3_corridor.results import report

    fake = FakeBackend()
    monkeypatch.setattr(backends, "LocalBackend", lambda jobs: fake)
    meta = {"date": "today", "commit": "abc", "dirty": False, "machine": "here", "python": "3"}
    # provenance asks git (a subprocess): not in the fast tier
    monkeypatch.setattr(report, "provenance", lambda argv: {**meta, "command": " ".join(argv)})
    spec = _spec(tmp_path, TINY)
    assert _grid(str(spec), "--no-progress") == 1
    out = capsys.readouterr().out
    log = tmp_path / "out" / "logs"
    assert "mlp_small_3e2_s0: done in 0:01:00" in out
    assert f"mlp_small_3e2_s1: FAILED: boom (log {log}" in out and "1 failure(s):" in out
    report = _report(tmp_path / "out")
    assert report["runs"] == {"mlp": 1} and "mlp_small_3e2_s1" in report["missing"][0]
    assert report["rows"]["heuristic"]["cv1"]["delay_removed"] == pytest.approx(0.8)
    assert report["rows"]["mlp"]["cv1"]["delay_removed"] == pytest.approx(0.5)
    md = (tmp_path / "out" / "reports" / "tiny-small.md").read_text()
    assert "| mlp | 1 x 3e+02 | 50 |" in md and "Runs without a model" in md
    # the trained row against the rule, paired on the same episodes: 21 s - 18 s
    assert report["rows"]["mlp"]["cv1"]["vs_rule"]["mean"] == pytest.approx(3.0)
    assert "| mlp | 1 x 3e+02 | +3.00 [+3.00, +3.00] |" in md
    # the next command retries the failed run only, and the dry run says what was spent;
    # a best model left by a run stopped part-way is not reported as the method's
    fake.submitted.clear()
    failed = next((tmp_path / "out" / "runs").glob("mlp_small_3e2_s1-*"))
    (failed / "best_model.zip").write_bytes(b"")
    assert _grid(str(spec), "--no-progress") == 1
    assert fake.submitted == ["mlp_small_3e2_s1"]
    assert _report(tmp_path / "out")["runs"] == {"mlp": 1}
    capsys.readouterr()
    assert _grid(str(spec), "--dry-run") == 0
    out = capsys.readouterr().out
    assert "1 done, 1 failed" in out and "measured: 1 runs took 0.02 core-hours" in out


def test_train_only_trains_and_leaves_the_cells_and_reports_to_a_later_command(
    tmp_path, capsys, monkeypatch
):
    from sb3_corridor.grid import backends
    from sb3_corridor.results import report

    fake = FakeBackend()
    evaluated = []
    evaluate = fake.evaluate
    fake.evaluate = lambda cells, *a, **k: (evaluated.extend(cells), evaluate(cells, *a, **k))[1]
    monkeypatch.setattr(backends, "LocalBackend", lambda jobs: fake)
    meta = {"date": "today", "commit": "abc", "dirty": False, "machine": "here", "python": "3"}
    monkeypatch.setattr(report, "provenance", lambda argv: {**meta, "command": " ".join(argv)})
    spec = _spec(tmp_path, TINY)
    assert _grid(str(spec), "--no-progress", "--train-only") == 1  # seed 1's run fails
    assert fake.submitted == ["mlp_small_3e2_s0", "mlp_small_3e2_s1"]
    assert evaluated == []
    assert not list((tmp_path / "out" / "cells").glob("*.json"))
    assert not list((tmp_path / "out" / "reports").glob("*"))
    assert "wrote" not in capsys.readouterr().out
    # the same command without it evaluates every cell and writes the report
    assert _grid(str(spec), "--no-progress") == 1
    assert len(evaluated) == 4  # 3 baselines + the finished run's model
    assert _report(tmp_path / "out")["runs"] == {"mlp": 1}


def test_a_method_trained_on_its_own_scenario_trains_once_and_joins_every_table(
    tmp_path, capsys, monkeypatch
):
    from sb3_corridor.grid import backends
    from sb3_corridor.results import report

    fake = FakeBackend()
    monkeypatch.setattr(backends, "LocalBackend", lambda jobs: fake)
    meta = {"date": "today", "commit": "abc", "dirty": False, "machine": "here", "python": "3"}
    monkeypatch.setattr(report, "provenance", lambda argv: {**meta, "command": " ".join(argv)})
    big = {"name": "big", "scenario": "paper", "env_kwargs": {"vehicles": 9, "cv_rate": 1.0}}
    mix = {
        "algo": "mappo",
        "policy": "mlp",
        "preset": "quick",
        "hyperparams": TINY_HYPER,
        "train_on": {"name": "both", "scenario": "paper", "env_kwargs": {"vehicles": "6-9"}},
    }
    data = _with(_with(TINY, "scenarios", [*TINY["scenarios"], big]), "methods.mix", mix)
    spec = _spec(tmp_path, data)
    assert _grid(str(spec), "--dry-run") == 0
    runs, out = _listing(capsys)
    assert set(runs) == {"mlp_small_3e2_s0", "mlp_small_3e2_s1", "mlp_big_3e2_s0",
                         "mlp_big_3e2_s1", "mix_both_3e2_s0", "mix_both_3e2_s1"}  # fmt: skip
    assert "6 runs (6 todo)" in out and "8 after training" in out  # mix: in both columns
    job = next(j for j in backends_jobs(spec) if j.id == "mix_both_3e2_s0")
    assert job.run["env_kwargs"]["vehicles"] == "6-9" and job.columns == ("small", "big")
    assert _grid(str(spec), "--no-progress") == 1  # seed 1's runs fail (FakeBackend)
    assert sorted(fake.submitted).count("mix_both_3e2_s0") == 1  # trained once
    for name in ("small", "big"):
        table = json.loads((tmp_path / "out" / "reports" / f"tiny-{name}.json").read_text())
        assert table["runs"] == {"mlp": 1, "mix": 1}
        assert table["models"]["mix"] == [str(job.model())]
        assert table["rows"]["mix"]["cv1"]["vs_rule"]["mean"] == pytest.approx(3.0)


def backends_jobs(spec: Path) -> list:
    from sb3_corridor.grid.plan import resolve_runs

    return resolve_runs(load_spec(spec), check=False)


# ---------------------------------------------------------------- slow: real grids


def _report(out: Path) -> dict:
    return json.loads((out / "reports" / "tiny-small.json").read_text())


def _numbers(report: dict) -> dict:
    """Every row's T_EMV mean and delay removed per column (what two backends must agree on)."""
    return {
        key: {col: (cell["t_emv"]["mean"], cell.get("delay_removed")) for col, cell in row.items()}
        for key, row in report["rows"].items()
    }


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    """The tiny grid (2 runs) on the local backend, 2 at once."""
    tmp = tmp_path_factory.mktemp("local")
    spec = _spec(tmp, TINY)
    started = time.monotonic()
    assert _grid(str(spec), "--jobs", "2", "--no-progress") == 0
    return tmp, spec, time.monotonic() - started


@pytest.mark.slow
def test_a_tiny_grid_trains_evaluates_and_reports(local_grid, capsys):
    tmp, spec, _ = local_grid
    out = tmp / "out"
    report = _report(out)
    assert list(report["rows"]) == ["empty", "nocontrol", "heuristic", "mlp"]
    assert report["runs"] == {"mlp": 2} and len(report["models"]["mlp"]) == 2
    cell = report["rows"]["mlp"]["cv1"]
    assert cell["episodes"] == 4 and len(cell["run_delay_removed"]) == 2  # 2 seeds x 2 episodes
    md = (out / "reports" / "tiny-small.md").read_text()
    assert "| mlp | 2 x 3e+02 |" in md and "rule heuristic" in md
    assert "tiny-small.md" in (out / "reports" / "README.md").read_text()
    for run in (out / "runs").iterdir():
        manifest = json.loads((run / "grid_run.json").read_text())
        assert manifest["status"] == "done" and manifest["attempts"] == 1
        assert Path(manifest["log"]).exists() and run.name.endswith(manifest["key"])
    assert len(list((out / "cells").glob("*.json"))) == 5  # 3 baselines + 2 models
    # a second command finds everything done: nothing trains, nothing is evaluated
    capsys.readouterr()
    assert _grid(str(spec), "--no-progress") == 0
    text = capsys.readouterr().out
    assert "started" not in text and "cells" not in text
    assert _numbers(_report(out)) == _numbers(report)


@pytest.mark.slow
def test_a_killed_grid_resumes_without_repeating_finished_runs(tmp_path):
    spec = _spec(tmp_path, TINY)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sb3_corridor.experiments", "grid", str(spec), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # the grid, its workers and their evaluation processes
    )
    deadline = time.monotonic() + 400
    try:
        while time.monotonic() < deadline:  # seed 0 done, seed 1 past its first checkpoint
            first = list((out / "runs").glob("mlp_small_3e2_s0-*/final_model.zip"))
            second = list((out / "runs").glob("mlp_small_3e2_s1-*/run_state.json"))
            if first and second:
                break
            assert proc.poll() is None, proc.stdout.read()[-3000:]
            time.sleep(0.2)
        else:
            pytest.fail("the grid did not reach its second run within 400 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    run0 = first[0].parent
    run1 = second[0].parent
    assert not (run1 / "final_model.zip").exists()
    before = json.loads((run0 / "grid_run.json").read_text())
    res = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.experiments", "grid", str(spec), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "mlp_small_3e2_s0: started" not in res.stdout
    assert "mlp_small_3e2_s1: resuming (from " in res.stdout
    assert json.loads((run0 / "grid_run.json").read_text()) == before  # untouched
    after = json.loads((run1 / "grid_run.json").read_text())
    assert after["status"] == "done" and after["attempts"] == 2
    assert "resuming" in Path(after["log"]).read_text()
    assert _report(out)["runs"] == {"mlp": 2}


@pytest.mark.slow  # a real SUMO worker of a grid's run is killed
def test_a_grid_run_whose_simulation_worker_is_killed_goes_on_to_its_end(tmp_path):
    """The run's vec env restarts the worker (``envs.vec``): the grid's run ends in its
    first attempt, with one line in its log, and the grid reports it."""
    train = {**TINY["train"], "n_envs": 2}
    spec = _spec(tmp_path, {**TINY, "seeds": [0], "budgets": [3000], "train": train})
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sb3_corridor.experiments", "grid", str(spec), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        kill_a_simulation_worker(proc.pid, lambda: any((out / "runs").glob("*/run_state.json")))
        text = proc.communicate(timeout=600)[0]
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text[-3000:]
    (run,) = (out / "runs").glob("mlp_small_3e3_s0-*")
    record = json.loads((run / "grid_run.json").read_text())
    assert record["status"] == "done" and record["attempts"] == 1
    assert Path(record["log"]).read_text().count("simulation worker died") == 1
    assert json.loads((run / "run_state.json").read_text())["worker_restarts"] == 1
    assert _report(out)["runs"] == {"mlp": 1}


@pytest.mark.slow
def test_a_stopped_grid_leaves_no_process_behind(tmp_path):
    """SIGTERM to the grid (a scheduler's stop, ``timeout``) while a run evaluates: the grid,
    its run worker and the run's evaluation workers all end."""
    import psutil

    # periodic evaluations of 4 episodes each: the run's evaluation pool is up for a while
    train = {**TINY["train"], "eval": {"freq": 48, "episodes": 4}}
    spec = _spec(tmp_path, {**TINY, "train": train})
    proc = subprocess.Popen(
        [sys.executable, "-m", "sb3_corridor.experiments", "grid", str(spec), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group: what is left of it can be found
    )

    def spawned(p: psutil.Process) -> bool:
        return "spawn_main" in " ".join(p.cmdline())

    try:
        deadline = time.monotonic() + 300
        while True:  # an evaluation worker: spawned by the (spawned) run worker
            assert time.monotonic() < deadline and proc.poll() is None
            with contextlib.suppress(psutil.Error):
                runs = [c for c in psutil.Process(proc.pid).children() if spawned(c)]
                if any(spawned(g) for r in runs for g in r.children()):
                    break
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGTERM)
        assert "interrupted" in proc.communicate(timeout=120)[0]
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)  # anyone of the group still alive?
            except ProcessLookupError:
                break
            time.sleep(0.5)
        else:
            pytest.fail("processes of the stopped grid are still running")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.slow
def test_the_same_grid_on_a_two_node_ray_cluster_gives_the_same_reports(local_grid, tmp_path):
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install 'sb3_corridor[ray]')")
    # loopback only, read when ray is imported: Ray would otherwise resolve 127.0.0.1 to
    # this machine's network address (ray._private.services.resolve_ip_for_localhost)
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    import ray
    from ray.cluster_utils import Cluster

    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "include_dashboard": False, "node_ip_address": "127.0.0.1"},
    )
    try:
        cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
        cluster.wait_for_nodes()
        spec = _spec(tmp_path, TINY)
        assert _grid(str(spec), "--ray", cluster.address, "--no-progress") == 0
        nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
        assert len(nodes) == 2 and all(n["NodeManagerAddress"] == "127.0.0.1" for n in ray.nodes())
        used = {
            json.loads((run / "grid_run.json").read_text())["node"]
            for run in (tmp_path / "out" / "runs").iterdir()
        }
        assert used == nodes  # one run on each node (one CPU each)
    finally:
        ray.shutdown()
        cluster.shutdown()
    local_tmp, _, _ = local_grid
    assert _numbers(_report(tmp_path / "out")) == _numbers(_report(local_tmp / "out"))


def test_runs_are_paired_with_the_rule_episode_by_episode():
    from sb3_corridor.results.cells import vs_reference

    def run(times):
        return {"per_episode": [{"seed": s, "t_emv": t} for s, t in enumerate(times)]}

    rule = run([20.0, 30.0, 40.0])
    diff = vs_reference([run([19.0, 29.0, 39.0]), run([23.0, 33.0, 43.0])], rule)
    # each run's mean difference, and the pooled one over its 6 paired episodes
    assert diff["run_means"] == pytest.approx([-1.0, 3.0])
    assert diff["mean"] == pytest.approx(1.0) and diff["n"] == 6
    assert (diff["lower"], diff["higher"]) == (3, 3)


def test_a_report_breaks_t_emv_down_by_what_the_variant_draws():
    """Rows that tie overall can differ per closed lane: the report shows each lane's mean
    (incident_lane in the episodes' records), and nothing on a scenario without draws."""
    from sb3_corridor.grid.report import render
    from sb3_corridor.results.cells import pooled

    def run(times, lanes):
        drawn = lanes or [None] * len(times)
        eps = [{"seed": s, "t_emv": t, "t_corridor": t, "emv_blocked_time": 0.0,
                "traffic_efficiency": 1.0, "background_delay": 0.0, "collided": False,
                "emv_finished": True, **({} if lanes is None else {"incident_lane": ln})}
               for s, (t, ln) in enumerate(zip(times, drawn, strict=True))]  # fmt: skip
        return {"per_episode": eps, "t_emv": {"mean": sum(times) / len(times)}}

    def cell(times, lanes=(0, 1, 1, 2), *more):
        return pooled([run(times, lanes), *(run(t, lanes) for t in more)])

    meta = {"command": "grid x", "date": "today", "commit": "abc", "dirty": False,
            "machine": "here"}  # fmt: skip
    table = {"title": "t", "meta": meta, "episodes": 4, "seed": 1, "env": {},
             "columns": [{"key": "cv1", "label": "100% CV"}],
             "rows": {"heuristic": {"cv1": cell([20.0, 30.0, 30.0, 40.0])},
                      "mlp": {"cv1": cell([40.0, 30.0, 30.0, 20.0])}}}  # fmt: skip
    text = render(table)
    assert "## T_EMV [s] by closed lane" in text
    assert "100% CV, 0 (n=1) | 100% CV, 1 (n=2) | 100% CV, 2 (n=1)" in text
    assert "| rule heuristic | 20.0 | 30.0 | 40.0 |" in text
    assert "| w/o graph (MLP) | 40.0 | 30.0 | 20.0 |" in text
    # two seeds with opposite sides pool to one mean that neither has: each run's shown
    table["rows"]["mlp"]["cv1"] = cell([40.0, 30.0, 30.0, 20.0], (0, 1, 1, 2),
                                       [20.0, 30.0, 30.0, 40.0])  # fmt: skip
    assert "| w/o graph (MLP) | 30.0 (40.0, 20.0) | 30.0 (30.0, 30.0) | 30.0 (20.0, 40.0) |" in (
        render(table)
    )
    table["rows"] = {"heuristic": {"cv1": cell([20.0, 30.0], lanes=None)}}
    assert "by closed lane" not in render(table)
