"""Evaluate table cells with a result cache, so an interrupted grid resumes where it stopped.

A cell is (policy, scenario, seed list). Its result (the evaluation runner's summary with
per-episode data) is written to ``<out>/cells/<sha1>.json`` as soon as it finishes; the
key covers the policy (a baseline name, or a model path with its size and mtime), the
source code the result depends on, the full env configuration and the seeds, so a
retrained model, changed code or a changed scenario is evaluated again and nothing else.

Several processes may share one cache folder (two grids, a grid and ``experiments
benchmark``): a cell being evaluated is claimed with a file lock (``filelock``, an
``flock`` the kernel drops when its holder dies, so a killed evaluation leaves nothing
stale), and a second process that needs it waits for the result instead of computing it
again; every writer's temporary file is its own.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.runner import METRIC_KEYS, evaluate_policies
from sb3_corridor.evaluation.stats import paired_difference, summarize
from sb3_corridor.pretrained import is_pretrained, model_file
from sb3_corridor.saved import model_spec
from sb3_corridor.sim.collisions import collision_rates

# the code a cell's result depends on: the simulation and env for every cell, plus the
# networks and algorithms for trained models
_ENV_CODE = ("sim", "envs", "baselines", "evaluation/runner.py", "evaluation/stats.py")
_MODEL_CODE = (*_ENV_CODE, "policies", "graph", "nn", "algos")
RULE = "heuristic"  # the row every trained row is paired against in the grid's reports


@functools.cache
def code_version(parts: tuple[str, ...]) -> str:
    """Hash of the package sources under ``parts`` (a code change re-evaluates cells)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha1()
    for part in parts:
        path = root / part
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(str(f.relative_to(root)).encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:12]


def _policy_id(policy: str) -> str:
    base, options = model_spec(policy)
    extra = json.dumps(options, sort_keys=True) if options else ""  # {corridor: K}
    if is_pretrained(base):  # a shipped file changes with the package: hash its bytes
        data = Path(model_file(base)).read_bytes()
        return f"{base}{extra}:{hashlib.sha1(data).hexdigest()}@{code_version(_MODEL_CODE)}"
    if not base.endswith(".zip"):
        return f"{policy}@{code_version(_ENV_CODE)}"
    st = os.stat(base)
    ident = f"{os.path.abspath(base)}{extra}:{st.st_size}:{st.st_mtime_ns}"
    return f"{ident}@{code_version(_MODEL_CODE)}"


def cell_key(policy: str, config: EnvConfig, seeds: list[int]) -> str:
    """Cache key of one cell."""
    blob = json.dumps([_policy_id(policy), config.to_dict(), seeds], sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()


class CellCache:
    """Cell results under ``root/cells`` (one JSON file per cell, written atomically;
    ``claim`` while evaluating one, so that processes sharing the folder do not both)."""

    def __init__(self, root: str | Path) -> None:
        self.dir = Path(root) / "cells"
        self.dir.mkdir(parents=True, exist_ok=True)

    def get(self, key: str) -> dict[str, Any] | None:
        path = self.dir / f"{key}.json"
        return json.loads(path.read_text()) if path.exists() else None

    def put(self, key: str, result: dict[str, Any]) -> None:
        tmp = self.dir / f".{key}.{os.getpid()}.tmp"  # one per writer: never a shared one
        tmp.write_text(json.dumps(result))
        os.replace(tmp, self.dir / f"{key}.json")

    @contextlib.contextmanager
    def claim(self, key: str) -> Iterator[None]:
        """Hold cell ``key`` for this process while it is evaluated; another process
        holding it is waited for, with one line on stderr (then ``get`` has its result)."""
        lock = FileLock(self.dir / f".{key}.lock")
        try:
            lock.acquire(timeout=0)
        except Timeout:
            print(f"cell {key[:10]}: another process is evaluating it; waiting for its result",
                  file=sys.stderr, flush=True)  # fmt: skip
            lock.acquire()
        try:
            yield
        finally:
            lock.release()


def evaluate_cell(
    cache: CellCache,
    policy: str,
    config: EnvConfig,
    seeds: list[int],
    jobs: int,
    allow_pickle: bool = False,
) -> tuple[dict[str, Any], bool]:
    """(result, was cached) of one policy on one scenario (``allow_pickle``: see
    ``evaluate_policies``)."""
    key = cell_key(policy, config, seeds)
    hit = cache.get(key)
    if hit is not None:
        return hit, True
    with cache.claim(key):
        hit = cache.get(key)  # written by the process this one waited for
        if hit is not None:
            return hit, True
        result = evaluate_policies(
            [policy], config, seeds, n_jobs=jobs, isolate=True, allow_pickle=allow_pickle
        )[0]
        cache.put(key, result)
    return result, False


# what a variant draws per episode, read from the episodes' records: the grid reports
# break T_EMV down by it (a policy that ties the rule overall may lose where it matters)
EPISODE_GROUPS = {"incident_lane": "closed lane", "emv_turn": "EMV turn"}


def by_group(episodes: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Mean T_EMV and count of ``episodes`` per value of each ``EPISODE_GROUPS`` key
    that every episode records (``{}`` on a scenario without such draws)."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for key in EPISODE_GROUPS:
        if not episodes or any(ep.get(key) is None for ep in episodes):
            continue
        groups: dict[str, list[float]] = {}
        for ep in episodes:
            groups.setdefault(str(ep[key]), []).append(float(ep["t_emv"]))
        out[key] = {v: {"mean": sum(t) / len(t), "n": len(t)} for v, t in sorted(groups.items())}
    return out


def pooled(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Summary of several runs of one method (seeds) on the same episodes, pooled."""
    episodes = [ep for r in results for ep in r["per_episode"]]
    out: dict[str, Any] = {key: summarize(ep[key] for ep in episodes) for key in METRIC_KEYS}
    out["traffic_efficiency"] = out["traffic_efficiency"]["mean"]
    out["collision_rate"] = sum(bool(ep["collided"]) for ep in episodes) / len(episodes)
    out["collision_cause"] = collision_rates(episodes)
    out["unfinished"] = sum(not ep["emv_finished"] for ep in episodes)
    out["episodes"] = len(episodes)
    out["runs"] = len(results)
    out["run_means"] = [r["t_emv"]["mean"] for r in results]
    out["by"] = by_group(episodes)
    # each run's own: seeds that learn opposite corridors pool to a mean that neither has
    out["by_run"] = [by_group(r["per_episode"]) for r in results] if len(results) > 1 else []
    out["per_run"] = [
        {
            "policy": r.get("policy"),
            "t_emv": r["t_emv"],
            "collision_rate": r.get("collision_rate"),
            "traffic_efficiency": r.get("traffic_efficiency"),
        }
        for r in results
    ]
    return out


def vs_reference(results: list[dict[str, Any]], reference: dict[str, Any]) -> dict[str, Any]:
    """T_EMV of several runs of one method minus ``reference``'s, episode by episode on the
    same seeds (``stats.paired_difference``): pooled over the runs (each run's episode
    paired with the reference's), with each run's own mean difference in ``run_means``.
    The pooled CI treats the runs' episodes as independent; ``run_means`` shows the
    seed-to-seed spread it leaves out."""
    ref = reference["per_episode"]
    out = paired_difference([ep for r in results for ep in r["per_episode"]], ref)
    out["run_means"] = [paired_difference(r["per_episode"], ref)["mean"] for r in results]
    return out
