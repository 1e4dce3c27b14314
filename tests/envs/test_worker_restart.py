"""A dead simulation process is restarted (envs.vec), within a limit; training goes on."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import gymnasium
import numpy as np
import psutil
import pytest

from sb3_corridor.envs.vec import CorridorVecEnv, WorkerFailure, WorkerRestarts
from sb3_corridor.sim.config import ConfigError

from ..workers import kill_a_simulation_worker


class _Venv:
    """A SuperSuit-like vec env whose step fails as a dead worker's pipe does."""

    def __init__(self, fail: BaseException | None) -> None:
        self.num_envs, self.render_mode, self.fail = 4, None, fail
        self.observation_space = gymnasium.spaces.Box(-1, 1, (3,))
        self.action_space = gymnasium.spaces.Box(-1, 1, (2,))
        self.seeds: list[int | None] = []
        self.closed, self.fail_reset = False, False

    def reset(self, seed=None, options=None):
        self.seeds.append(seed)
        if self.fail is not None and self.fail_reset:
            raise self.fail
        return np.full((4, 3), 0.5, np.float32), [{}] * 4

    def step_async(self, actions) -> None:
        pass

    def step_wait(self):
        if self.fail is not None:
            raise self.fail
        return np.zeros((4, 3)), np.ones(4), np.zeros(4, bool), np.zeros(4, bool), [{}] * 4

    def close(self) -> None:
        self.closed = True


def _wrapped(fail, limit=5):
    built = []

    def rebuild():
        built.append(_Venv(None))
        return built[-1]

    vec = CorridorVecEnv(_Venv(fail), slots_per_env=2, rebuild=rebuild,
                         restarts=WorkerRestarts(limit=limit))  # fmt: skip
    vec.reset(seed=3)
    return vec, built


def test_a_dead_worker_is_replaced_and_the_step_ends_every_episode(capsys):
    vec, built = _wrapped(BrokenPipeError(32, "Broken pipe"))
    old = vec.venv
    obs, rewards, dones, infos = vec.step(np.zeros((4, 2)))
    assert old.closed and vec.venv is built[0] and vec.restart_count == 1
    assert np.all(dones) and np.all(rewards == 0) and np.all(obs == 0.5)
    assert all(i["worker_restart"] and np.isnan(i["t_emv"]) for i in infos)
    assert built[0].seeds == [3 + 7919]  # a fresh, deterministic reset
    assert "simulation worker died (BrokenPipeError" in capsys.readouterr().err
    assert np.all(vec.step(np.zeros((4, 2)))[1] == 1)  # the new simulations step on


def test_a_worker_dead_at_a_reset_is_replaced_too(capsys):
    vec, built = _wrapped(EOFError())
    vec.venv.fail_reset = True  # e.g. killed while SB3's learn() resets the env
    obs = vec.reset(seed=11)
    assert vec.venv is built[0] and vec.restart_count == 1 and np.all(obs == 0.5)
    assert built[0].seeds == [11 + 7919] and "simulation worker died" in capsys.readouterr().err
    assert np.all(vec.step(np.zeros((4, 2)))[1] == 1)


def test_past_the_limit_the_run_stops_naming_resume():
    vec, built = _wrapped(EOFError(), limit=0)
    with pytest.raises(WorkerFailure, match="continue it with --resume"):
        vec.step(np.zeros((4, 2)))
    assert not built


def test_any_other_error_is_not_hidden():
    vec, built = _wrapped(ValueError("a bug"))
    with pytest.raises(ValueError, match="a bug"):
        vec.step(np.zeros((4, 2)))
    assert not built


def test_the_window_forgets_old_restarts(monkeypatch):
    clock = iter([0.0, 10.0, 4000.0])
    monkeypatch.setattr("sb3_corridor.envs.vec.time.monotonic", lambda: next(clock))
    restarts = WorkerRestarts(limit=1, window_s=3600)
    assert restarts.allow() and not restarts.allow() and restarts.allow()


