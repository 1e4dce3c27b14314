"""Study storage and worker processes.

Storage: an Optuna journal file under the study folder by default (no server; safe for
several processes on one machine), or any RDB URL (``postgresql://user@host/db``,
``sqlite:///file.db``) so that workers on many machines join one study by name. An RDB
study runs with heartbeats: a trial whose worker was killed is marked failed after the
grace period and retried once.

libsumo allows one simulation per process, so parallel trials are worker *processes*
(``spawn``), never Optuna's ``n_jobs`` threads. The remaining trials are split between
the workers as they go: a worker starts a trial only while the study (every worker, every
machine) has fewer finished or running trials than requested, so it ends with exactly
that many finished. A failed trial is replaced; a configuration error stops the workers
and the command exits non-zero.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from sb3_corridor.progress import progress_bar
from sb3_corridor.threads import configure as configure_threads
from sb3_corridor.tuning.objective import CONFIG_ERROR, TuneSettings, objective

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


class StorageError(ValueError):
    """``--storage`` cannot be opened (message: one line)."""


def make_storage(spec: str | None, study_dir: str | Path) -> Any:
    """An Optuna storage from ``--storage`` (``None``: ``<study_dir>/journal.log``).

    A missing folder of a journal file or of an SQLite database is created.

    :raises StorageError: an unknown URL scheme, a server that does not answer, a path
        that cannot be written
    """
    try:
        if spec and "://" in spec:
            if spec.startswith("sqlite:///"):
                Path(spec.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
            return optuna.storages.RDBStorage(
                spec,
                heartbeat_interval=60,
                grace_period=180,
                heartbeat_stale_trial_callback=_retry_stale(max_retry=1),
            )
        path = Path(spec) if spec else Path(study_dir) / "journal.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
    except Exception as err:  # SQLAlchemy, driver and OS errors: many types, one line
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise StorageError(f"storage: cannot open {spec!r} ({first})") from None


def worker_seed(seed: int, index: int) -> int:
    """The sampler seed of worker ``index``: distinct per worker, per machine and per
    process, so that the same command started on two machines (one shared study) does
    not sample the same parameters; ``seed`` still changes them all."""
    entropy = [seed, index, zlib.crc32(socket.gethostname().encode()), os.getpid()]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def make_sampler(name: str, seed: int) -> optuna.samplers.BaseSampler:
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=5, multivariate=True)


def make_pruner(name: str, warmup_steps: int = 0) -> optuna.pruners.BasePruner:
    """``warmup_steps``: the median pruner stops no trial before it has reported at
    this many agent-steps (the steps of ``trial.report``)."""
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=warmup_steps)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


def open_study(study_name: str, storage_spec: str | None, study_dir: str, sampler: str,
               pruner: str, seed: int, pruner_warmup: int = 0) -> optuna.Study:  # fmt: skip
    """Create the study, or load it to continue (same name and storage); the sampler and
    the pruner (``pruner_warmup``: :func:`make_pruner`'s) are this process's, not stored."""
    return optuna.create_study(
        study_name=study_name,
        storage=make_storage(storage_spec, study_dir),
        direction="minimize",
        sampler=make_sampler(sampler, seed),
        pruner=make_pruner(pruner, pruner_warmup),
        load_if_exists=True,
    )


def finished(study: optuna.Study) -> int:
    """Trials that completed or were pruned."""
    return len(study.get_trials(deepcopy=False, states=FINISHED))


# WAITING trials (an RDB study's retries of a dead worker's trial) are not counted: the
# next ``ask`` takes them up
CLAIMED = (*FINISHED, TrialState.RUNNING)
WORKER_ATTR = "worker"  # user attribute: "<host>:<pid>" of the process running the trial
MAX_FAILURES_IN_A_ROW = 3  # a worker whose trials keep failing stops (the caller reports)


def _worker(
    settings: TuneSettings, study_args: tuple, index: int, total: int, share: int = 1
) -> None:
    """Run trials until the study (all workers, all machines) has ``total`` trials
    finished or running, so it ends with exactly ``total`` finished (failed ones are
    replaced, at most ``MAX_FAILURES_IN_A_ROW`` in a row). ``share``: the workers on
    this machine, which split its cores (:func:`sb3_corridor.threads.configure`)."""
    configure_threads(share=share)
    name, storage, study_dir, sampler, pruner, seed, warmup = study_args
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(name, storage, study_dir, sampler, pruner, worker_seed(seed, index), warmup)
    me = f"{socket.gethostname()}:{os.getpid()}"

    def run(trial: optuna.Trial) -> float:
        trial.set_user_attr(WORKER_ATTR, me)
        return objective(trial, settings)

    failures = 0
    # a trial is started only while the study has fewer than ``total`` finished or
    # running ones; workers that check within the same instant may still each start one
    while True:
        if storage and "://" in storage:  # heartbeats: fail a dead worker's trial first
            optuna.storages.fail_stale_trials(study)
        if len(study.get_trials(deepcopy=False, states=CLAIMED)) >= total:
            break
        mine: list[optuna.trial.FrozenTrial] = []  # this worker's trial, as it ended
        study.optimize(
            run,
            n_trials=1,
            catch=(RuntimeError, ValueError),
            callbacks=[lambda _, trial, mine=mine: mine.append(trial)],
        )
        last = mine[-1]
        failures = failures + 1 if last.state == TrialState.FAIL else 0
        if failures >= MAX_FAILURES_IN_A_ROW or CONFIG_ERROR in last.user_attrs:
            break


def _alive(worker: str | None) -> bool:
    """Whether ``"<host>:<pid>"`` is a live process of this machine (another machine's
    cannot be checked: taken as alive)."""
    host, _, pid = (worker or "").rpartition(":")
    if not pid.isdigit():
        return False  # a trial of a run before workers were recorded
    if host != socket.gethostname():
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_stale_trials(study: optuna.Study) -> list[int]:
    """Mark failed the RUNNING trials of an embedded (journal) study whose worker process
    is gone (a killed run); trials of live workers (another ``tune`` command on the same
    study) are left alone. (RDB studies do this with heartbeats.) Returns their numbers."""
    running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    stale = [t for t in running if not _alive(t.user_attrs.get(WORKER_ATTR))]
    for trial in stale:
        study.tell(trial.number, state=TrialState.FAIL)
    return [t.number for t in stale]


def run_workers(
    settings: TuneSettings, study_args: tuple, n_trials: int, n_workers: int, progress: bool = True
) -> optuna.Study:
    """Run the study's remaining trials (up to ``n_trials`` finished) in worker processes."""
    study = open_study(*study_args)
    if not (study_args[1] and "://" in study_args[1]):
        stale = fail_stale_trials(study)
        if stale:
            print(f"trials {stale} were left running by a killed run: marked failed, rerun")
    todo = max(n_trials - finished(study), 0)
    n_local = min(n_workers, todo)
    ctx = mp.get_context("spawn")
    procs = [
        ctx.Process(target=_worker, args=(settings, study_args, i, n_trials, n_local))
        for i in range(n_local)
    ]
    for p in procs:
        p.start()
    bar = progress_bar(total=n_trials, initial=n_trials - todo, desc="trials", enabled=progress)
    try:
        while any(p.is_alive() for p in procs):
            time.sleep(2.0)
            # update, not refresh: a log file gets a line every LOG_INTERVAL, not every poll
            bar.update(min(finished(study), n_trials) - bar.n)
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


def config_errors(study: optuna.Study, since: int = 0) -> list[str]:
    """The configuration errors that failed trials numbered ``since`` or later
    (``objective``): a command reports its own, not those of earlier commands."""
    bad = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
    return [
        t.user_attrs[CONFIG_ERROR]
        for t in bad
        if CONFIG_ERROR in t.user_attrs and t.number >= since
    ]


def _retry_stale(max_retry: int):
    """Optuna's callback that re-queues a trial whose worker died (``RetryFailedTrial
    Callback`` before Optuna 4.9 renamed it)."""
    import optuna

    cls = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    return (cls or optuna.storages.RetryFailedTrialCallback)(max_retry=max_retry)
