"""``python -m sb3_corridor.experiments benchmark``: the baselines on ``congested`` and ``paper``.

Writes ``reports/benchmark.md`` + ``.json``: every non-learning policy (``empty``,
``nocontrol``, ``siren``, ``bluelight``, ``throttle``, ``heuristic``, and on the sublane
scenarios ``yield-always``) at 0 / 33 / 67 / 100 % CV on the three congestion levels,
3 lanes, ``hv_compliance`` 0 / 0.5 / 1, ``v2x_loss`` 0 / 0.2 / 0.5, the variants where a
fixed rule is wrong (with ``informed`` and their headroom) and the ``paper`` scenario.
Cells are cached like the paper's tables (``experiments.grid``), so a killed run
resumes. Delay removed = (T_nocontrol - T) / (T_nocontrol - T_empty) on the same seeds.

``--models M [M ...]`` adds learned rows (saved ``.zip`` files or ``pretrained:<name>``)
to every ``congested`` column, on the same seeds as the baselines; the ``paper`` columns
take theirs from ``reports/penetration.json``. ``--grids J [J ...]`` adds the learned rows
of grid reports (``experiments grid``: the models trained on a variant, or on the
mixture) to the columns of their scenario, when they ran on the same episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from sb3_corridor.baselines import is_baseline
from sb3_corridor.cli_args import add_allow_pickle, output_folder, seed
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.evaluation.runner import check_policy, evaluate_policies, runner_config
from sb3_corridor.evaluation.stats import delay_removed, episode_seeds, paired_difference
from sb3_corridor.experiments.grid import RULE, CellCache, cell_key
from sb3_corridor.experiments.report import fmt_paired, provenance, write_index
from sb3_corridor.progress import progress_bar

BENCHMARK_COMMAND = "python -m sb3_corridor.experiments benchmark"
# `yield-always` (every CV at the rule's rescue-lane edge from the first step) is the
# constant a learned policy is compared with: on `congested` it matches the rule
POLICIES = ("empty", "nocontrol", "siren", "bluelight", "throttle", "heuristic", "yield-always")
# `paper` has no sublane model, so no lateral rescue lane to hold
PAPER_POLICIES = tuple(p for p in POLICIES if p != "yield-always")
# a 0 % CV column has no CV: every policy that only commands CVs is `siren` there, episode
# for episode, so those columns run the policies that do not command CVs
NO_CV_POLICIES = ("empty", "nocontrol", "siren", "bluelight")
RATES = (0.0, 0.33, 0.67, 1.0)
LEVELS = ("congested-light", "congested", "congested-heavy")
# the policies of experiments.headroom's columns (kept here: headroom imports this module)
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


def _grid(
    models: tuple[str, ...] = (),
) -> list[tuple[str, str, dict[str, Any], tuple[str, ...]]]:
    """(section, column label, env options, policies) of every evaluated column;
    ``models`` join every ``congested`` column."""
    cols = []
    for level in LEVELS:
        for rate in RATES:
            env = {"scenario": level, "cv_rate": rate}
            policies = (*POLICIES, *models) if rate > 0 else NO_CV_POLICIES
            cols.append((level, f"{rate:.0%} CV", env, policies))
    for rate in RATES[1:]:
        env = {"scenario": "congested", "lanes": 3, "cv_rate": rate}
        cols.append(("congested, 3 lanes", f"{rate:.0%} CV", env, (*POLICIES, *models)))
    for name, what in HEADROOM_SCENARIOS.items():  # the cells of experiments headroom
        for rate in RATES[1:]:
            env = {"scenario": name, "cv_rate": rate}
            cols.append((f"{name} ({what}; headroom: reports/headroom.md)", f"{rate:.0%} CV",
                         env, (*headroom_policies(name), *models)))  # fmt: skip
    for comp in (0.0, 0.5, 1.0):
        env = {"scenario": "congested", "cv_rate": 0.67, "hv_compliance": comp}
        rows = ("empty", "nocontrol", "siren", "heuristic", "yield-always", *models)
        cols.append(("congested, 67 % CV: siren compliance", f"hv_compliance {comp:g}", env,
                     rows))  # fmt: skip
    for loss in (0.0, 0.2, 0.5):
        env = {"scenario": "congested", "cv_rate": 0.67, "v2x_loss": loss}
        cols.append(("congested, 67 % CV: V2X loss", f"v2x_loss {loss:g}", env,
                     ("empty", "nocontrol", "heuristic", "yield-always", *models)))  # fmt: skip
    for rate in RATES[1:]:
        env = {"scenario": "paper", "vehicles": "9-12", "cv_rate": rate}
        cols.append(("paper (9-12 vehicles)", f"{rate:.0%} CV", env, PAPER_POLICIES))
    return cols


def _fmt(stat: dict[str, Any]) -> str:
    lo, hi = stat["ci95"] if stat.get("ci95") else (stat["mean"], stat["mean"])
    return f"{stat['mean']:.2f} [{lo:.2f}, {hi:.2f}]"


def render(results: list[dict[str, Any]], args: argparse.Namespace, prov: dict[str, Any]) -> str:
    """The Markdown report (``prov``: ``experiments.report.provenance``)."""
    argv = prov["argv"]
    lines = [
        "# Benchmark: "
        + ("learned and " if getattr(args, "models", ()) else "")
        + "non-learning policies"
        " on `congested` and `paper`",
        "",
        f"Generated by `{BENCHMARK_COMMAND} {' '.join(argv)}`".rstrip()
        + f" ({args.episodes} episodes per cell, evaluation seed {args.seed}; every policy of"
        " a column runs on the same seeds). T_EMV in s, mean [95 % CI]; *removed* = share of"
        " the avoidable delay removed, (T_nocontrol - T) / (T_nocontrol - T_empty);"
        " *bg delay* = background vehicles' delay against free flow [veh·s] per second of"
        " episode; collisions = share of episodes with one. A 0 % CV column has no CVs:"
        " every policy that commands only CVs (`throttle`, `heuristic`, the learned ones) is"
        " `siren` there, so it is not run again.",
        "",
        "Produced on {machine}, commit {commit}{dirty}, {date}.".format(
            **{**prov, "dirty": " (uncommitted changes)" if prov["dirty"] else ""}
        ),
        "",
    ]
    models = tuple(getattr(args, "models", ()))
    lines += [*summary(results, models), ""]
    lines += [*learned_vs_rule(results, models), ""]
    try:  # read again now: a grid report rewritten while the benchmark ran is the one shown
        lines += ablation_section(getattr(args, "ablation", None))
    except (OSError, ValueError, KeyError, TypeError, IndexError) as err:
        lines += [f"(The ablation report {args.ablation} could not be read: {err}.)", ""]
    from sb3_corridor.experiments.headroom import headroom_table, small_note

    section = None
    for col in results:
        room = col["env"]["scenario"] in HEADROOM_SCENARIOS
        if col["section"] != section:
            section = col["section"]
            lines += [f"## {section}", ""]
            if room:
                lines += small_note([c for c in results if c["section"] == section])
        by = {r["policy"]: r for r in col["rows"]}
        t_nc, t_fl = by["nocontrol"]["t_emv"]["mean"], by["empty"]["t_emv"]["mean"]
        extra = _learned_paper_rows(col, args, t_nc, t_fl)
        for path in getattr(args, "grids", None) or ():  # read again now, like the ablation
            try:
                grid = _read_grid(path)
            except (OSError, ValueError, KeyError, TypeError) as err:
                extra.append(f"\n(The grid report {path} could not be read: {err}.)")
                continue
            extra += report_rows(col, path, grid, grid["scenario"], args, t_nc, t_fl)
        # the other reports' rows join the column's table; their notes follow it
        notes = [line for line in extra if line.startswith("\n")]
        rows = [line for line in extra if not line.startswith("\n")]
        lines += [f"### {col['label']}", "", *column_table(col), *rows, *notes]
        if room:
            lines += ["", *headroom_table(col)]
        lines += [""]
    return "\n".join(lines)


def _read_grid(path: str | Path) -> dict[str, Any]:
    """A grid's report (``experiments grid``'s JSON), checked for what ``report_rows``
    reads; ``ValueError`` / ``KeyError`` / ``OSError`` if it is not one."""
    table = json.loads(Path(path).read_text())
    if not isinstance(table, dict) or not isinstance(table.get("rows"), dict):
        raise ValueError("not a grid report (no rows)")
    for field in ("scenario", "columns", "episodes", "seed"):
        if field not in table:
            raise ValueError(f"not a grid report (no {field!r})")
    return table


def ablation_section(path: str | Path | None) -> list[str]:
    """A grid's report (``experiments grid``'s ``<reports>/<name>-<scenario>.json``) as a
    section of the benchmark, its headings one level down, the command that made it kept."""
    if path is None:
        return []
    from sb3_corridor.experiments.grid_report import render as render_grid

    table = json.loads(Path(path).read_text())
    text = render_grid(table).splitlines()
    title = f"## Ablations: {text[0].lstrip('# ')} (from `{path}`)"
    return [title, *("#" + line if line.startswith("## ") else line for line in text[1:]), ""]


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
            f"| {r['policy']} | {_fmt(r['t_emv'])} | {rem} | {r['t_corridor']['mean']:.2f} "
            f"| {100 * r['collision_rate']:.0f} % | {rate:.2f} | {r['unfinished']} |"
        )
        if rule:
            vs = "" if r is rule else fmt_paired(paired_difference(eps, rule["per_episode"]))
            line += f" {vs} |"
        lines.append(line)
    return lines


def learned_vs_rule(results: list[dict[str, Any]], models: tuple[str, ...]) -> list[str]:
    """The robustness table: in every column with learned rows, each model's share of the
    avoidable delay removed and its T_EMV minus the rule's, paired on the same episodes."""

    def has(col: dict[str, Any]) -> set[str]:
        return {r["policy"] for r in col["rows"]}

    cols = [c for c in results if RULE in has(c) and has(c) & set(models)]
    if not models or not cols:
        return []
    names = [f"M{i + 1}" for i in range(len(models))]
    lines = [
        "## Learned rows against the rule (`heuristic`), column by column",
        "",
        "Each cell: share of the avoidable delay removed; T_EMV minus the rule's in s, paired "
        "on the same episodes [95 % CI] (below 0: faster than the rule). "
        + "; ".join(f"{n} = `{m}`" for n, m in zip(names, models, strict=True))
        + ".",
        "",
        "| column | rule | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for col in cols:
        by = {r["policy"]: r for r in col["rows"]}
        removed = _removed(col)
        cells = [f"{removed[RULE]:.0f} %" if RULE in removed else "n/a"]
        for model in models:
            if model not in by:  # trained on another variant: not run here
                cells.append("-")
                continue
            share = f"{removed[model]:.0f} %" if model in removed else "n/a"
            diff = paired_difference(by[model]["per_episode"], by[RULE]["per_episode"])
            cells.append(f"{share}; {fmt_paired(diff)}")
        lines.append(f"| {col['section'].split(' (')[0]}, {col['label']} | " + " | ".join(cells)
                     + " |")  # fmt: skip
    return lines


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


SUMMARY_SECTIONS = ("congested", "paper (9-12 vehicles)")
SUMMARY_LABELS = ("33% CV", "67% CV", "100% CV")


def _removed(col: dict[str, Any]) -> dict[str, float]:
    """Share of the avoidable delay (%) each policy of a column removed."""
    by = {r["policy"]: r["t_emv"]["mean"] for r in col["rows"]}
    shares = {p: delay_removed(t, by["nocontrol"], by["empty"]) for p, t in by.items()}
    return {p: 100 * v for p, v in shares.items() if v is not None}


def summary(results: list[dict[str, Any]], models: tuple[str, ...] = ()) -> list[str]:
    """The headline table: delay removed per policy on ``congested`` and on ``paper`` at
    33 / 67 / 100 % CV (the detailed columns follow it in the report)."""
    cols = [
        (sec, lab, _removed(c))
        for sec in SUMMARY_SECTIONS
        for lab in SUMMARY_LABELS
        for c in results
        if c["section"] == sec and c["label"] == lab
    ]
    if not cols:
        return []
    head = " | ".join(f"{sec.split(' ')[0]} {lab.split('%')[0]} %" for sec, lab, _ in cols)
    lines = [
        "## Summary: share of the avoidable delay removed",
        "",
        f"| policy | {head} |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for policy in (*POLICIES, *models):
        if policy in ("empty", "nocontrol"):
            continue
        cells = [f"{r[policy]:.0f} %" if policy in r else "n/a" for _, _, r in cols]
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    return lines


def _collisions(cell: dict[str, Any]) -> float:
    """A table cell's collision share (reports written before ``collision_rate`` kept
    ``collision_pct``)."""
    if "collision_rate" in cell:
        return cell["collision_rate"]
    return cell.get("collision_pct", 0.0) / 100


def _learned_paper_rows(
    col: dict[str, Any], args: argparse.Namespace, t_nc: float, t_fl: float
) -> list[str]:
    """The learned rows of ``reports/penetration.json`` beside a ``paper`` column, when that
    report ran on the same episodes (same seed root, episodes and vehicles): the
    ``throttle`` sentinel next to every learned row."""
    path = Path(args.out) / "penetration.json"
    if not path.exists():
        return []
    return report_rows(col, path, json.loads(path.read_text()), "paper", args, t_nc, t_fl)


def report_rows(
    col: dict[str, Any],
    path: str | Path,
    report: dict[str, Any],
    scenario: str,
    args: argparse.Namespace,
    t_nc: float,
    t_fl: float,
) -> list[str]:
    """The learned rows of another report (``reports/penetration.json``, a grid's
    ``<reports>/grids/<name>-<scenario>.json``) for the column of ``scenario`` at the same
    CV rate, when that report ran on the same episodes (episodes and seed root), as rows of
    the column's table: delay removed against this column's ``nocontrol`` and ``empty``
    (each run's own in brackets) and the report's own T_EMV minus the rule's, paired on its
    episodes. A note says so when the report measured another ``nocontrol`` or rule on
    these seeds (other code): its rows are then not on the same footing."""
    from sb3_corridor.experiments.methods import row_label

    env = col["env"]
    if env.get("scenario") != scenario:
        return []
    key = {c["env"].get("cv_rate"): c["key"] for c in report["columns"]}.get(env["cv_rate"])
    same = report.get("episodes") == args.episodes and report.get("seed") == args.seed
    if key is None or not same:
        return []
    by = {r["policy"]: r["t_emv"]["mean"] for r in col.get("rows", [])}
    by.setdefault("nocontrol", t_nc)
    where = f"`{path}`" + (f", commit {report['meta']['commit']}" if "meta" in report else "")
    labels = report.get("labels", {})
    out = []
    for name, row in report["rows"].items():
        if is_baseline(name) or key not in row:
            continue
        cell = row[key]
        share = delay_removed(cell["t_emv"]["mean"], t_nc, t_fl)
        rem = "n/a" if share is None else f"{100 * share:.0f} %"
        if len(cell.get("run_delay_removed") or ()) > 1:
            rem += " (" + ", ".join(f"{100 * v:.0f}" for v in cell["run_delay_removed"]) + ")"
        runs = f"{cell.get('runs', 1)} x {report.get('budgets', {}).get(name, 0):.2g}"
        line = (
            f"| {labels.get(name, row_label(name))} ({runs} agent-steps; {where}) | "
            f"{_fmt(cell['t_emv'])} | {rem} | {cell['t_corridor']['mean']:.2f} | "
            f"{100 * _collisions(cell):.0f} % | n/a | {cell['unfinished']} |"
        )
        if RULE in by:
            line += f" {fmt_paired(cell.get('vs_rule'))} |"
        out.append(line)
    if not out:
        return []
    for base in ("nocontrol", RULE):
        theirs = report["rows"].get(base, {}).get(key, {}).get("t_emv", {}).get("mean")
        if theirs is not None and base in by and abs(theirs - by[base]) > 1e-6:
            out.append(
                f"\n({where} measured `{base}` at {theirs:.2f} s on these seeds, this report "
                f"{by[base]:.2f} s: its rows are not on the same footing.)"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m sb3_corridor.experiments benchmark",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (default 100)")
    p.add_argument("--seed", type=seed, default=1, help="root of the evaluation seed list")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument(
        "--out", type=output_folder, default="reports", help="report folder (default reports)"
    )
    p.add_argument(
        "--models",
        nargs="+",
        default=[],
        metavar="MODEL",
        help="learned rows on every congested column: saved .zip files or pretrained:<name>",
    )
    p.add_argument(
        "--ablation",
        metavar="JSON",
        help="a grid's report to include as the ablation section (e.g. the ablation spec's "
        "reports/grids/ablation-congested.json)",
    )
    p.add_argument(
        "--grids",
        nargs="+",
        default=[],
        metavar="JSON",
        help="grid reports whose learned rows join the columns of their scenario, when they "
        "ran on the same episodes (e.g. reports/grids/mixture-congested-incident.json: the "
        "models trained on a variant or on the mixture beside both rules)",
    )
    add_allow_pickle(p)
    p.add_argument(
        "--cached-only",
        action="store_true",
        help="evaluate nothing: report only the columns whose cells are all cached",
    )
    args = p.parse_args(argv)
    if args.episodes < 1 or args.jobs < 1:
        p.error("--episodes and --jobs must be >= 1")
    args.models = list(dict.fromkeys(m for m in args.models if m not in POLICIES))
    if args.ablation is not None:
        try:
            ablation_section(args.ablation)
        except (OSError, ValueError, KeyError, TypeError, IndexError) as err:
            p.error(f"--ablation: cannot read a grid report from {args.ablation}: {err}")
    for path in args.grids:
        try:
            _read_grid(path)
        except (OSError, ValueError, KeyError, TypeError) as err:
            p.error(f"--grids: cannot read a grid report from {path}: {err}")
    try:  # every model before the first cell: a bad one fails in one line, not an hour in
        for model in args.models:
            check_policy(model, args.allow_pickle)
    except ValueError as err:
        p.error(str(err))
    seeds = episode_seeds(args.seed, args.episodes)
    results = evaluate_columns(_grid(tuple(args.models)), args.out, seeds, args.jobs,
                               args.allow_pickle, args.cached_only)  # fmt: skip
    out = Path(args.out)
    # taken before anything is written: the report's own files must not count as changes;
    # --cached-only renders the same cells, so the command shown is the one that makes them
    shown = [a for a in argv if a != "--cached-only"]
    prov = {**provenance(shown), "command": f"{BENCHMARK_COMMAND} {' '.join(shown)}".rstrip()}
    (out / "benchmark.md").write_text(render(results, args, {**prov, "argv": shown}))
    slim = [{**c, "rows": [{k: v for k, v in r.items() if k != "per_episode"} for r in c["rows"]]}
            for c in results]  # fmt: skip
    report = {
        "name": "benchmark",
        "title": "Benchmark: non-learning policies on congested and paper",
        "paper": "-",
        "episodes": args.episodes,
        "seed": args.seed,
        "columns": slim,
        "meta": prov,
    }
    (out / "benchmark.json").write_text(json.dumps(report, indent=1))
    write_index(out)
    print(f"wrote {out / 'benchmark.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
