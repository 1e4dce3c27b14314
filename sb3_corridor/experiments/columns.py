"""The benchmark's columns: evaluating (section, label, env options, policies) columns
through the cell cache, and one column's Markdown table.

Shared by ``experiments.benchmark`` (every column) and ``experiments.headroom`` (the
variants where a fixed rule is wrong), which imports nothing else of the benchmark.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_corridor.baselines import is_baseline
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.runner import evaluate_policies, runner_config
from sb3_corridor.evaluation.stats import delay_removed, paired_difference
from sb3_corridor.progress import progress_bar
from sb3_corridor.results.cells import RULE, CellCache, cell_key
from sb3_corridor.results.report import fmt_paired
from sb3_corridor.sim.collisions import base_rate_note, format_collision_rate

# the policies of experiments.headroom's columns (also in the benchmark's)
HEADROOM_POLICIES = ("empty", "nocontrol", "bluelight", "throttle", "yield-always", "heuristic",
                     "informed")  # fmt: skip
HEADROOM_SCENARIOS = {
    "congested-incident": "3 lanes, one closed by an incident",
    "congested-2emv": "a second EMV 5-25 s behind the first",
    "congested-junction": "3 lanes to a signalised junction, the EMV straight on or turning",
}
# policies only some headroom scenarios have (signal pre-emption needs a junction)
HEADROOM_EXTRA = {"congested-junction": ("preempt",)}


def headroom_policies(scenario: str) -> tuple[str, ...]:
    """The policies of a headroom scenario's columns."""
    return (*HEADROOM_POLICIES, *HEADROOM_EXTRA.get(scenario, ()))


def fmt_ci(stat: dict[str, Any]) -> str:
    """A statistic as ``mean [lo, hi]`` (its 95 % CI; the mean twice without one)."""
    lo, hi = stat["ci95"] if stat.get("ci95") else (stat["mean"], stat["mean"])
    return f"{stat['mean']:.2f} [{lo:.2f}, {hi:.2f}]"


def column_table(col: dict[str, Any]) -> list[str]:
    """The Markdown table of one evaluated column: a row per policy, with the share of
    the avoidable delay it removed against the column's ``nocontrol`` and ``empty``."""
    by = {r["policy"]: r for r in col["rows"]}
    rule = by.get(RULE)
    lines = [
        "| policy | T_EMV [s] | removed | T_corridor [s] | collisions | bg delay / s "
        "| unfinished |" + (" vs rule [s] |" if rule else ""),
        "|---|---|---|---|---|---|---|" + ("---|" if rule else ""),
    ]
    t_nc, t_fl = by["nocontrol"]["t_emv"]["mean"], by["empty"]["t_emv"]["mean"]
    for r in col["rows"]:
        share = delay_removed(r["t_emv"]["mean"], t_nc, t_fl)
        rem = "n/a" if share is None else f"{100 * share:.0f} %"
        eps = r["per_episode"]
        rate = sum(e["background_delay"] / max(e["episode_time"], 1e-9) for e in eps)
        rate /= len(eps)
        line = (
            f"| {r['policy']} | {fmt_ci(r['t_emv'])} | {rem} | {r['t_corridor']['mean']:.2f} "
            f"| {format_collision_rate(r, 0)} | {rate:.2f} | {r['unfinished']} |"
        )
        if rule:
            vs = "" if r is rule else fmt_paired(paired_difference(eps, rule["per_episode"]))
            line += f" {vs} |"
        lines.append(line)
    return lines


def base_rate_lines(col: dict[str, Any]) -> list[str]:
    """The line under a column's table (after any rows other reports add to it) that
    names the simulator's base collision rate (``sim.collisions.base_rate_note``)."""
    note = base_rate_note(col["rows"])
    return ["", note] if note else []


def runs_on(policy: str, config: EnvConfig, allow_pickle: bool = False) -> bool:
    """Whether ``policy`` can run on ``config``: every baseline of a column does; a model
    trained on one variant (its observation field) runs only there, so the columns of the
    other scenarios leave it out."""
    if is_baseline(policy):
        return True
    try:
        runner_config(policy, config, allow_pickle=allow_pickle)
    except ValueError:
        return False
    return True


def evaluate_columns(
    grid: list[tuple[str, str, dict[str, Any], tuple[str, ...]]],
    out: str | Path,
    seeds: list[int],
    jobs: int,
    allow_pickle: bool = False,
    cached_only: bool = False,
) -> list[dict[str, Any]]:
    """Evaluate the (section, label, env options, policies) columns of ``grid`` on
    ``seeds``, each cell from the cache under ``out`` when it holds it (a killed run
    resumes); ``cached_only`` skips the columns with a missing cell. One worker pool per
    column."""
    cache = CellCache(out)
    results = []
    bar = progress_bar(total=sum(len(c[3]) for c in grid), desc="cells", unit="cell", mininterval=5)
    for section, label, env, policies in grid:
        config = EnvConfig.from_kwargs(**env)
        policies = tuple(p for p in policies if runs_on(p, config, allow_pickle))
        keys = {pol: cell_key(pol, config, seeds) for pol in policies}
        found = {pol: cache.get(key) for pol, key in keys.items()}
        missing = [pol for pol, hit in found.items() if hit is None]
        if missing and cached_only:
            continue
        if missing:
            fresh = evaluate_policies(missing, config, seeds, n_jobs=jobs, isolate=True,
                                      progress=False, allow_pickle=allow_pickle)  # fmt: skip
            for pol, result in zip(missing, fresh, strict=True):
                cache.put(keys[pol], result)
                found[pol] = result
        bar.update(len(policies))
        results.append({"section": section, "label": label, "env": env,
                        "rows": [found[pol] for pol in policies]})  # fmt: skip
    bar.close()
    return results
