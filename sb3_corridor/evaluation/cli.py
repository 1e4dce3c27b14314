"""``python -m sb3_corridor.evaluate``: evaluate policies and print the results table.

Examples::

    python -m sb3_corridor.evaluate                      # the baselines on congested
    python -m sb3_corridor.evaluate --policy heuristic --episodes 100 --cv-rate 0.67 \\
        --json heuristic.json
    python -m sb3_corridor.evaluate --policy logs/mappo/.../best_model.zip nocontrol empty
    python -m sb3_corridor.evaluate --scenario paper --vehicles 9-12 --cv-rate 0.67
    python -m sb3_corridor.evaluate --scenario congested-incident --env-kwargs incident_lane:2 \
        --policy RUN/best_model.zip "RUN/best_model.zip{corridor: 0}" informed --cv-rate 1.0

The scenario is ``congested`` (the benchmark) unless ``--scenario`` or a ``--config``
file names another; episodes are the held-out seed list of ``--seed`` (default 1, as every
figure of the reports; training's periodic evaluation validates on other seeds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from sb3_corridor.baselines import BASELINES, is_baseline
from sb3_corridor.baselines.registry import split_options
from sb3_corridor.cli_args import add_allow_pickle, output_file, seed, size_threads
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.options import load_preset, parse_env_kwargs
from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO, SCENARIOS
from sb3_corridor.evaluation.stats import delay_removed, paired_difference
from sb3_corridor.sim.backend import BACKENDS
from sb3_corridor.sim.collisions import (
    base_rate_note,
    format_collision_rate,
    summarize_collisions,
)
from sb3_corridor.sim.config import ConfigError

DEFAULT_POLICIES = ("nocontrol", "siren", "bluelight", "throttle", "heuristic", "empty")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.evaluate",
        description="Run policies on a fixed list of seeds and report T_EMV, T_corridor, "
        "collision rate and traffic efficiency (mean ± std, 95%% CI).",
    )
    p.add_argument(
        "--policy",
        nargs="+",
        default=list(DEFAULT_POLICIES),
        metavar="POLICY",
        help="baseline name(s) ("
        + "; ".join(f"{b.name}: {b.description}" for b in BASELINES.values())
        + "), saved model .zip path(s) and/or shipped models pretrained:<name> "
        "(pretrained:list lists them), a hierarchical one with its planner's corridor "
        "fixed to lane K as 'MODEL{corridor: K}' (the best constant side beside its own "
        f"choice); default: {' '.join(DEFAULT_POLICIES)}",
    )
    p.add_argument("--episodes", type=int, default=100, help="episodes per policy (default 100)")
    p.add_argument(
        "--vehicles",
        help="background vehicles per episode, N or LO-HI (default: the scenario's: its "
        "density on congested, 9-12 on paper)",
    )
    p.add_argument("--cv-rate", help="CV penetration rho in [0, 1], a value or LO-HI (default 1.0)")
    p.add_argument(
        "--seed",
        type=seed,
        default=1,
        help="root of the seed list (default 1: the held-out episodes of every report)",
    )
    p.add_argument("--road-length", type=float, help="segment length L [m] (default 200)")
    p.add_argument("--emv-speed", type=float, help="EMV target speed [m/s] (default 12)")
    p.add_argument("--lanes", type=int, help="number of lanes (default 2)")
    p.add_argument(
        "--max-vehicles",
        type=int,
        help="padded vehicle rows of the observation for baselines (default 32); a "
        "saved model always runs with the value it was trained with",
    )
    p.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        help=f"named scenario preset (default {DEFAULT_SCENARIO}, the benchmark, unless "
        "--config names one; see sb3_corridor.envs.scenarios); --env-kwargs and the flags "
        "override it",
    )
    p.add_argument(
        "--config",
        metavar="YAML",
        help="scenario preset: a YAML mapping of env options (see zoo_configs/); "
        "explicit flags override it",
    )
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="extra env options, rl-zoo style, e.g. bluelight_reactiondist:25 "
        "lateral_resolution:0.8 (values parsed as YAML)",
    )
    p.add_argument(
        "--n-jobs",
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (default: min(2, CPUs))",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        help="SUMO API (default auto: libsumo, traci for a second simulation in one process)",
    )
    p.add_argument("--json", type=output_file, metavar="FILE", help="write the summary as JSON")
    add_allow_pickle(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def config_from_args(args: argparse.Namespace) -> EnvConfig:
    """Validated env config from CLI arguments (raises ``ConfigError``)."""
    kwargs: dict[str, Any] = {"scenario": DEFAULT_SCENARIO}
    kwargs.update(load_preset(args.config) if args.config else {})  # may name its scenario
    if args.scenario:
        kwargs["scenario"] = args.scenario
    kwargs.update(parse_env_kwargs(args.env_kwargs))
    if args.backend is not None:
        if kwargs.get("backend", args.backend) != args.backend:
            raise ConfigError(
                f"backend: --backend {args.backend} and the env option backend: "
                f"{kwargs['backend']} disagree; give one"
            )
        kwargs["backend"] = args.backend
    for name in ("vehicles", "cv_rate", "road_length", "emv_speed", "lanes", "max_vehicles"):
        value = getattr(args, name)
        if value is not None:
            kwargs[name] = value
    return EnvConfig.from_kwargs(**kwargs)


def _fmt(stat: dict[str, Any] | None) -> str:
    if not stat or stat.get("mean") is None:
        return "n/a"
    if stat["std"] is None:
        return f"{stat['mean']:.2f}"
    lo, hi = stat["ci95"]
    return f"{stat['mean']:6.2f} ± {stat['std']:5.2f} [{lo:6.2f}, {hi:6.2f}]"


def removed_delay_share(results: list[dict[str, Any]]) -> dict[str, float]:
    """(T_nocontrol - T) / (T_nocontrol - T_floor) per policy, when both references ran."""
    by = {r["policy"]: r for r in results}
    if "nocontrol" not in by or "empty" not in by:
        return {}
    t_nc, t_floor = by["nocontrol"]["t_emv"]["mean"], by["empty"]["t_emv"]["mean"]
    shares = {p: delay_removed(r["t_emv"]["mean"], t_nc, t_floor) for p, r in by.items()}
    return {p: v for p, v in shares.items() if v is not None}


def format_table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the summaries (mean ± std [95% CI])."""
    share = removed_delay_share(results)
    labels = policy_labels([r["policy"] for r in results])
    header = (
        "| policy | T_EMV [s] | T_corridor [s] | collisions | traffic eff. | "
        "delay removed | unfinished |"
    )
    lines = [header, "|" + "---|" * 7]
    for r in results:
        eff = "n/a" if r["traffic_efficiency"] is None else f"{r['traffic_efficiency']:.3f}"
        rem = f"{100 * share[r['policy']]:.0f} %" if r["policy"] in share else "n/a"
        lines.append(
            f"| {labels[r['policy']]} | {_fmt(r['t_emv'])} | {_fmt(r['t_corridor'])} | "
            f"{format_collision_rate(r)} | {eff} | {rem} | {r['unfinished']} |"
        )
    if note := base_rate_note(results):
        lines += ["", note]
    if all("t_emv_2" in r for r in results):  # two EMVs: T_EMV above is the pair's mean
        lines += ["", "| policy | first EMV [s] | second EMV [s] | slower of the two [s] |",
                  "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {labels[r['policy']]} | {_fmt(r['t_emv_1'])} | {_fmt(r['t_emv_2'])} | "
                  f"{_fmt(r['t_emv_max'])} |" for r in results]  # fmt: skip
    return "\n".join(lines)


