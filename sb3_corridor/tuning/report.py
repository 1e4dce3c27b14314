"""``python -m sb3_corridor.tune ... --report MD``: a study as a Markdown + JSON report.

Everything in it comes from the study's storage and from our own evaluation:

* the study's trials: finished, pruned and failed, each one's validation score (the
  periodic evaluation's T_EMV + ``time_limit`` x collision rate on the same episodes for
  every trial) and wall clock;
* the best trial's parameters beside the preset's (the study's first trial is the preset
  itself, enqueued by ``tune``: its baseline under the same protocol);
* the parameters' importances (Optuna's PED-ANOVA evaluator, which needs no extra
  package) over the finished trials, with a picture;
* the held-out check: the best trial's model and the preset trial's model (each the one
  its periodic evaluation kept) on the benchmark's held-out episodes, which neither
  training nor model selection saw, at 33 / 67 / 100 % CV beside the rule, T_EMV paired
  episode by episode. The best trial is **adopted** only if it is faster than the preset
  pooled over the columns with the 95 % CI of the difference below 0, and slower with
  its CI above 0 in no column; ``--export`` is the user's step after that.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from sb3_corridor.evaluation.stats import delay_removed, paired_difference
from sb3_corridor.results.report import fmt_paired

HELDOUT_RATES = (0.33, 0.67, 1.0)
HELDOUT_BASELINES = ("empty", "nocontrol", "throttle", "heuristic")
PRESET_ATTR = "preset"  # user attribute of the enqueued baseline trial
# study user attribute: the settings line of the last command that ran trials (a report
# command's own -n, --eval-freq... need not be the trials')
SETTINGS_ATTR = "settings"


def trial_rows(study: optuna.Study) -> list[dict[str, Any]]:
    """Every trial as plain data: number, state, score, agent-steps and minutes reached."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        steps = max(t.intermediate_values, default=None)
        wall = None
        if t.datetime_start and t.datetime_complete:
            wall = (t.datetime_complete - t.datetime_start).total_seconds() / 60
        rows.append({
            "number": t.number,
            "state": t.state.name.lower(),
            "score": t.value,
            "steps": steps,
            "minutes": wall,
            "preset": bool(t.user_attrs.get(PRESET_ATTR)),
            "params": dict(t.params),
        })  # fmt: skip
    return rows


def importances(study: optuna.Study) -> dict[str, float] | str:
    """Parameter importances over the finished trials, or why there are none."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(done) < 3:
        return f"{len(done)} finished trial(s): too few for importances"
    try:
        evaluator = optuna.importance.PedAnovaImportanceEvaluator()
        return dict(optuna.importance.get_param_importances(study, evaluator=evaluator))
    except (ValueError, RuntimeError) as err:
        return f"importances could not be computed: {err}"


def verdict(diffs: dict[str, dict[str, Any]], pooled: dict[str, Any]) -> tuple[bool, str]:
    """Whether to adopt the best trial, from its paired T_EMV differences to the preset."""
    ci = pooled.get("ci95")
    if pooled.get("mean") is None or not ci:
        return False, "not adopted: no paired held-out episodes"
    worse = [c for c, d in diffs.items() if d.get("ci95") and d["ci95"][0] > 0]
    if ci[1] < 0 and not worse:
        return True, f"adopted: faster than the preset by {-pooled['mean']:.2f} s pooled"
    if worse:
        return False, f"not adopted: slower than the preset at {', '.join(worse)}"
    return False, "not adopted: not faster than the preset (the 95 % CI includes 0)"


def heldout(
    best: Path, preset: Path, env: dict[str, Any], episodes: int, seed: int, jobs: int,
    cache: Path,
) -> dict[str, Any]:  # fmt: skip
    """The held-out check: both models and the baselines on ``episodes`` episodes of the
    benchmark's seed list ``seed`` at each CV rate (cells cached under ``cache``)."""
    from sb3_corridor.evaluation.stats import episode_seeds
    from sb3_corridor.experiments.benchmark import evaluate_columns

    seeds = episode_seeds(seed, episodes)
    policies = (*HELDOUT_BASELINES, str(preset), str(best))
    grid = [("held-out", f"{r:.0%} CV", {**env, "cv_rate": r}, policies) for r in HELDOUT_RATES]
    columns = evaluate_columns(grid, cache, seeds, jobs)
    out: dict[str, Any] = {"episodes": episodes, "seed": seed, "env": env, "columns": {}}
    pairs_best, pairs_preset = [], []
    for col in columns:
        by = {r["policy"]: r for r in col["rows"]}
        t = {p: by[p]["t_emv"]["mean"] for p in by}
        removed = {
            name: delay_removed(t[p], t["nocontrol"], t["empty"])
            for name, p in (*((b, b) for b in HELDOUT_BASELINES), ("preset", str(preset)),
                            ("best", str(best)))
        }  # fmt: skip
        diff = paired_difference(by[str(best)]["per_episode"], by[str(preset)]["per_episode"])
        pair = (("preset", str(preset)), ("best", str(best)))
        out["columns"][col["label"]] = {
            "t_emv": {k: t[p] for k, p in pair},
            "removed": removed,
            "best_minus_preset": diff,
            "collisions": {k: by[p].get("collision_rate") for k, p in pair},
        }
        seed_of = {e["seed"]: e for e in by[str(preset)]["per_episode"]}
        for e in by[str(best)]["per_episode"]:
            if e["seed"] in seed_of:  # pooled over the columns: one pair per (column, seed)
                pairs_best.append({**e, "seed": (col["label"], e["seed"])})
                pairs_preset.append({**seed_of[e["seed"]], "seed": (col["label"], e["seed"])})
    out["pooled"] = paired_difference(pairs_best, pairs_preset)
    diffs = {label: c["best_minus_preset"] for label, c in out["columns"].items()}
    out["adopt"], out["verdict"] = verdict(diffs, out["pooled"])
    return out


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if abs(value) < 1e-2 else f"{value:.{digits}f}"
    return str(value)