@pytest.mark.parametrize(("value", "needle"), [
    ({"limit": -1}, "limit must be an int >= 0"),
    ({"window_s": 0}, "window_s must be > 0"),
    ({"max": 3}, "expected a mapping of limit and window_s"),
])  # fmt: skip
def test_a_bad_restart_setting_is_one_line(value, needle):
    with pytest.raises(ConfigError, match=needle):
        WorkerRestarts.from_any(value)


CONF = """default:
  policy: mlp
  n_timesteps: {steps}
  n_envs: 2
  n_steps: 32
  batch_size: 256
  n_epochs: 1
  curriculum: none
  env_kwargs: {{vehicles: 4, cv_rate: 1.0}}
  eval: {{freq: 1000000, episodes: 1}}
  save_freq: 256
  worker_restarts: {{limit: {limit}}}
"""


def _train_and_kill(
    tmp_path, limit: int, steps: int = 6000
) -> tuple[subprocess.CompletedProcess, list]:
    """Train, and SIGKILL one simulation worker once the first checkpoint is written (the
    run is then under way and, with ``steps`` well past ``save_freq``, not yet done)."""
    conf = tmp_path / "conf.yml"
    conf.write_text(CONF.format(steps=steps, limit=limit))
    cmd = [sys.executable, "-m", "sb3_corridor.train", "--conf-file", str(conf),
           "--scenario", "paper", "--num-threads", "1", "--no-progress", "-v", "0",
           "-f", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    state = tmp_path / "mappo" / "default_1" / "run_state.json"  # not a fixed sleep: a
    workers = kill_a_simulation_worker(proc.pid, state.exists)  # fast machine ends first
    out, err = proc.communicate(timeout=600)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err), workers


@pytest.mark.slow  # real SUMO worker processes
def test_a_training_whose_worker_is_killed_goes_on_to_its_end(tmp_path):
    res, workers = _train_and_kill(tmp_path, limit=5)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stderr.count("simulation worker died") == 1 and "Traceback" not in res.stderr
    run = tmp_path / "mappo" / "default_1"
    state = json.loads((run / "run_state.json").read_text())
    assert state["worker_restarts"] == 1 and state["timesteps"] >= 6000
    assert (run / "final_model.zip").exists()
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers)


@pytest.mark.slow
def test_with_no_restart_allowed_a_killed_worker_stops_the_run_in_one_line(tmp_path):
    res, _ = _train_and_kill(tmp_path, limit=0, steps=200_000)  # ends at the kill
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "continue it with --resume" in res.stderr.strip().splitlines()[-1]


@pytest.mark.slow  # real SUMO in spawned evaluation workers
def test_an_evaluation_whose_worker_is_killed_gives_the_episodes_of_a_clean_one(capsys):
    """The pool's unfinished episodes run again on fresh workers: the same per-episode
    results as without the kill (an episode is a function of its seed)."""
    import threading

    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.evaluation.runner import evaluate_policies

    config = EnvConfig.from_kwargs(vehicles=6, cv_rate=1.0)
    seeds = list(range(16))
    me = psutil.Process()
    killed = []

    def kill_one() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            workers = []
            with contextlib.suppress(psutil.Error):  # a child that has just ended
                workers = [c for c in me.children() if "spawn_main" in " ".join(c.cmdline())]
            if len(workers) == 2:
                time.sleep(1)  # into the episodes (16 take a few seconds)
                os.kill(workers[0].pid, signal.SIGKILL)
                killed.append(workers[0].pid)
            time.sleep(0.2)

    thread = threading.Thread(target=kill_one)
    thread.start()
    hit = evaluate_policies(["heuristic"], config, seeds, n_jobs=2, progress=False)
    thread.join()
    assert killed and "evaluation worker died" in capsys.readouterr().err
    clean = evaluate_policies(["heuristic"], config, seeds, n_jobs=2, progress=False)
    assert [e["t_emv"] for e in hit[0]["per_episode"]] == [
        e["t_emv"] for e in clean[0]["per_episode"]
    ]
