"""Where a grid's runs execute: worker processes of this machine, or Ray tasks on a cluster.

Both backends run the same function, :func:`train_run`, one run per process (libsumo
allows one simulation per process): locally in a ``spawn``\\ ed process per run, at most
``--jobs`` at once; on Ray as a task with ``num_cpus`` = the run's SUMO processes and
``max_calls=1`` (a fresh worker process per run). Results go to the run folders, so Ray
needs a folder every node sees (NFS, a cluster file system): the grid command passes
absolute paths. Evaluation cells run the same way: locally in the evaluation runner's
worker pool, on Ray one task (one CPU) per cell whose result is handed back to the
command, which writes the cell cache.

No scheduler and no sockets of our own: Ray is the cluster engine (``ray.init``,
``ray.remote``, ``ray.wait``); its usage-stats reporting is switched off before it is
imported (``RAY_USAGE_STATS_ENABLED=0``, unless the user set it), and a Ray instance this
command starts has no dashboard.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import signal
import socket
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sb3_corridor.grid.plan import RunJob, now, read_manifest, write_manifest

USAGE_STATS_VAR = "RAY_USAGE_STATS_ENABLED"


def _redirect_output(log: Path) -> None:
    """Send this process's stdout and stderr (file descriptors: SUMO's and the child
    processes' output too) to the end of ``log``."""
    log.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout.reconfigure(line_buffering=True)
    sys.stderr.reconfigure(line_buffering=True)


