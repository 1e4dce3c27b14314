"""``python -m sb3_corridor.plot``: figures from saved runs, reports and one recorded episode.

Examples::

    python -m sb3_corridor.plot curves --models logs/compare          # learning curves
    python -m sb3_corridor.plot quality --models logs/congested       # time to quality
    python -m sb3_corridor.plot sweeps --reports reports              # T_EMV vs CV %, density
    python -m sb3_corridor.plot episode --policy logs/.../best_model.zip --cv-rate 0.67
    python -m sb3_corridor.plot all --models logs/compare --reports reports \\
        --policy logs/compare/mappo/quick_1/best_model.zip

``episode`` plays one evaluation episode (no training) and draws its time-space diagram,
(with ``--compare POLICY`` also ``lateral.png``: the same episode under a second policy,
every vehicle's lateral position over time under both, e.g. a learned rescue lane beside
the rule's)
top views of the road as the EMV passes (``road.png``: lateral positions to scale, where a
rescue lane shows), the strategy timeline and the planner's attention (hierarchical GAT
models) and a bird's-eye GIF; the recorded episode is kept as ``episode.npz`` next to the figures.
PNG / GIF files go to ``--out`` (default ``plots``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sb3_corridor.cli_args import add_allow_pickle, output_folder, seed, size_threads
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import NODE_FEATURES
from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO, SCENARIOS
from sb3_corridor.sim.config import ConfigError

KINDS = ("curves", "quality", "sweeps", "episode", "all")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.plot",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--models", default="logs", help="folder of training runs (curves)")
    p.add_argument("--reports", default="reports", help="experiment reports (sweeps)")
    p.add_argument(
        "--baselines", nargs="+", default=["throttle", "heuristic"],
        help="quality: baselines drawn as lines, evaluated on each run's evaluation cell "
        "(default throttle heuristic; nocontrol is always run: it is the 0 %% line)",
    )  # fmt: skip
    p.add_argument("--policy", help="baseline name, model zip or pretrained:<name> (episode)")
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        choices=tuple(SCENARIOS),
        help=f"episode: named scenario preset (default {DEFAULT_SCENARIO}; paper, ...)",
    )
    p.add_argument(
        "--vehicles", help="episode: background vehicles (default: the scenario's; 9-12 on paper)"
    )
    p.add_argument(
        "--compare",
        metavar="POLICY",
        help="episode: the same episode under this policy too (e.g. heuristic), and "
        "lateral.png: every vehicle's lateral position over time under both, side by side",
    )
    p.add_argument("--cv-rate", default="0.67", help="episode: CV penetration")
    p.add_argument("--seed", type=seed, default=1, help="episode seed (default 1)")
    p.add_argument(
        "--out", type=output_folder, default="plots", help="output folder (default plots)"
    )
    add_allow_pickle(p)
    return p


def plot_curves(models: str, out: Path) -> list[Path]:
    """``learning_curves.png`` (the compared algorithms, Tables I-III and TRPO) and
    ``learning_curves_ablation.png`` (Table IV's variants, next to the full method)."""
    from sb3_corridor.experiments.tables import ABLATION_ROWS, MAIN_ROWS
    from sb3_corridor.plots.figures import learning_curves
    from sb3_corridor.results.methods import base_key, discover, row_label, rows_of
    from sb3_corridor.results.training_logs import learning_curve

    found = {
        k: paths
        for k, paths in discover(models).items()
        if all((p.parent / "evaluations.json").exists() for p in paths)
    }
    if not found:
        raise ConfigError(f"curves: no run with evaluations.json under {models}")
    floor = EnvConfig().scenario.emv_floor_time
    compared = (*MAIN_ROWS, "trpo")
    groups = (
        ("learning_curves.png", "Learning curves: compared algorithms", compared),
        ("learning_curves_ablation.png", "Learning curves: ablations", ABLATION_ROWS),
    )
    made = []
    for name, title, methods in groups:
        keys = [k for m in methods for k in rows_of(m, found)]
        if name.endswith("ablation.png") and not any(base_key(k) not in compared for k in keys):
            continue  # no ablation run: the first figure already shows everything
        curves = {row_label(k): [learning_curve(p.parent) for p in found[k]] for k in keys}
        if curves:
            made.append(learning_curves(curves, out / name, floor=floor, title=title))
    return made


def plot_quality(models: str, out: Path, baselines: list[str]) -> list[Path]:
    """``quality.png`` (delay removed against wall clock and agent-steps, per run, with the
    baselines of each run's evaluation cell) and ``quality.md`` (time to 90 % of the rule)."""
    from sb3_corridor.experiments.quality import format_quality, quality
    from sb3_corridor.plots.figures import quality_curves

    result = quality(models, tuple(baselines))
    out.mkdir(parents=True, exist_ok=True)
    table = out / "quality.md"
    command = (f"python -m sb3_corridor.plot quality --models {models} "
               f"--baselines {' '.join(baselines)} --out {out}")  # fmt: skip
    table.write_text(f"Generated by `{command}`.\n\n{format_quality(result)}\n")
    print(format_quality(result))
    return [quality_curves(result["runs"], out / "quality.png"), table]


def plot_sweeps(reports: str, out: Path) -> list[Path]:
    from sb3_corridor.plots.figures import sweep

    made = []
    for name, xlabel in (("penetration", "CV penetration"), ("scalability", "traffic density")):
        path = Path(reports) / f"{name}.json"
        if path.exists():
            made.append(sweep(json.loads(path.read_text()), out / f"t_emv_vs_{name}.png", xlabel))
    if not made:
        raise ConfigError(f"sweeps: no penetration.json / scalability.json in {reports}")
    return made


def planner_attention(
    policy_name: str, obs: np.ndarray, allow_pickle: bool = False
) -> tuple[np.ndarray, list[str]]:
    """First planner layer's attention (mean over heads) on one step's global graph
    (``policy_name``: a model path or ``pretrained:<name>``)."""
    import torch

    from sb3_corridor.policies import CorridorPolicy
    from sb3_corridor.saved import SavedModel

    policy = SavedModel.read(policy_name, allow_pickle).load().policy
    if not isinstance(policy, CorridorPolicy) or policy.encoder_kind != "gat":
        raise ValueError("attention: needs a GAT policy (hier-gat, flat-gat, no-edge)")
    active = obs[obs[:, 0] > 0.5]  # an inactive slot's observation is all zeros
    if not len(active):
        raise ValueError("attention: no CV is active at this step")
    with torch.no_grad():
        g, _, _ = policy._global_graphs(torch.as_tensor(active[:1]))
        layer = policy.planner.encoder.layers[0]
        _, alpha = layer.forward_dense(g.x, g.union, g.edge_attr, g.mask, return_attention=True)
    n = int(g.mask[0].sum())
    is_cv = g.x[0, :n, 5].numpy() > 0.5
    labels = ["EMV"] + [f"{'CV' if c else 'HV'} {j}" for j, c in enumerate(is_cv[1:], 1)]
    assert g.x.shape[-1] == NODE_FEATURES
    return alpha[0, :n, :n].mean(-1).numpy(), labels


def plot_episode(args: argparse.Namespace, out: Path) -> list[Path]:
    from sb3_corridor.plots import figures
    from sb3_corridor.plots.recording import record_episode, save_episode
    from sb3_corridor.pretrained import is_pretrained

    if not args.policy:
        raise ConfigError("episode: --policy (a baseline name or a model zip) is required")
    options = {"scenario": args.scenario, "cv_rate": args.cv_rate}
    if args.vehicles is not None or args.scenario == "paper":
        options["vehicles"] = args.vehicles or "9-12"
    config = EnvConfig.from_kwargs(**options)
    traj = record_episode(args.policy, config, args.seed, args.allow_pickle)
    save_episode(traj, out / "episode.npz")
    name = _name(args.policy)
    title = f"{name}: T_EMV {float(traj['metric_t_emv']):.1f} s (seed {args.seed})"
    made = [
        figures.time_space(traj, out / "time_space.png", title),
        figures.road_snapshots(traj, out / "road.png", title),
    ]
    if (traj["strategy"] >= 0).any():
        made.append(figures.strategy_timeline(traj, out / "strategies.png"))
    if args.policy.endswith(".zip") or is_pretrained(args.policy):
        try:
            # the first decision step (every step of the episode start is one)
            alpha, labels = planner_attention(args.policy, traj["obs"][0], args.allow_pickle)
            made.append(figures.attention_map(alpha, labels, out / "attention.png"))
        except ValueError as err:
            print(f"skipping the attention map: {err}")
    made.append(figures.birds_eye_gif(traj, out / "episode.gif"))
    if args.compare:
        other = record_episode(args.compare, config, args.seed, args.allow_pickle)
        first, second = panel_names(args.policy, args.compare)
        made.append(figures.lateral_compare({first: traj, second: other},
                                            out / "lateral.png", args.seed))  # fmt: skip
    return made


def _name(policy: str) -> str:
    """A policy's label: a model file's stem, else the name as given."""
    return Path(policy).stem if policy.endswith(".zip") else policy


def panel_names(policy: str, compare: str) -> tuple[str, str]:
    """The two panels' labels of ``--compare``: the policies' names, with their folders when
    the names are equal (two runs' ``best_model.zip``), which would otherwise be one panel."""
    first, second = _name(policy), _name(compare)
    if first != second:
        return first, second
    return f"{Path(policy).parent.name}/{first}", f"{Path(compare).parent.name}/{second}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    size_threads(parser)
    out = Path(args.out)
    try:
        made = []
        if args.kind in ("curves", "all"):
            made += plot_curves(args.models, out)
        if args.kind == "quality":
            made += plot_quality(args.models, out, args.baselines)
        if args.kind in ("sweeps", "all"):
            made += plot_sweeps(args.reports, out)
        if args.kind in ("episode", "all"):
            made += plot_episode(args, out)
    except (ConfigError, FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    for path in made:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
