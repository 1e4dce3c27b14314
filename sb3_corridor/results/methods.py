"""Which method a trained run is, read from its ``config.yml``; discovery under a folder.

A *method* is a row of the paper's tables: a baseline (no training) or a family of runs
that differ only in their seed. Runs are recognised by what ``python -m sb3_corridor.train``
wrote into ``config.yml`` (algorithm, policy, curriculum, GAE lambda, reward weights), so
a models folder can hold any mix of runs; several seeds of one method are pooled.

Runs of one method trained with different budgets (``n_timesteps``) are never pooled: the
largest budget keeps the method's key (and its paper claims), each smaller one is a row of
its own, keyed ``<method>@<budget>`` (e.g. ``gnn-mappo@4e+05``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_corridor.envs.reward import RewardWeights
from sb3_corridor.run_config import read_run_config


@dataclass(frozen=True)
class Method:
    """A table row.

    :param key: identifier used in reports and ``paper_claims.yml``
    :param label: row label
    :param baseline: name of a non-learning baseline (``None``: trained runs)
    """

    key: str
    label: str
    baseline: str | None = None


METHODS: dict[str, Method] = {
    m.key: m
    for m in (
        Method("empty", "physical floor (EMV alone)", "empty"),
        Method("nocontrol", "No Control", "nocontrol"),
        Method("bluelight", "SUMO bluelight", "bluelight"),
        Method("throttle", "full throttle (sentinel)", "throttle"),
        Method("heuristic", "rule heuristic", "heuristic"),
        Method("maac", "MAAC"),
        Method("qmix", "QMIX"),
        Method("gnn-flat", "GNN-Flat (w/o hierarchy)"),
        Method("gnn-mappo", "GNN-MAPPO (ours)"),
        Method("no-edge", "w/o edge features"),
        Method("gcn", "w/o attention (GCN)"),
        Method("mlp", "w/o graph (MLP)"),
        Method("no-curriculum", "w/o curriculum"),
        Method("no-gae", "w/o GAE (lambda = 0)"),
        Method("trpo", "PPO -> TRPO"),
        Method("no-smoothness", "w/o smoothness term"),
        Method("no-efficiency", "w/o efficiency term"),
        Method("high-safety", "higher safety weight"),
    )
}
_POLICY_METHOD = {"flat-gat": "gnn-flat", "gcn": "gcn", "no-edge": "no-edge", "mlp": "mlp"}


def method_of(config: dict[str, Any]) -> str | None:
    """The method key of a run's ``config.yml`` contents (``None``: not a table row)."""
    algo, policy = config.get("algo"), config.get("policy")
    if algo in ("maac", "qmix"):
        return algo
    variations = []
    if algo == "trpo":
        variations.append("trpo")
    if policy in _POLICY_METHOD:
        variations.append(_POLICY_METHOD[policy])
    curriculum = config.get("curriculum")
    if isinstance(curriculum, dict) and "uniform" in curriculum:
        variations.append("no-curriculum")
    if float((config.get("algo_kwargs") or {}).get("gae_lambda", 0.95)) == 0.0:
        variations.append("no-gae")
    weights = (config.get("env_kwargs") or {}).get("reward_weights")
    if weights is not None:
        w, default = RewardWeights.from_any(weights), RewardWeights()
        if w.smoothness == 0 and default.smoothness:
            variations.append("no-smoothness")
        if w.traffic_efficiency == 0 and default.traffic_efficiency:
            variations.append("no-efficiency")
        if w.collision > default.collision:
            variations.append("high-safety")
    if len(variations) > 1:
        return None  # a combination of ablations is no row of the paper's tables
    return variations[0] if variations else "gnn-mappo"


def base_key(key: str) -> str:
    """The method of a row key (``gnn-mappo@4e+05`` -> ``gnn-mappo``)."""
    return key.split("@", 1)[0]


def row_label(key: str) -> str:
    """A row's label: the method's, with the budget when the key names one."""
    base = base_key(key)
    label = METHODS[base].label if base in METHODS else base
    if key != base:
        label += f", {key.split('@', 1)[1]} steps"
    return label


def format_budget(n_timesteps: float) -> str:
    """A budget as it appears in row keys and reports (``400000`` -> ``4e+05``)."""
    return f"{float(n_timesteps):.2g}"


def run_budget(model: str | Path) -> float:
    """The training budget (agent-steps, ``n_timesteps``) of the run a model belongs to."""
    return float(read_run_config(Path(model).parent).get("n_timesteps", 0.0))


def rows_of(method: str, found: dict[str, list[Path]]) -> list[str]:
    """The row keys of ``found`` that belong to ``method``, largest budget first."""
    keys = [k for k in found if base_key(k) == method]
    return sorted(keys, key=lambda k: -run_budget(found[k][0]))


def discover(models_dir: str | Path, scenario: str = "paper") -> dict[str, list[Path]]:
    """``{row key: [best_model.zip of each run]}`` for every finished run under a folder
    that was trained on ``scenario`` (a run without a ``scenario`` is a paper run).

    Optuna trial runs (under a ``tune/`` folder) are skipped. A run counts when it
    finished (its folder has ``config.yml``, ``best_model.zip`` and ``final_model.zip``);
    runs of the same method and budget (different seeds) are listed in a stable order.
    A method with runs of several budgets gives one row per budget (module docstring).
    """
    root = Path(models_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"models: {root} is not a folder")
    by_method: dict[str, dict[float, list[Path]]] = {}
    for cfg in sorted(root.rglob("config.yml")):
        if "tune" in cfg.relative_to(root).parts[:-1]:
            continue  # Optuna trials (python -m sb3_corridor.tune): sampled, not a method
        model = cfg.parent / "best_model.zip"
        if not (model.exists() and (cfg.parent / "final_model.zip").exists()):
            continue
        data = read_run_config(cfg)
        if data.get("scenario", "paper") != scenario:
            continue  # trained on another scenario: not a row of these tables
        key = method_of(data)
        if key is None:
            warnings.warn(
                f"{cfg.parent}: combines several ablations; not a table row", stacklevel=2
            )
            continue
        budget = float(data.get("n_timesteps", 0.0))
        by_method.setdefault(key, {}).setdefault(budget, []).append(model)
    found: dict[str, list[Path]] = {}
    for key, budgets in by_method.items():
        for i, budget in enumerate(sorted(budgets, reverse=True)):
            found[key if i == 0 else f"{key}@{format_budget(budget)}"] = budgets[budget]
    return found