def _ray_node() -> str | None:
    """The Ray node this process is a worker of (``None`` outside Ray)."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    return ray.get_runtime_context().get_node_id()


def train_run(job: dict[str, Any], share: int | None = None) -> dict[str, Any]:
    """Train (or resume) one run of a grid in this process; returns ``{"status": "done"
    | "failed", "error", "wall_s"}`` and records it in the run's manifest.

    :param job: :meth:`RunJob.payload`
    :param share: runs of ours sharing this machine's cores (``threads.configure``);
        ``None``: the cores divided by the run's ``cpus`` (a Ray task's share of a node)
    """
    from sb3_corridor.threads import configure, usable_cores

    # before torch is imported (the training modules import it)
    configure(share=share or max(usable_cores() // int(job["cpus"]), 1))
    run_dir, log = Path(job["run_dir"]), Path(job["log"])
    _redirect_output(log)
    started = time.monotonic()
    previous = read_manifest(run_dir)
    resume = (run_dir / "run_state.json").exists()
    print(
        f"\n=== {now()} {job['id']} on {socket.gethostname()} (pid {os.getpid()}): "
        f"{'resuming' if resume else 'starting'} {job['run_dir']}",
        flush=True,
    )
    if not resume and run_dir.exists():  # a start killed before its first checkpoint
        shutil.rmtree(run_dir)
    manifest = {
        "id": job["id"],
        "key": job["key"],
        "code": job["code"],
        "settings": job["settings"],
        "algo": job["algo"],
        "seed": job["seed"],
        "run": job["run"],
        "algo_kwargs": job["algo_kwargs"],
        "log": job["log"],
        "host": socket.gethostname(),
        "node": _ray_node(),
        "pid": os.getpid(),
        "status": "running",
        "started": now(),
        "attempts": int(previous.get("attempts", 0)) + 1,
        "wall_s_before": float(previous.get("wall_s_total", 0.0)),
    }
    write_manifest(run_dir, manifest)
    try:
        from sb3_corridor.sim.config import ConfigError
        from sb3_corridor.training.run import TrainingRun
        from sb3_corridor.training.settings import resolve_settings

        training = None
        if resume:
            try:
                training = TrainingRun.resume(run_dir, verbose=1)
            except ConfigError as err:  # no checkpoint loads: train from the start
                print(f"{err}; starting again", flush=True)
                shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
                (run_dir / "run_state.json").unlink(missing_ok=True)
        start_steps = int(training.state["timesteps"]) if training is not None else 0
        if training is None:
            settings = resolve_settings(
                job["algo"], job["run"], job["algo_kwargs"], int(job["seed"])
            )
            training = TrainingRun(settings, run_dir, verbose=1)
        training.train(progress_bar=False)
        status, error = "done", ""
    except Exception as err:  # a failed run is reported; the grid goes on with the rest
        traceback.print_exc()
        status = "failed"
        error = (str(err).strip().splitlines() or [type(err).__name__])[0]
        start_steps = 0
    wall = time.monotonic() - started
    manifest.update(
        status=status,
        error=error,
        finished=now(),
        wall_s=wall,
        wall_s_total=manifest["wall_s_before"] + wall,
        steps_trained=float(job["run"]["n_timesteps"]) - start_steps,
    )
    write_manifest(run_dir, manifest)
    print(f"=== {now()} {job['id']}: {status} in {wall:.0f} s {error}", flush=True)
    return {"status": status, "error": error, "wall_s": wall}


def _exit_on_term(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def _train_process(job: dict[str, Any], share: int) -> None:
    """A local worker process: one run, exit code 1 when it failed.

    SIGTERM (the grid stopping, :meth:`LocalBackend.close`) ends the run through its
    ``finally`` blocks, which close its simulation processes and evaluation workers; the
    default action would end this process alone and leave those running, orphaned."""
    signal.signal(signal.SIGTERM, _exit_on_term)
    result = train_run(job, share)
    sys.exit(0 if result["status"] == "done" else 1)


def evaluate_cell_task(
    policy: str, config: dict[str, Any], seeds: list[int], allow_pickle: bool = False
) -> dict[str, Any]:
    """One evaluation cell in this process (a Ray task of one CPU, a fresh process)."""
    from sb3_corridor.threads import configure, usable_cores

    configure(share=usable_cores())  # one core of the node
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.evaluation.runner import evaluate_policies

    env = EnvConfig.from_kwargs(**config)
    return evaluate_policies([policy], env, seeds, progress=False, allow_pickle=allow_pickle)[0]


class LocalBackend:
    """Runs in ``spawn``\\ ed worker processes of this machine, ``jobs`` at once.

    :param jobs: runs at once (each keeps ``n_envs`` SUMO processes busy); also the
        evaluation runner's worker processes
    """

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = jobs
        self.slots = jobs
        self._ctx = mp.get_context("spawn")
        self._procs: dict[str, tuple[RunJob, Any]] = {}

    def run_slots(self, cpus: int) -> int:
        """Runs of ``cpus`` cores each that go at once (the ETA's width)."""
        return self.jobs

    def can_submit(self) -> bool:
        """Whether a worker is free for another run."""
        return len(self._procs) < self.jobs

    def submit(self, job: RunJob) -> None:
        """Start ``job`` in a new worker process."""
        proc = self._ctx.Process(
            target=_train_process, args=(job.payload(), self.jobs), name=f"grid-{job.id}"
        )
        proc.start()
        self._procs[job.id] = (job, proc)

    def running(self) -> list[RunJob]:
        """Runs started and not yet finished."""
        return [job for job, _ in self._procs.values()]

    def wait(self, timeout: float) -> list[tuple[RunJob, dict[str, Any]]]:
        """The runs that finished within ``timeout`` seconds, with their results."""
        deadline = time.monotonic() + timeout
        while True:
            done = [(job, proc) for job, proc in self._procs.values() if not proc.is_alive()]
            if done or time.monotonic() >= deadline:
                break
            time.sleep(0.2)
        out = []
        for job, proc in done:
            proc.join()
            del self._procs[job.id]
            manifest = read_manifest(job.run_dir)
            if proc.exitcode == 0:
                out.append((job, {"status": "done", "wall_s": manifest.get("wall_s")}))
            else:  # a crash (signal, out of memory) leaves no error in the manifest
                error = manifest.get("error") or f"worker exited with code {proc.exitcode}"
                out.append((job, {"status": "failed", "error": error}))
        return out

    def evaluate(
        self, cells: list[tuple[str, Any]], seeds: list[int], allow_pickle: bool = False
    ) -> Iterator[tuple[tuple[str, Any], dict[str, Any] | Exception]]:
        """(cell, result or the error) of every (policy, ``EnvConfig``) cell: the cells of
        one config in one worker pool (as ``benchmark`` does), a failing pool retried
        cell by cell so that one bad model does not stop the others."""
        from sb3_corridor.evaluation.runner import evaluate_policies

        by_config: dict[int, list[tuple[str, Any]]] = {}
        for cell in cells:
            by_config.setdefault(id(cell[1]), []).append(cell)

        def evaluate(policies: list[str], config: Any) -> list[dict[str, Any]]:
            return evaluate_policies(
                policies, config, seeds, n_jobs=self.jobs, isolate=True, progress=False,
                allow_pickle=allow_pickle,
            )  # fmt: skip

        for group in by_config.values():
            config = group[0][1]
            try:
                yield from zip(group, evaluate([p for p, _ in group], config), strict=True)
            except Exception:  # one model's failure: find it, keep the others
                for cell in group:
                    try:
                        yield cell, evaluate([cell[0]], config)[0]
                    except Exception as err:
                        yield cell, err

    def close(self) -> None:
        """Stop the workers still running (an interrupted grid); their runs resume from
        their checkpoints next time."""
        for _, proc in self._procs.values():
            if proc.is_alive():
                proc.terminate()
        for _, proc in self._procs.values():
            proc.join(timeout=30)
            if proc.is_alive():  # its clean-up hangs: stop it
                proc.kill()
                proc.join()
        self._procs.clear()


def ray_module() -> Any:
    """``ray``, imported with its usage-stats reporting off unless the user chose."""
    os.environ.setdefault(USAGE_STATS_VAR, "0")
    try:
        import ray
    except ImportError:
        raise ImportError(
            "--ray needs Ray: pip install 'sb3_corridor[ray]' (or pip install 'ray>=2.9')"
        ) from None
    return ray


class RayBackend:
    """Submits every run as a Ray task (``num_cpus`` = its SUMO processes, a fresh worker
    process per task); Ray queues them until a node has the cores free.

    :param address: a running cluster (``auto``, ``HOST:PORT``, ``ray://HOST:10001``), or
        ``local`` for a Ray instance of this machine's cores, started for this command
    """

    name = "ray"

    def __init__(self, address: str) -> None:
        ray = ray_module()
        self.ray = ray
        if not ray.is_initialized():
            if address == "local":  # this machine only: loopback, no dashboard
                ray.init(include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
            else:
                ray.init(address=address, log_to_driver=False)
        self.cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = self.cpus
        # max_calls=1: a fresh worker process per task (libsumo, the thread sizing)
        self._train = ray.remote(max_calls=1, max_retries=0)(train_run)
        self._eval = ray.remote(max_calls=1, max_retries=0, num_cpus=1)(evaluate_cell_task)
        self._refs: dict[Any, RunJob] = {}

    def run_slots(self, cpus: int) -> int:
        """Runs of ``cpus`` cores each that the cluster runs at once (the ETA's width)."""
        return max(self.cpus // max(cpus, 1), 1)

    def can_submit(self) -> bool:
        """Always: Ray queues what the cluster cannot start yet."""
        return True

    def submit(self, job: RunJob) -> None:
        """Submit ``job`` as a task that needs ``job.cpus`` CPUs."""
        ref = self._train.options(num_cpus=job.cpus, name=f"train {job.id}").remote(
            job.payload(), None
        )
        self._refs[ref] = job

    def running(self) -> list[RunJob]:
        """Runs submitted and not yet finished (running or queued)."""
        return list(self._refs.values())

    def wait(self, timeout: float) -> list[tuple[RunJob, dict[str, Any]]]:
        """The runs that finished within ``timeout`` seconds, with their results."""
        if not self._refs:
            time.sleep(min(timeout, 0.2))
            return []
        ready, _ = self.ray.wait(
            list(self._refs), num_returns=len(self._refs), timeout=timeout, fetch_local=True
        )
        out = []
        for ref in ready:
            job = self._refs.pop(ref)
            try:
                out.append((job, self.ray.get(ref)))
            except Exception as err:  # the worker died (node lost, out of memory)
                first = (str(err).strip().splitlines() or [type(err).__name__])[0]
                out.append((job, {"status": "failed", "error": first}))
        return out

    def evaluate(
        self, cells: list[tuple[str, Any]], seeds: list[int], allow_pickle: bool = False
    ) -> Iterator[tuple[tuple[str, Any], dict[str, Any] | Exception]]:
        """(cell, result or the error) of every cell: one task of one CPU per cell."""
        refs = {
            self._eval.remote(policy, config.to_dict(), list(seeds), allow_pickle): (policy, config)
            for policy, config in cells
        }
        pending = list(refs)
        while pending:
            ready, pending = self.ray.wait(pending, num_returns=1)
            for ref in ready:
                try:
                    yield refs[ref], self.ray.get(ref)
                except Exception as err:
                    yield refs[ref], err

    def close(self) -> None:
        """Cancel what is still queued or running (an interrupted grid)."""
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        self._refs.clear()
