"""Study storage and worker processes.

Storage: an Optuna journal file under the study folder by default (no server; safe for
several processes on one machine), or any RDB URL (``postgresql://user@host/db``,
``sqlite:///file.db``) so that workers on many machines join one study by name. An RDB
study runs with heartbeats: a trial whose worker was killed is marked failed after the
grace period and retried once.

libsumo allows one simulation per process, so parallel trials are worker *processes*
(``spawn``), never Optuna's ``n_jobs`` threads. The remaining trials are split between
the workers up front, so the study ends with the requested number of finished trials
(unless trials fail: they are caught, reported and count towards no total); workers on
other machines sharing an RDB study stop once the study as a whole has enough.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from sb3_corridor.progress import progress_bar
from sb3_corridor.tuning.objective import TuneSettings, objective

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def make_storage(spec: str | None, study_dir: str | Path) -> Any:
    """An Optuna storage from ``--storage`` (``None``: ``<study_dir>/journal.log``)."""
    if spec and "://" in spec:
        return optuna.storages.RDBStorage(
            spec,
            heartbeat_interval=60,
            grace_period=180,
            failed_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=1),
        )
    path = Path(spec) if spec else Path(study_dir) / "journal.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def make_sampler(name: str, seed: int) -> optuna.samplers.BaseSampler:
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=5, multivariate=True)


def make_pruner(name: str) -> optuna.pruners.BasePruner:
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=0)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


def open_study(study_name: str, storage_spec: str | None, study_dir: str, sampler: str,
               pruner: str, seed: int) -> optuna.Study:  # fmt: skip
    """Create the study, or load it to continue (same name and storage)."""
    return optuna.create_study(
        study_name=study_name,
        storage=make_storage(storage_spec, study_dir),
        direction="minimize",
        sampler=make_sampler(sampler, seed),
        pruner=make_pruner(pruner),
        load_if_exists=True,
    )


def finished(study: optuna.Study) -> int:
    """Trials that completed or were pruned."""
    return len(study.get_trials(deepcopy=False, states=FINISHED))


def _worker(
    settings: TuneSettings, study_args: tuple, index: int, n_trials: int, total: int
) -> None:
    name, storage, study_dir, sampler, pruner, seed = study_args
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(name, storage, study_dir, sampler, pruner, seed + 1000 * index)
    # the share bounds this worker; the callback stops it once the study as a whole
    # (other machines included) has enough finished trials
    study.optimize(
        lambda t: objective(t, settings),
        n_trials=n_trials,
        catch=(RuntimeError, ValueError),
        callbacks=[optuna.study.MaxTrialsCallback(total, states=FINISHED)],
    )


def run_workers(
    settings: TuneSettings, study_args: tuple, n_trials: int, n_workers: int, progress: bool = True
) -> optuna.Study:
    """Run the study's remaining trials (up to ``n_trials`` finished) in worker processes."""
    study = open_study(*study_args)
    todo = max(n_trials - finished(study), 0)
    shares = [todo // n_workers + (i < todo % n_workers) for i in range(n_workers)]
    ctx = mp.get_context("spawn")
    procs = [
        ctx.Process(target=_worker, args=(settings, study_args, i, share, n_trials))
        for i, share in enumerate(shares)
        if share
    ]
    for p in procs:
        p.start()
    bar = progress_bar(total=n_trials, initial=n_trials - todo, desc="trials", enabled=progress)
    try:
        while any(p.is_alive() for p in procs):
            time.sleep(2.0)
            bar.n = min(finished(study), n_trials)
            bar.refresh()
        bar.n = min(finished(study), n_trials)
        bar.refresh()
    finally:
        bar.close()
        for p in procs:
            p.join()
    failed = [p.exitcode for p in procs if p.exitcode]
    if failed:
        raise RuntimeError(f"{len(failed)} tuning worker(s) exited with codes {failed}")
    bad = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
    if bad:
        print(f"warning: {len(bad)} trial(s) failed: {[t.number for t in bad]}")
    return study