def render(data: dict[str, Any]) -> str:
    """The report's Markdown from :func:`build`'s data."""
    meta, rows = data["meta"], data["trials"]
    states: dict[str, int] = {}
    for r in rows:
        states[r["state"]] = states.get(r["state"], 0) + 1
    lines = [
        f"# Tuning: study `{data['study']}`",
        "",
        f"Regenerate: `{meta['command']}`  ",
        f"Commit {meta['commit']}{' (uncommitted changes)' if meta['dirty'] else ''}, "
        f"{meta['date']}, {meta['machine']}.",
        "",
        f"Settings: {data['settings']}.",
        "",
        "Trials: " + ", ".join(f"{n} {s}" for s, n in sorted(states.items())) + ". The score is "
        "the periodic evaluation's T_EMV + time limit x collision rate on the same "
        "validation episodes for every trial (lower is better); a trial stops at its time "
        "budget or when the pruner stops it.",
        "",
    ]
    done = sorted((r for r in rows if r["score"] is not None), key=lambda r: r["score"])
    preset = next((r for r in rows if r["preset"]), None)
    best = done[0] if done else None
    if best is not None:
        names = list(best["params"])
        lines += ["## The best trial beside the preset", "",
                  "| parameter | preset (trial " + (str(preset["number"]) if preset else "-")
                  + f") | best (trial {best['number']}) |", "|---|---|---|"]  # fmt: skip
        for n in names:
            before = preset["params"].get(n) if preset else None
            lines.append(f"| {n} | {_fmt(before, 3)} | {_fmt(best['params'][n], 3)} |")
        score = _fmt(preset["score"]) if preset else "-"
        lines += [f"| **score** | {score} | {_fmt(best['score'])} |", ""]
    imp = data["importances"]
    complete = sum(r["state"] == "complete" for r in data["trials"])
    lines += [f"## Parameter importances (PED-ANOVA over the {complete} complete trials; "
              "pruned ones do not count)", ""]  # fmt: skip
    if isinstance(imp, str):
        lines += [imp + ".", ""]
    else:
        lines += ["| parameter | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in imp.items()]
        if data.get("figure"):
            lines += ["", f"![importances and history]({data['figure']})"]
        lines.append("")
    lines += ["## Held-out check", ""]
    check = data.get("heldout")
    if isinstance(check, str) or check is None:
        lines += [(check or "not run") + ".", ""]
    else:
        lines += [
            f"{check['episodes']} episodes per column (benchmark seed list {check['seed']}, "
            "used neither in training nor in model selection); delay removed in %, T_EMV "
            "of the best trial's model minus the preset trial's, paired [95 % CI]:",
            "",
            "| column | empty | nocontrol | throttle | rule | preset | best | best - preset [s] "
            "| collisions preset / best |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for label, c in check["columns"].items():
            rem = {k: "-" if v is None else f"{100 * v:.0f}" for k, v in c["removed"].items()}
            coll = " / ".join(_fmt(c["collisions"][k]) for k in ("preset", "best"))
            lines.append(
                f"| {label} | {rem['empty']} | {rem['nocontrol']} | {rem['throttle']} | "
                f"{rem['heuristic']} | {rem['preset']} | {rem['best']} | "
                f"{fmt_paired(c['best_minus_preset'])} | {coll} |"
            )
        lines += ["", f"Pooled: {fmt_paired(check['pooled'])} s. **{check['verdict']}.**", ""]
    lines += ["## Trials", "", "| trial | state | score | agent-steps | minutes |",
              "|---|---|---|---|---|"]  # fmt: skip
    for r in sorted(rows, key=lambda r: (r["score"] is None, r["score"] or 0.0)):
        tag = " (preset)" if r["preset"] else ""
        lines.append(
            f"| {r['number']}{tag} | {r['state']} | {_fmt(r['score'])} | "
            f"{_fmt(r['steps'])} | {_fmt(r['minutes'], 1)} |"
        )
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], imp: dict[str, float], path: Path) -> Path:
    """Score against trial number (the preset marked) and the importances, one picture."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    done = [r for r in rows if r["score"] is not None]
    left.plot([r["number"] for r in done], [r["score"] for r in done], "o", label="finished")
    best = []
    for r in sorted(done, key=lambda r: r["number"]):
        best.append(min(r["score"], best[-1] if best else math.inf))
    left.step([r["number"] for r in sorted(done, key=lambda r: r["number"])], best,
              where="post", label="best so far")  # fmt: skip
    for r in done:
        if r["preset"]:
            left.axhline(r["score"], color="grey", ls="--", label="preset (trial 0)")
    left.set(xlabel="trial", ylabel="validation score [s] (lower is better)", title="history")
    left.legend()
    names = list(imp)[::-1]
    right.barh(names, [imp[n] for n in names])
    right.set(xlabel="importance (PED-ANOVA)", title="parameters")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write(data: dict[str, Any], md: Path) -> tuple[Path, Path]:
    """Write the Markdown and the JSON (same stem) through temporary files."""
    md.parent.mkdir(parents=True, exist_ok=True)
    out = md.with_suffix(".json")
    for path, text in ((md, render(data)), (out, json.dumps(data, indent=1, default=str))):
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    from sb3_corridor.results.report import write_index

    write_index(md.parent)  # <folder>/README.md lists it with the other reports
    return md, out


def settings_line(settings: Any, args: Any, pruner_warmup: int = 0) -> str:
    """What the trials ran: budget, evaluation, sampler and pruner (stored in the study
    as ``SETTINGS_ATTR`` by the command that runs them)."""
    budget = (f"{settings.time_budget / 60:g} wall-clock minutes (at most "
              f"{settings.n_timesteps:.3g} agent-steps)" if settings.time_budget
              else f"{settings.n_timesteps:.3g} agent-steps")  # fmt: skip
    return (
        f"{settings.algo} on `{settings.scenario}` from preset `{settings.preset or 'default'}`"
        f"{' with ' + str(settings.env_kwargs) if settings.env_kwargs else ''}; {budget} per "
        f"trial, evaluated every {settings.eval_freq:.3g} agent-steps on "
        f"{settings.eval_episodes} validation episodes (seed root {settings.seed}); sampler "
        f"{args.sampler}, pruner {args.pruner}"
        + (f" (from {pruner_warmup:.3g} agent-steps on)" if args.pruner == "median" else "")
    )


def _check(study: optuna.Study, settings: Any, args: Any) -> dict[str, Any] | str:
    """The held-out check, or why it cannot run."""
    try:
        best = study.best_trial
    except ValueError:
        return "no finished trial"
    preset = next(
        (t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
         if t.user_attrs.get(PRESET_ATTR)), None,
    )  # fmt: skip
    if preset is None:
        return "no finished preset trial to compare with (the study has no baseline trial)"
    if preset.number == best.number:
        return f"the best trial is the preset itself (trial {best.number}): nothing to adopt"
    models = {n: Path(settings.study_dir) / f"trial_{n}" / "best_model.zip"
              for n in (best.number, preset.number)}  # fmt: skip
    missing = [str(p) for p in models.values() if not p.is_file()]
    if missing:
        return f"model(s) not on this machine: {', '.join(missing)}"
    env = {"scenario": settings.scenario, **settings.env_kwargs}
    out = heldout(models[best.number], models[preset.number], env, args.heldout_episodes,
                  args.heldout_seed, args.n_jobs, Path(settings.study_dir))  # fmt: skip
    out["trials"] = {"best": best.number, "preset": preset.number}
    return out


def build(study: optuna.Study, settings: Any, args: Any, argv: list[str], md: Path) -> dict:
    """The report's data: provenance, trials, importances (+ figure), held-out check."""
    from sb3_corridor.results.report import provenance

    meta = provenance(argv)
    meta["command"] = "python -m sb3_corridor.tune " + " ".join(argv)
    rows = trial_rows(study)
    imp = importances(study)
    data: dict[str, Any] = {
        "study": study.study_name,
        "title": f"Tuning: study {study.study_name}",  # the reports index's columns
        "paper": "-",
        "meta": meta,
        "settings": study.user_attrs.get(SETTINGS_ATTR) or settings_line(settings, args),
        "trials": rows,
        "importances": imp,
        "figure": None,
    }
    if not isinstance(imp, str):
        data["figure"] = figure(rows, imp, md.with_suffix(".png")).name
    data["heldout"] = _check(study, settings, args)
    return data
