"""``python -m sb3_corridor.experiments headroom``: where a fixed rule is wrong, and by how much.

For each scenario variant the rule does not model (``congested-incident``,
``congested-2emv``, ``congested-junction``) it runs
the non-learning policies and the **informed rule** (``informed``: the rule that knows the
variant) at 33 / 67 / 100 % CV on the same seeds, and states the **headroom** of every
cell: the informed rule minus the plain rule (``heuristic``), and the informed rule's
distance to the floor (``empty``), in points of the avoidable delay with paired 95 % CIs
(same episodes), overall, per incident lane and per EMV turn; at a junction also signal
pre-emption (``preempt``) over the rule. Writes ``reports/headroom.md`` + ``.json``;
the cells are cached with the benchmark's (``reports/cells``), so a killed run resumes and
``experiments benchmark`` reuses them.

A point of headroom is 1 % of the avoidable delay, (T_nocontrol - T_empty) / 100, of the
column; the CI is the paired t-interval of the per-episode T_EMV differences on that scale.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from sb3_corridor.cli_args import output_folder, seed, size_threads
from sb3_corridor.evaluation.stats import episode_seeds, paired_difference, summarize
from sb3_corridor.experiments.columns import (
    HEADROOM_SCENARIOS,
    base_rate_lines,
    column_table,
    evaluate_columns,
    headroom_policies,
)
from sb3_corridor.results.report import provenance, write_index

HEADROOM_COMMAND = "python -m sb3_corridor.experiments headroom"
SCENARIOS = tuple(HEADROOM_SCENARIOS)
METRIC_NAMES = {"t_emv_2": "the second EMV (T_EMV_2)", "t_emv_max": "the pair's slower EMV"}
TURN_NAMES = {-1: "EMV turns right", 0: "EMV goes straight on", 1: "EMV turns left"}
RATES = (0.33, 0.67, 1.0)
SMALL = 10.0  # [points] a scenario whose headroom is below this in every cell is "small"


def headroom_grid(
    scenarios: tuple[str, ...] = SCENARIOS,
) -> list[tuple[str, str, dict[str, Any], tuple[str, ...]]]:
    """(section, label, env options, policies) of every column of the report."""
    return [
        (name, f"{rate:.0%} CV", {"scenario": name, "cv_rate": rate}, headroom_policies(name))
        for name in scenarios
        for rate in RATES
    ]


def _points(diff: dict[str, Any], scale: float) -> dict[str, Any]:
    """A paired T_EMV difference [s] (a - b) as points of the avoidable delay saved by a
    (``None`` points for a NaN ``scale``: the column has no avoidable delay)."""
    if scale != scale:
        return {"points": None, "n": diff["n"], "ci95": None}
    ci = diff["ci95"]
    out = {"points": None if diff["mean"] is None else -diff["mean"] / scale, "n": diff["n"]}
    out["ci95"] = None if ci is None else sorted((-ci[0] / scale, -ci[1] / scale))
    return out


def headroom(col: dict[str, Any]) -> dict[str, Any]:
    """The headroom of one column: ``informed`` minus ``heuristic`` and ``empty`` minus
    ``informed``, in points (> 0: the first saves time), overall (``t_emv``), per incident
    lane (``by_lane``), per EMV turn (``by_turn``) and, with two EMVs, on the second EMV's
    time and the pair's maximum (``by_metric``), each on its own scale (its ``nocontrol``
    minus ``empty`` mean); with ``preempt`` in the column, pre-emption minus the plain rule
    (``preempt``, in the ``over_rule`` form)."""
    by = {r["policy"]: r for r in col["rows"]}
    names = ("heuristic", "informed", "empty", "nocontrol", *({"preempt"} & by.keys()))
    eps = {p: by[p]["per_episode"] for p in names}

    def both(subset=None, key: str = "t_emv", group: str = "incident_lane") -> dict[str, Any]:
        pick = {p: [e for e in v if subset is None or e.get(group) == subset]
                for p, v in eps.items()}  # fmt: skip
        mean = {p: summarize(e.get(key) for e in eps[p])["mean"] for p in ("nocontrol", "empty")}
        if None in mean.values() or mean["nocontrol"] - mean["empty"] <= 1e-9:
            scale = float("nan")  # no avoidable delay: no points (``_cell`` shows n/a)
        else:
            scale = (mean["nocontrol"] - mean["empty"]) / 100.0
        rule = paired_difference(pick["informed"], pick["heuristic"], key)
        floor = paired_difference(pick["empty"], pick["informed"], key)
        out = {"over_rule": _points(rule, scale), "to_floor": _points(floor, scale)}
        if "preempt" in pick:
            out["preempt"] = _points(paired_difference(pick["preempt"], pick["heuristic"], key),
                                     scale)  # fmt: skip
        return out

    def values(group: str) -> list:
        return sorted({e[group] for e in eps["informed"] if group in e})

    metrics = [k for k in ("t_emv_2", "t_emv_max") if eps["informed"] and k in eps["informed"][0]]
    return {"all": both(), "by_lane": {lane: both(lane) for lane in values("incident_lane")},
            "by_turn": {t: both(t, group="emv_turn") for t in values("emv_turn")},
            "by_metric": {k: both(key=k) for k in metrics}}  # fmt: skip


def _largest(room: dict[str, Any]) -> float:
    """The largest headroom over the rule among a column's rows (all, lanes, metrics)."""
    rows = [room["all"], *room["by_lane"].values(), *room["by_turn"].values(),
            *room["by_metric"].values()]  # fmt: skip
    return max((r["over_rule"]["points"] or 0.0) for r in rows)


