"""A resumed run continues the checkpoint it resumes from (``training.run``; slow tier).

``test_kill_and_resume`` (the CLI, kill -9) would pass if the episode counter restarted.
This test trains a tiny in-process run, resumes it with a larger budget so the
checkpoint lies past a curriculum boundary, and checks: the resumed policy's weights are
the checkpoint's, the timestep and episode counters continue, the curriculum starts in
the later stage, and the evaluation's best score is handed over (not reset to inf).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from sb3_corridor.algos.registry import load_model
from sb3_corridor.callbacks import PeriodicEvaluation
from sb3_corridor.training import run as run_module
from sb3_corridor.training.run import TrainingRun
from sb3_corridor.training.settings import resolve_settings

pytestmark = pytest.mark.slow  # real SUMO, evaluation worker processes

SLOTS = 4
STEPS = 48  # one rollout = STEPS x SLOTS timesteps (24 s: about one episode)
ROLLOUT = STEPS * SLOTS
RUN = {
    "policy": "mlp",
    "n_timesteps": 2 * ROLLOUT,
    "n_envs": 1,
    "curriculum": [
        {"start": 0.0, "vehicles": 3, "cv_rate": 1.0},
        {"start": 0.6, "vehicles": 4, "cv_rate": 1.0},
    ],
    "eval": {"freq": ROLLOUT, "episodes": 1},
    "save_freq": ROLLOUT,
    "num_threads": 1,
}
ALGO_KWARGS = {"n_steps": STEPS, "batch_size": ROLLOUT, "n_epochs": 1}


def _state(run_dir: Path) -> dict:
    return json.loads((run_dir / "run_state.json").read_text())


def test_a_resumed_run_continues_weights_counters_stage_and_best_score(tmp_path, monkeypatch):
    run_dir = tmp_path / "mappo" / "tiny_1"
    settings = resolve_settings("mappo", RUN, ALGO_KWARGS, seed=3)
    TrainingRun(settings, run_dir, verbose=0).train(progress_bar=False)
    saved = _state(run_dir)
    assert saved["timesteps"] == 2 * ROLLOUT and saved["episodes"] > 0
    assert saved["stage"] == 2 and saved["best_score"] < float("inf")
    ckpt = load_model(run_dir / "checkpoints" / saved["checkpoint"])

    handed: list[float] = []

    class Recording(PeriodicEvaluation):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            handed.append(self.best_score)

    monkeypatch.setattr(run_module, "PeriodicEvaluation", Recording)
    # a budget of 3 rollouts: the checkpoint (2 rollouts, 67 %) is past the 60 % boundary
    resumed = TrainingRun.resume(run_dir, n_timesteps=3 * ROLLOUT, verbose=0)
    env = resumed._make_env()
    try:
        model = resumed._build_model(env)
        assert model.num_timesteps == saved["timesteps"]
        want = ckpt.policy.state_dict()
        for key, value in model.policy.state_dict().items():
            torch.testing.assert_close(value, want[key], rtol=0, atol=0, msg=key)
    finally:
        env.close()
    resumed.train(progress_bar=False)
    assert handed == [saved["best_score"]]  # the evaluation starts from the saved best
    final = _state(run_dir)
    assert final["timesteps"] == 3 * ROLLOUT
    assert final["episodes"] > saved["episodes"]  # continued, not restarted
    assert final["stage"] == 2
    assert final["best_score"] <= saved["best_score"]
    schedule = json.loads((run_dir / "curriculum.json").read_text())
    assert schedule == {"vehicles": [4, 4], "cv_rate": [1.0, 1.0]}
