"""Checkpoints that a killed run can resume from: model zip + run state, written atomically.

Every ``save_freq`` timesteps: ``checkpoints/model_<steps>_steps.zip`` (policy, optimizer
state, value-normalisation statistics and timestep counter, via ``model.save``) and
``run_state.json`` (latest checkpoint, curriculum stage, episode counter, best eval
score), and for off-policy algorithms ``checkpoints/replay_buffer.npz`` (one file,
overwritten). All are written to a temporary name and renamed, so a SIGKILL at any moment
leaves the previous checkpoint intact; at most one interval of training is lost.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

STATE_FILE = "run_state.json"
REPLAY_FILE = "replay_buffer.npz"  # off-policy replay (plain arrays), in checkpoints/


def read_state(run_dir: str | Path) -> dict[str, Any] | None:
    """The saved run state, or ``None`` if the run never checkpointed."""
    path = Path(run_dir) / STATE_FILE
    return json.loads(path.read_text()) if path.exists() else None


class ResumableCheckpoint(BaseCallback):
    """Save model + run state every ``save_freq`` timesteps (and at the end of training).

    :param run_dir: the run folder
    :param save_freq: timesteps between checkpoints
    :param extra_state: returns the other callbacks' state to store (curriculum, eval)
    """

    def __init__(
        self,
        run_dir: str | Path,
        save_freq: int,
        extra_state: Callable[[], dict[str, Any]],
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.run_dir = Path(run_dir)
        self.save_freq = save_freq
        self.extra_state = extra_state
        self._next = save_freq

    def _on_training_start(self) -> None:
        (self.run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.save_freq
            self.save()
        return True

    def _on_training_end(self) -> None:
        self.save()

    def save(self) -> Path:
        """Write a checkpoint now; returns its path."""
        ckpt_dir = self.run_dir / "checkpoints"
        path = ckpt_dir / f"model_{self.num_timesteps}_steps.zip"
        tmp = ckpt_dir / f".tmp_{self.num_timesteps}.zip"
        self.model.save(tmp)
        os.replace(tmp, path)
        if getattr(self.model, "replay_buffer", None) is not None:
            replay_tmp = ckpt_dir / ".tmp_replay_buffer.npz"
            self.model.save_replay_buffer(replay_tmp)
            os.replace(replay_tmp, ckpt_dir / REPLAY_FILE)
        state = {
            "timesteps": self.num_timesteps,
            "checkpoint": str(path.name),
            **self.extra_state(),
        }
        state_tmp = self.run_dir / f".{STATE_FILE}.tmp"
        state_tmp.write_text(json.dumps(state, indent=1))
        os.replace(state_tmp, self.run_dir / STATE_FILE)
        if self.verbose:
            print(f"checkpoint @ {self.num_timesteps}: {path}")
        return path