def format_collisions(results: list[dict[str, Any]]) -> str:
    """One line per policy with collisions: who hit whom (``sim.collisions.pattern``)."""
    labels = policy_labels([r["policy"] for r in results])
    lines = []
    for r in results:
        counts = summarize_collisions(r.get("per_episode", []))
        if counts:
            parts = ", ".join(f"{name} {n}" for name, n in counts.items())
            lines.append(f"- {labels[r['policy']]}: {parts}")
    return "\n".join(lines)


def format_corridor(results: list[dict[str, Any]]) -> str:
    """Per policy whose episodes record the committed corridor lane (a hierarchical model
    with ``corridor_commit``): the share of episodes on each lane, per case where the
    episodes have one (the closed lane, the EMV's turn); ``""`` when none does."""
    labels = policy_labels([r["policy"] for r in results])
    lines = []
    for r in results:
        eps = [e for e in r.get("per_episode", []) if "corridor" in e]
        if not eps:
            continue
        case = next((k for k in ("incident_lane", "emv_turn") if k in eps[0]), None)
        groups = sorted({e.get(case) for e in eps}) if case else [None]
        for g in groups:
            lanes = [e["corridor"] for e in eps if case is None or e.get(case) == g]
            counts = sorted(Counter(lanes).items())
            shares = ", ".join(f"lane {k} {100 * n / len(lanes):.0f} %" for k, n in counts)
            where = f" ({case} {g})" if case else ""
            lines.append(f"- {labels[r['policy']]}{where}: {shares} of {len(lanes)} episodes")
    return "\n".join(lines)


# not compared against: the floor, and no control (the delay-removed share is that)
UNPAIRED = ("empty", "nocontrol")