def _cell(stat: dict[str, Any]) -> str:
    if stat["points"] is None:
        return "n/a"
    lo, hi = stat["ci95"] if stat["ci95"] else (stat["points"], stat["points"])
    mid, lo, hi = (round(v) for v in (stat["points"], lo, hi))  # round() gives ints: no "-0"
    return f"{mid:+d} [{lo:+d}, {hi:+d}] (n={stat['n']})"


def render(results: list[dict[str, Any]], prov: dict[str, Any], episodes: int, seed_: int) -> str:
    """The Markdown report."""
    lines = [
        "# Headroom: where a fixed rule is wrong",
        "",
        f"Generated by `{prov['command']}` ({episodes} episodes per cell, evaluation seed "
        f"{seed_}; every policy of a column on the same seeds), on {prov['machine']}, commit "
        f"{prov['commit']}{' (uncommitted changes)' if prov['dirty'] else ''}, {prov['date']}.",
        "",
        "*Headroom over the rule* = informed rule minus plain rule (`heuristic`), *to the "
        "floor* = `empty` minus informed rule: points of the avoidable delay "
        "(T_nocontrol - T_empty = 100), paired 95 % CI over the same episodes; > 0 means the "
        "first of the two is faster. Per incident lane (lane 0 is the rightmost) on the "
        "column's scale, so a lane whose episodes are slower than the column's mean can "
        "show more than 100 points to the floor. With two "
        "EMVs T_EMV is the pair's mean; the second EMV's and the slower one's rows are on "
        "their own scales.",
        "",
    ]
    section = None
    for col in results:
        if col["section"] != section:
            section = col["section"]
            lines += [f"## {section}", "", *small_note([c for c in results
                                                        if c["section"] == section])]  # fmt: skip
        lines += [f"### {col['label']}", "", *column_table(col), *base_rate_lines(col), "",
                  *headroom_table(col), ""]  # fmt: skip
    return "\n".join(lines)


def small_note(cols: list[dict[str, Any]]) -> list[str]:
    """The sentence a scenario's section opens with when its headroom over the rule is
    under ``SMALL`` points in every cell and row of ``cols`` (its columns); else nothing."""
    best = max(_largest(headroom(c)) for c in cols)
    if best >= SMALL:
        return []
    return [f"Headroom over the rule is under {SMALL:.0f} points in every cell and row "
            f"(largest {best:+.0f}).", ""]  # fmt: skip


def headroom_table(col: dict[str, Any]) -> list[str]:
    """One column's headroom rows (all episodes, per incident lane, per EMV turn, per
    EMV of a pair), in points with paired 95 % CIs."""
    room = headroom(col)
    signal = "preempt" in room["all"]
    lines = ["| episodes | headroom over the rule [points] | informed to the floor [points] |"
             + (" pre-emption over the rule [points] |" if signal else ""),
             "|---|---|---|" + ("---|" if signal else "")]  # fmt: skip
    named = [("all (T_EMV)", room["all"]),
             *((f"incident in lane {k}", v) for k, v in room["by_lane"].items()),
             *((TURN_NAMES[k], v) for k, v in room["by_turn"].items()),
             *((METRIC_NAMES[k], v) for k, v in room["by_metric"].items())]  # fmt: skip
    for name, cell in named:
        extra = f" {_cell(cell['preempt'])} |" if signal else ""
        lines.append(f"| {name} | {_cell(cell['over_rule'])} | {_cell(cell['to_floor'])} |"
                     + extra)  # fmt: skip
    return lines


def _slim(col: dict[str, Any]) -> dict[str, Any]:
    """A column for the JSON report: its headroom, and its rows without the episodes."""
    rows = [{k: v for k, v in r.items() if k != "per_episode"} for r in col["rows"]]
    return {**{k: v for k, v in col.items() if k != "rows"}, "headroom": headroom(col),
            "rows": rows}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog=HEADROOM_COMMAND, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (default 100)")
    p.add_argument("--seed", type=seed, default=1, help="root of the evaluation seed list")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--out", type=output_folder, default="reports",
                   help="report folder (default reports)")  # fmt: skip
    p.add_argument("--scenario", nargs="+", choices=SCENARIOS, default=list(SCENARIOS),
                   help="scenario variants (default all)")  # fmt: skip
    args = p.parse_args(argv)
    size_threads(p)
    if args.episodes < 2 or args.jobs < 1:
        p.error("--episodes must be >= 2 (a CI needs two) and --jobs >= 1")
    seeds = episode_seeds(args.seed, args.episodes)
    results = evaluate_columns(headroom_grid(tuple(args.scenario)), args.out, seeds, args.jobs)
    prov = {**provenance(argv), "command": f"{HEADROOM_COMMAND} {' '.join(argv)}".rstrip()}
    out = Path(args.out)
    (out / "headroom.md").write_text(render(results, prov, args.episodes, args.seed))
    report = {
        "name": "headroom",
        "title": "Headroom: where a fixed rule is wrong",
        "paper": "-",
        "episodes": args.episodes,
        "seed": args.seed,
        "columns": [_slim(c) for c in results],
        "meta": prov,
    }
    (out / "headroom.json").write_text(json.dumps(report, indent=1))
    write_index(out)
    print(f"wrote {out / 'headroom.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
