"""Curriculum over traffic density and CV penetration (paper Sec. III-E).

The paper's three stages and their table: ``envs.curriculum`` (``PAPER_STAGES``).

Stages are given as fractions of the run's timestep budget, so short runs scale them.
The callback writes the active stage's ranges to the env's ``schedule_file`` (atomic
rename), which every env re-reads at its next reset, in whatever process it lives.
The stages themselves (what they are, how YAML turns into them, the envs a run with them
needs) are the env layer's: ``envs.curriculum``.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_corridor.envs.curriculum import PAPER_STAGES, Stage, parse_stages, uniform_stage

__all__ = [  # the stages are the env layer's (envs.curriculum); the callback applies them
    "PAPER_STAGES",
    "CurriculumCallback",
    "Stage",
    "parse_stages",
    "uniform_stage",
    "write_schedule",
]


def write_schedule(path: str, stage: Stage) -> None:
    """Atomically write the stage's ranges where the envs read them."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump({"vehicles": list(stage.vehicles), "cv_rate": list(stage.cv_rate)}, fh)
    os.replace(tmp, path)


class CurriculumCallback(BaseCallback):
    """Advance curriculum stages with training progress; count episodes.

    :param stages: stages sorted by ``start``
    :param schedule_file: the envs' ``schedule_file``
    :param total_timesteps: the run's budget (progress = num_timesteps / total)
    :param slots_per_env: agent slots of one env copy (vector entries per simulation)
    :param episodes: episodes already completed (resume)
    """

    def __init__(
        self,
        stages: tuple[Stage, ...],
        schedule_file: str,
        total_timesteps: int,
        slots_per_env: int,
        episodes: int = 0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.slots_per_env = slots_per_env
        self.stages = stages
        self.schedule_file = schedule_file
        self.total_timesteps = total_timesteps
        self.episodes = episodes
        self.stage_index = -1

    def stage_at(self, timesteps: int) -> int:
        progress = timesteps / max(self.total_timesteps, 1)
        return max(i for i, s in enumerate(self.stages) if s.start <= progress)

    def _set_stage(self) -> None:
        index = self.stage_at(self.num_timesteps)
        if index != self.stage_index:
            self.stage_index = index
            write_schedule(self.schedule_file, self.stages[index])
            if self.verbose:
                print(
                    f"curriculum: stage {index + 1}/{len(self.stages)} {asdict(self.stages[index])}"
                )

    def _on_training_start(self) -> None:
        self._set_stage()

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if dones is not None:
            # one env copy ends all its agent slots at once: count copies, not slots
            self.episodes += int(np.sum(dones)) // self.slots_per_env
        self._set_stage()
        self.logger.record("curriculum/stage", self.stage_index + 1)
        self.logger.record("curriculum/episodes", self.episodes)
        return True

    def state(self) -> dict[str, Any]:
        """What a resumed run needs."""
        return {"stage": self.stage_index + 1, "episodes": self.episodes}
