"""Run policies for many episodes on fixed seeds, in parallel worker processes.

libsumo allows one simulation per process, so parallelism is a ``spawn`` process pool:
each worker keeps one environment alive and reuses it (``simulation.load`` between
episodes) for every episode it is handed. Results do not depend on the number of
workers: episode i always runs on seed ``episode_seeds(seed, n)[i]``.

A policy is a baseline name (``sb3_corridor.baselines``) or the path of a saved SB3
model (``.zip``, any algorithm of ``sb3_corridor.algos``), run deterministically through
``model.predict``; a recurrent model's LSTM state is carried through the episode. A
hierarchical model with ``{corridor: K}`` after its name plays with its planner's
corridor lane fixed to K (``saved.model_spec``).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from sb3_corridor.baselines import BASELINES, get_baseline, is_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.envs.vec import WorkerFailure
from sb3_corridor.evaluation.stats import summarize
from sb3_corridor.pretrained import is_pretrained
from sb3_corridor.progress import progress_bar
from sb3_corridor.saved import SavedModel, model_spec
from sb3_corridor.sim.collisions import collision_rates
from sb3_corridor.threads import configure as configure_threads

METRIC_KEYS = (
    "t_emv",
    "t_corridor",
    "emv_blocked_time",
    "traffic_efficiency",
    "background_delay",
)


def check_policy(policy: str, allow_pickle: bool = False) -> str:
    """Validate a policy name or model path; returns it, raises ``ValueError`` otherwise
    (a model file that is not a model, or that the weights-only loader refuses)."""
    if is_baseline(policy):
        get_baseline(policy)  # options are checked here
        return policy
    base = model_spec(policy)[0]
    if is_pretrained(base) or base.endswith(".zip"):
        SavedModel.read(policy, allow_pickle)
        return policy
    raise ValueError(
        f"policy: unknown {policy!r}; choose from {', '.join(BASELINES)} "
        "or the path of a saved model (.zip) or pretrained:<name> (pretrained:list)"
    )


class _PolicyRunner:
    """Turns observations into actions for one policy (baseline rule or SB3 model)."""

    def __init__(self, policy: str, allow_pickle: bool = False) -> None:
        self.policy = policy
        self._model = None
        self._act = None
        self._saved: SavedModel | None = None
        self._recurrent = False
        self._state = None
        self._start = None
        self._sized: tuple[EnvConfig, int | None] | None = None  # (config, model obs size)
        if is_baseline(policy):
            self._act = get_baseline(policy).act
        else:  # trained models: loaded lazily, per worker
            from sb3_corridor.algos.registry import is_recurrent

            self._saved = SavedModel.read(policy, allow_pickle)
            self._model = self._saved.load()
            self._recurrent = is_recurrent(self._model)
            if self._saved.corridor is not None:  # the planner fixed to one side
                self._model.policy.fixed_corridor = self._saved.corridor

    def reset(self) -> None:
        """Start of an episode: forget any recurrent state."""
        self._state, self._start = None, None

    def env_config(self, config: EnvConfig) -> EnvConfig:
        """The config this policy runs on (a model's action mode and observation size)."""
        if self._saved is not None:
            return self._saved.env_config(config)
        return get_baseline(self.policy).env_config(config)

    def actions(self, env: CorridorParallelEnv, obs: dict[str, np.ndarray]) -> dict:
        if self._act is None and self._model is None:
            return {}
        batch = np.stack([obs[a] for a in env.possible_agents])
        if self._saved is not None:  # a plain scenario's model on a variant: without its fields
            if self._sized is None or self._sized[0] is not env.config:
                self._sized = (env.config, self._saved.observation_size(env.config))
            size = self._sized[1]
            batch = batch if size is None else batch[:, :size]
        if self._recurrent:
            if self._start is None:
                self._start = np.ones(len(batch), dtype=bool)
            acts, self._state = self._model.predict(
                batch, state=self._state, episode_start=self._start, deterministic=True
            )
            self._start = np.zeros(len(batch), dtype=bool)
        elif self._model is not None:
            acts, _ = self._model.predict(batch, deterministic=True)
        else:
            acts = self._act(batch, env.layout, env.config.scenario)
        return {a: acts[i] for i, a in enumerate(env.possible_agents) if a in env.agents}


def run_episode(env: CorridorParallelEnv, runner: _PolicyRunner, seed: int) -> dict[str, Any]:
    """Play one episode on ``seed``; returns its final metrics plus scenario facts."""
    obs, _ = env.reset(seed=seed)
    runner.reset()
    while env.agents:
        obs, *_ = env.step(runner.actions(env, obs))
    spec = env.episode_spec
    facts = {"incident_lane": spec.incident_lane} if spec.incident_lane >= 0 else {}
    if env.config.scenario.junction:
        facts.update(emv_turn=spec.emv_turn, red_remaining=spec.red_remaining)
    if env.platoon_corridor is not None:  # the side a committing planner chose
        facts["corridor"] = env.platoon_corridor
    log = env.simulation.collision_log  # who hit whom (sim.collisions), when any
    if log:
        facts["collisions"] = list(log)
    return {
        "seed": seed,
        "vehicles": spec.n_vehicles,
        "cvs": spec.n_cvs,
        **facts,
        **env.last_episode_metrics,
    }


# ---------------------------------------------------------------- worker side
_WORKER: dict[str, Any] = {"key": None, "env": None, "runner": None}
WORKER_THREADS = 1  # torch threads per worker: the workers already use one core each


def _init_worker(threads: int) -> None:
    """Limit torch's threads in a worker process (its default, one per core, makes the
    workers fight over the cores: 3.9 instead of 8.3 episodes/s with 2 workers on 2 cores),
    before the worker imports torch (:mod:`sb3_corridor.threads`)."""
    configure_threads(threads)


def worker_pool(n_jobs: int) -> ProcessPoolExecutor:
    """The ``spawn`` process pool episodes run in (never fork a process that may hold
    libsumo), each worker limited to ``WORKER_THREADS`` torch threads."""
    return ProcessPoolExecutor(
        max_workers=max(n_jobs, 1),
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(WORKER_THREADS,),
    )


def _worker_episode(
    policy: str, config_json: str, seed: int, allow_pickle: bool = False
) -> dict[str, Any]:
    """Run one episode in a worker, reusing its env / policy when the task matches."""
    key = (policy, config_json, allow_pickle)
    if _WORKER["key"] != key:
        if _WORKER["env"] is not None:
            _WORKER["env"].close()
        runner = _PolicyRunner(policy, allow_pickle)
        config = runner.env_config(EnvConfig.from_kwargs(**json.loads(config_json)))
        _WORKER.update(key=key, env=CorridorParallelEnv(config), runner=runner)
    return run_episode(_WORKER["env"], _WORKER["runner"], seed)


def evaluate_policies(
    policies: list[str],
    config: EnvConfig,
    seeds: list[int],
    n_jobs: int = 1,
    progress: bool = True,
    isolate: bool = False,
    allow_pickle: bool = False,
) -> list[dict[str, Any]]:
    """Evaluate every policy on every seed; returns one summary per policy (input order).

    :param n_jobs: worker processes (1: run in this process unless ``isolate``)
    :param isolate: always run episodes in worker processes (e.g. from a training process
        that may hold libsumo itself)
    :param allow_pickle: load models with SB3's own loader, which runs code stored in
        the file (``algos.registry.load_model``); weights only otherwise
    """
    for policy in policies:
        check_policy(policy, allow_pickle)
    config_json = json.dumps(config.to_dict())
    tasks = [(p, s_i, s) for p in policies for s_i, s in enumerate(seeds)]
    episodes: dict[str, list[dict[str, Any] | None]] = {p: [None] * len(seeds) for p in policies}
    bar = progress_bar(total=len(tasks), desc="episodes", unit="ep", enabled=progress)
    try:
        if n_jobs <= 1 and not isolate:
            for p, i, s in tasks:
                episodes[p][i] = _worker_episode(p, config_json, s, allow_pickle)
                bar.update()
            if _WORKER["env"] is not None:
                _WORKER["env"].close()
                _WORKER.update(key=None, env=None, runner=None)
        else:
            _pool_episodes(tasks, episodes, n_jobs, config_json, allow_pickle, bar)
    finally:
        bar.close()
    return [
        summarize_policy(p, runner_config(p, config, allow_pickle=allow_pickle), episodes[p])
        for p in policies
    ]


POOL_RESTARTS = 3  # fresh pools one evaluation may start after its workers died


def _pool_episodes(tasks, episodes, n_jobs, config_json, allow_pickle, bar) -> None:
    """Run ``tasks`` (policy, index, seed) in a worker pool into ``episodes``. A worker
    that dies (a signal, a SUMO segfault) breaks the whole pool; its unfinished episodes
    are run again on a fresh one (an episode is a function of its seed: the same result),
    at most ``POOL_RESTARTS`` times, then a one-line ``WorkerFailure``."""
    pending, restarts = list(tasks), 0
    while pending:
        try:
            with worker_pool(n_jobs) as pool:
                futures = {
                    pool.submit(_worker_episode, p, config_json, s, allow_pickle): (p, i)
                    for p, i, s in pending
                }
                for fut in as_completed(futures):
                    p, i = futures[fut]
                    episodes[p][i] = fut.result()
                    bar.update()
            return
        except BrokenProcessPool:
            pending = [(p, i, s) for p, i, s in pending if episodes[p][i] is None]
            restarts += 1
            if restarts > POOL_RESTARTS:
                raise WorkerFailure(
                    f"evaluation workers died {restarts} times; {len(pending)} episodes "
                    "unfinished (nothing was written): run the command again"
                ) from None
            print(f"evaluation worker died; running its {len(pending)} unfinished episodes "
                  "on fresh workers", file=sys.stderr, flush=True)  # fmt: skip


def runner_config(policy: str, config: EnvConfig, allow_pickle: bool = False) -> EnvConfig:
    """The env config a policy actually runs on (baselines and models adapt it); a model
    is read, not loaded (``saved.SavedModel``)."""
    if is_baseline(policy):
        return get_baseline(policy).env_config(config)
    return SavedModel.read(policy, allow_pickle).env_config(config)


def summarize_policy(
    policy: str, config: EnvConfig, episodes: list[dict[str, Any]]
) -> dict[str, Any]:
    """The JSON-ready summary of one policy's episodes."""
    out: dict[str, Any] = {
        "policy": policy,
        "episodes": len(episodes),
        "scenario": config.to_dict(),
    }
    for key in METRIC_KEYS:
        out[key] = summarize(ep[key] for ep in episodes)
    # two EMVs: each one's and the slower's (over the episodes with two, in a mixture)
    if any("t_emv_2" in ep for ep in episodes):
        for key in ("t_emv_1", "t_emv_2", "t_emv_max"):
            out[key] = summarize(ep.get(key) for ep in episodes)
    out["traffic_efficiency"] = out["traffic_efficiency"]["mean"]
    out["collision_rate"] = float(np.mean([ep["collided"] for ep in episodes]))
    out["collision_cause"] = collision_rates(episodes)  # a CV's action / other
    out["unfinished"] = int(sum(not ep["emv_finished"] for ep in episodes))
    out["floor_t_emv"] = config.scenario.emv_floor_time
    out["per_episode"] = episodes
    return out
