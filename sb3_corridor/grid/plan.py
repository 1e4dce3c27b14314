"""The runs and evaluation columns of a grid spec, resolved, and what each run's folder says.

Every run's settings are merged exactly as ``python -m sb3_corridor.train`` merges them
(``training.hyperparams.merged_settings``: the yml blocks of its preset and scenario,
then the spec's overrides) and resolved and checked by ``training.settings`` (no
simulation starts), so a bad spec fails in one line before anything trains; a worker
resolves the same request again (``backends``).

A run's folder is ``<out>/runs/<method>_<scenario>_<budget>_s<seed>-<key>``: ``key`` hashes
the resolved settings (algorithm, seed, run settings, algorithm kwargs) and the source
of the code training depends on, so a changed spec or changed code gets a new folder
(trained anew) and every other run keeps its own. ``grid_run.json`` in the folder is its
manifest: the settings, the code version, where its log is, and how it ended.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_corridor.grid.spec import GridSpec, MethodSpec, ScenarioSpec
from sb3_corridor.results.cells import _MODEL_CODE, code_version
from sb3_corridor.results.methods import format_budget
from sb3_corridor.sim.config import ConfigError

TRAIN_CODE = (*_MODEL_CODE, "callbacks", "training")  # what a trained model depends on
MANIFEST = "grid_run.json"
MODEL_FILES = {"best": "best_model.zip", "final": "final_model.zip"}


@dataclass(frozen=True)
class RunJob:
    """One training run of the grid, resolved.

    :param id: readable name (method, scenario, budget, seed)
    :param key: hash of the resolved settings and the training code
    :param settings: hash of the resolved settings alone
    :param run: run settings (``TrainingRun``'s ``run``)
    :param algo_kwargs: algorithm keyword arguments
    :param run_dir: its ``TrainingRun`` folder
    :param log: its log file (kept outside ``run_dir``: a run that fails to start
        removes its folder, its log must stay)
    :param cpus: cores it keeps busy: one per SUMO process (``n_envs``)
    :param columns: the grid scenarios (keys) in whose columns its model is evaluated:
        the one it trained on, or every one for a method that ``train_on`` another
    """

    id: str
    key: str
    method: str
    scenario: str
    budget: float
    seed: int
    algo: str
    run: dict[str, Any]
    algo_kwargs: dict[str, Any]
    code: str
    settings: str
    run_dir: Path
    log: Path
    cpus: int
    columns: tuple[str, ...] = ()

    def model(self, which: str = "best") -> Path:
        """The saved model the reports evaluate (``best`` or ``final``)."""
        return self.run_dir / MODEL_FILES[which]

    def reported(self, which: str = "best") -> bool:
        """Whether its model joins the reports: the run is finished (``final_model.zip``)
        and has that model. A run stopped part-way keeps a ``best_model.zip`` from its
        periodic evaluations; it is not the method at the grid's budget."""
        return (self.run_dir / MODEL_FILES["final"]).exists() and self.model(which).exists()

    def payload(self) -> dict[str, Any]:
        """Plain data a worker process (or Ray task) trains it from."""
        return {
            "id": self.id,
            "key": self.key,
            "algo": self.algo,
            "seed": self.seed,
            "run": self.run,
            "algo_kwargs": self.algo_kwargs,
            "code": self.code,
            "settings": self.settings,
            "run_dir": str(self.run_dir.resolve()),
            "log": str(self.log.resolve()),
            "cpus": self.cpus,
        }


def budget_tag(budget: float) -> str:
    """A budget in folder names (``4e+05`` -> ``4e5``)."""
    return format_budget(budget).replace("e+0", "e").replace("e+", "e")


def settings_hash(algo: str, seed: int, run: dict[str, Any], algo_kwargs: dict[str, Any]) -> str:
    """Hash of what a run trains with (``num_threads`` is compute, not a condition)."""
    blob = {
        "algo": algo,
        "seed": seed,
        "run": {k: v for k, v in run.items() if k != "num_threads"},
        "algo_kwargs": algo_kwargs,
    }
    return hashlib.sha1(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()


def resolve_run(
    spec: GridSpec, method: MethodSpec, scenario: ScenarioSpec, budget: float, seed: int
) -> RunJob:
    """The run of ``method`` on ``scenario`` at ``budget`` with ``seed``, its settings
    resolved and checked (a ``ConfigError`` names the method and scenario); a method that
    trains on a scenario of its own (``train_on``) trains there whatever ``scenario`` is,
    and is evaluated in every scenario's columns."""
    from sb3_corridor.training.hyperparams import merged_settings
    from sb3_corridor.training.settings import check_policy_name

    shown = tuple(s.key for s in spec.scenarios)
    if method.train_on is not None:
        scenario = method.train_on
    else:
        shown = (scenario.key,)
    where = f"methods.{method.key} on {scenario.key}"
    overrides = copy.deepcopy(method.run)
    evaluation = overrides.pop("eval", None) or {}
    if not isinstance(evaluation, dict):
        raise ConfigError(f"{where}: eval: expected a mapping of freq, episodes, env_kwargs")
    try:
        run, algo_kwargs = merged_settings(
            method.algo,
            method.preset,
            None,
            scenario.scenario,
            algo_overrides=copy.deepcopy(method.hyperparams),
            run_overrides={**overrides, "policy": method.policy, "n_timesteps": budget},
            eval_overrides=evaluation,
            env_kwargs={**scenario.env_kwargs, **method.env_kwargs},
        )
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    check_policy_name(method.algo, run["policy"], f"methods.{method.key}.policy")
    code = code_version(TRAIN_CODE)
    settings = settings_hash(method.algo, seed, run, algo_kwargs)
    key = hashlib.sha1((settings + code).encode()).hexdigest()[:10]
    run_id = f"{method.key}_{scenario.key}_{budget_tag(budget)}_s{seed}"
    return RunJob(
        id=run_id,
        key=key,
        method=method.key,
        scenario=scenario.key,
        budget=budget,
        seed=seed,
        algo=method.algo,
        run=run,
        algo_kwargs=algo_kwargs,
        code=code,
        settings=settings,
        run_dir=spec.out / "runs" / f"{run_id}-{key}",
        log=spec.out / "logs" / f"{run_id}-{key}.log",
        cpus=max(int(run.get("n_envs", 1)), 1),
        columns=shown,
    )


def check_run(job: RunJob, where: str) -> None:
    """Resolve the run's settings without starting it: env options, curriculum and
    policy are checked as ``train`` checks them (``training.settings``; imports torch)."""
    from sb3_corridor.training.settings import resolve_settings

    try:
        resolve_settings(job.algo, job.run, job.algo_kwargs, job.seed)
    except (ConfigError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from None


def older_code_run(job: RunJob) -> RunJob | None:
    """The same run (same settings) finished with another version of the training code,
    if one is in the grid's folder: ``job`` moved to its folder (``--reuse-older-code``)."""
    for manifest_file in sorted(job.run_dir.parent.glob(f"{job.id}-*/{MANIFEST}")):
        folder = manifest_file.parent
        manifest = read_manifest(folder)
        finished = (folder / "final_model.zip").exists()
        if (
            finished
            and manifest.get("status") == "done"
            and manifest.get("settings") == job.settings
        ):
            log = Path(manifest.get("log") or job.log)
            return dataclasses.replace(job, run_dir=folder, log=log, code=manifest.get("code", ""))
    return None


def resolve_runs(
    spec: GridSpec, check: bool = True, reuse_older_code: bool = False
) -> list[RunJob]:
    """Every run of the grid (scenario, method, budget, seed order); ``check``: build
    each distinct configuration's ``TrainingRun`` (seeds share one check);
    ``reuse_older_code``: a run not finished with this code takes the folder of the same
    run finished with an older one (:func:`older_code_run`)."""
    jobs = []
    for j, scenario in enumerate(spec.scenarios):
        for method in spec.methods:
            if method.train_on is not None and j:
                continue  # trained once, on its own scenario
            for budget in method.budgets:
                for i, seed in enumerate(spec.seeds):
                    job = resolve_run(spec, method, scenario, budget, seed)
                    if check and i == 0:
                        check_run(job, f"methods.{method.key} on {scenario.key}")
                    if reuse_older_code and not (job.run_dir / "final_model.zip").exists():
                        job = older_code_run(job) or job
                    jobs.append(job)
    ids = [j.id for j in jobs]
    if len(set(ids)) != len(ids):
        raise ConfigError("methods: two runs have the same name; rename a method")
    return jobs


def columns(spec: GridSpec) -> list[tuple[ScenarioSpec, float, Any]]:
    """(scenario, CV rate, ``EnvConfig``) of every evaluation column, validated."""
    from sb3_corridor.envs.config import EnvConfig

    out = []
    for scenario in spec.scenarios:
        for rate in spec.evaluation.cv_rates:
            options = {
                "scenario": scenario.scenario,
                **scenario.env_kwargs,
                **spec.evaluation.env_kwargs,
                "cv_rate": rate,
            }
            try:
                out.append((scenario, rate, EnvConfig.from_kwargs(**options)))
            except (ConfigError, ValueError, TypeError) as err:
                raise ConfigError(
                    f"evaluation on {scenario.key} at cv_rate {rate}: {err}"
                ) from None
    return out


def read_manifest(run_dir: Path) -> dict[str, Any]:
    """A run's ``grid_run.json`` (``{}`` when missing or unreadable)."""
    try:
        return json.loads((run_dir / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def write_manifest(run_dir: Path, data: dict[str, Any]) -> None:
    """Write ``grid_run.json`` atomically (a reader never sees half of it)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / f".{MANIFEST}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, run_dir / MANIFEST)


def _alive(host: str | None, pid: Any) -> bool:
    """Whether ``pid`` is a live process of this machine (another machine's: unknown,
    taken as not alive: a Ray task dies with the grid command that submitted it)."""
    if host != socket.gethostname() or not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_status(job: RunJob, model: str = "best") -> tuple[str, str]:
    """(state, detail) of a run's folder: ``done``; ``running`` (by a live process of
    this machine, e.g. another grid command); ``resume`` (a checkpoint to continue
    from); ``failed`` (last attempt failed: trained again); ``todo``."""
    d = job.run_dir
    manifest = read_manifest(d)
    if (d / "final_model.zip").exists() and job.model(model).exists():
        wall = manifest.get("wall_s")
        return "done", f"{wall / 60:.1f} min" if isinstance(wall, (int, float)) else ""
    if manifest.get("status") == "running" and _alive(manifest.get("host"), manifest.get("pid")):
        return "running", f"pid {manifest['pid']}"
    state_file = d / "run_state.json"
    if state_file.exists():
        try:
            steps = json.loads(state_file.read_text()).get("timesteps", 0)
        except (OSError, json.JSONDecodeError):
            steps = 0
        return "resume", f"from {steps:.0f} / {job.budget:.0f} steps"
    if manifest.get("status") == "failed":
        return "failed", f"{manifest.get('error', '')} (log {job.log})"
    return "todo", ""


def seconds_per_step(jobs: list[RunJob]) -> float | None:
    """Mean training wall time per agent-step of the finished runs (from their
    manifests; ``None`` before any finished)."""
    rates = []
    for job in jobs:
        manifest = read_manifest(job.run_dir)
        wall, steps = manifest.get("wall_s"), manifest.get("steps_trained")
        if manifest.get("status") == "done" and wall and steps:
            rates.append(float(wall) / float(steps))
    return sum(rates) / len(rates) if rates else None


def core_hours(jobs: list[RunJob]) -> tuple[int, float]:
    """(runs done, their measured cost in core-hours: training wall time of every attempt
    x the cores each run reserves), from the manifests."""
    done, total = 0, 0.0
    for job in jobs:
        manifest = read_manifest(job.run_dir)
        if manifest.get("status") == "done":
            done += 1
            total += float(manifest.get("wall_s_total", 0.0)) * job.cpus / 3600
    return done, total


def now() -> str:
    """A manifest timestamp."""
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
