"""Periodic evaluation on fixed seeds in a separate process; keeps ``best_model.zip``.

Every ``eval_freq`` timesteps the current model is saved and run by the evaluation
runner (``evaluation.runner``) on the same fixed seed list, always in a worker process
(the training process may hold libsumo itself). The score is the mean T_EMV plus
``time_limit`` x collision rate, so a policy never wins by colliding; the best-scoring
model is copied to ``best_model.zip``. Results are logged under ``eval/`` and appended to
``evaluations.json`` (the learning curve read by plots and reports), each entry with
``wall_s``: the run's wall-clock seconds so far (training and evaluations; a resumed run
continues from its last entry's, so the time between that entry and the kill is not
counted), the x axis of time to quality.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.runner import evaluate_policies


class PeriodicEvaluation(BaseCallback):
    """Evaluate every ``eval_freq`` timesteps; save the best model.

    :param config: evaluation env configuration
    :param seeds: the fixed evaluation seeds
    :param eval_freq: timesteps between evaluations
    :param log_dir: run folder (``best_model.zip``, ``evaluations.json``)
    :param n_jobs: evaluation worker processes
    :param best_score: best score so far (resume)
    :param on_result: called with each evaluation's entry (timesteps, T_EMV, ..., score);
        returning ``False`` stops training (e.g. an Optuna pruner)
    """

    def __init__(
        self,
        config: EnvConfig,
        seeds: list[int],
        eval_freq: int,
        log_dir: str,
        n_jobs: int = 1,
        best_score: float = float("inf"),
        verbose: int = 0,
        on_result: Callable[[dict[str, Any]], bool] | None = None,
    ) -> None:
        super().__init__(verbose)
        self.on_result = on_result
        self.config = config
        self.seeds = seeds
        self.eval_freq = eval_freq
        self.log_dir = Path(log_dir)
        self.n_jobs = n_jobs
        self.best_score = best_score
        self._next = eval_freq
        self._started = time.monotonic()  # the process's start-up (SUMO, models) counts too
        self._wall_before = 0.0  # a resumed run's wall time before this process

    def _history(self) -> list[dict[str, Any]]:
        history = self.log_dir / "evaluations.json"
        return json.loads(history.read_text()) if history.exists() else []

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        earlier = [e for e in self._history() if e.get("timesteps", 0) <= self.num_timesteps]
        self._wall_before = float(earlier[-1].get("wall_s", 0.0)) if earlier else 0.0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate()
            if self.on_result is not None:
                return bool(self.on_result(self.last_entry))
        return True

    def evaluate(self) -> dict[str, Any]:
        """Run one evaluation now; returns its summary."""
        path = self.log_dir / "eval_model.zip"
        self.model.save(path)
        result = evaluate_policies(
            [str(path)], self.config, self.seeds, n_jobs=self.n_jobs, progress=False, isolate=True
        )[0]
        t_emv = result["t_emv"]["mean"]
        limit = self.config.scenario.time_limit
        # no measured T_EMV at all (no EMV entered the segment in any episode): the worst
        score = (limit if t_emv is None else t_emv) + limit * result["collision_rate"]
        if t_emv is not None:
            self.logger.record("eval/t_emv", t_emv)
        self.logger.record("eval/t_corridor", result["t_corridor"]["mean"])
        self.logger.record("eval/collision_rate", result["collision_rate"])
        self.logger.record("eval/score", score)
        entry = {
            "timesteps": self.num_timesteps,
            "t_emv": result["t_emv"],
            "t_corridor": result["t_corridor"],
            "collision_rate": result["collision_rate"],
            "traffic_efficiency": result["traffic_efficiency"],
            "score": score,
            "wall_s": round(self._wall_before + time.monotonic() - self._started, 1),
        }
        history = self.log_dir / "evaluations.json"
        data = self._history()
        data.append(entry)
        self.last_entry = entry
        tmp = history.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, history)
        if score < self.best_score:
            self.best_score = score
            shutil.copyfile(path, self.log_dir / "best_model.zip")
        if self.verbose:
            print(
                f"eval @ {self.num_timesteps}: T_EMV {t_emv:.2f} s, collisions "
                f"{100 * result['collision_rate']:.0f} % (best score {self.best_score:.2f})"
            )
        return result