def format_paired(results: list[dict[str, Any]]) -> str:
    """Each learned policy against each baseline on the same episodes (``""`` when there
    is no such pair): the paired T_EMV difference, mean [95 % CI], and in how many
    episodes the learned policy was faster / slower; the number of pairs when episodes
    that either left unfinished had to be dropped."""
    models = [r for r in results if not is_baseline(r["policy"])]
    refs = [
        r
        for r in results
        if is_baseline(r["policy"]) and split_options(r["policy"])[0] not in UNPAIRED
    ]
    if not models or not refs:
        return ""
    labels = policy_labels([r["policy"] for r in results])
    lines = [
        "| policy | " + " | ".join(f"vs {labels[r['policy']]}" for r in refs) + " |",
        "|" + "---|" * (len(refs) + 1),
    ]
    for m in models:
        cells = []
        for r in refs:
            d = paired_difference(m["per_episode"], r["per_episode"])
            if d["ci95"] is None:
                cells.append("n/a")
                continue
            lo, hi = d["ci95"]
            # fewer pairs than episodes: one side left the EMV unfinished there, say so
            n = "" if d["n"] == len(m["per_episode"]) else f", {d['n']} pairs"
            counts = f"({d['lower']} / {d['higher']}{n})"
            cells.append(f"{d['mean']:+.2f} [{lo:+.2f}, {hi:+.2f}] {counts}")
        lines.append(f"| {labels[m['policy']]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def policy_labels(policies: list[str]) -> dict[str, str]:
    """Short table labels: a baseline's name, a model's ``<algo>/<run>/<file>``.

    A model path keeps more leading folders where two models would otherwise share a
    label (``a/maac/quick_1/final_model.zip`` vs ``b/maac/quick_1/final_model.zip``).
    """
    parts = {p: Path(p).parts for p in policies}
    labels: dict[str, str] = {}
    for p, ps in parts.items():
        keep = min(3, len(ps))
        while keep < len(ps) and any(q != p and parts[q][-keep:] == ps[-keep:] for q in parts):
            keep += 1
        labels[p] = "/".join(ps[-keep:])
    return labels


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    from sb3_corridor.evaluation.runner import check_policy, evaluate_policies, runner_config
    from sb3_corridor.evaluation.stats import episode_seeds

    parser = build_parser()
    args = parser.parse_args(argv)
    size_threads(parser)
    if args.episodes < 1:
        parser.error(f"--episodes must be an int >= 1, got {args.episodes}")
    if args.n_jobs < 1:
        parser.error(f"--n-jobs must be an int >= 1, got {args.n_jobs}")
    if "pretrained:list" in args.policy:
        from sb3_corridor.pretrained import format_list

        print(format_list())
        return 0
    try:
        config = config_from_args(args)
        for policy in args.policy:
            check_policy(policy, args.allow_pickle)
            # a model that does not fit the scenario fails here, in one line, not in a worker
            runner_config(policy, config, allow_pickle=args.allow_pickle)
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    seeds = episode_seeds(args.seed, args.episodes)
    from sb3_corridor.envs.vec import WorkerFailure

    try:
        results = evaluate_policies(
            args.policy,
            config,
            seeds,
            n_jobs=args.n_jobs,
            progress=not args.no_progress,
            allow_pickle=args.allow_pickle,
        )
    except WorkerFailure as err:
        parser.exit(1, f"{parser.prog}: {err}\n")
    scen = config.scenario
    print(
        f"\n{args.episodes} episodes per policy, seed {args.seed}: "
        f"{scen.vehicles[0]}-{scen.vehicles[1]} vehicles, CV rate "
        f"{scen.cv_rate[0]:g}-{scen.cv_rate[1]:g}, {scen.lanes} lanes, "
        f"L = {scen.road_length:g} m, EMV {scen.emv_speed:g} m/s "
        f"(floor {scen.emv_floor_time:.2f} s)\n"
    )
    print(format_table(results))
    print(
        "\nmean ± std [95% CI]; delay removed = (T_nocontrol - T) / (T_nocontrol - T_empty); "
        "unfinished = episodes truncated before the EMV left the segment"
    )
    collisions = format_collisions(results)
    if collisions:
        print(
            "\nCollisions, first contact of each pair (collider -> victim; the episodes' "
            "records in --json have each one's lanes, lateral offsets and SUMO's "
            "lane-change reasons):\n" + collisions
        )
    corridor = format_corridor(results)
    if corridor:
        print("\nThe corridor lane the platoon committed to, per episode:\n" + corridor)
    paired = format_paired(results)
    if paired:
        print(
            "\nPaired on the same episodes: T_EMV(policy) - T_EMV(baseline) [s], mean "
            "[95% CI] (episodes faster / slower than the baseline)\n"
        )
        print(paired)
    if args.json:
        payload = results[0] if len(results) == 1 else results
        with open(args.json, "w") as fh:
            json.dump(payload, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
