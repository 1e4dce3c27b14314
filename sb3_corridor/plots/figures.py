"""The figures. Each takes data already on disk (curves, reports, a recorded episode)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation, patches
from scipy import stats

from sb3_corridor.envs.actions import STRATEGIES

EMV, CV, HV = "tab:red", "tab:green", "tab:gray"
INCIDENT = "tab:orange"  # an incident's stopped vehicles
SIGNAL_COLORS = ("tab:red", "gold", "tab:green")  # the junction's red / yellow / green
TURNS = {-1: "turns right", 0: "goes straight on", 1: "turns left"}


def _color(traj: dict[str, np.ndarray], j: int) -> str:
    """The colour of vehicle row ``j``: EMV, CV, HV or an incident's stopped vehicle."""
    is_emv = traj.get("is_emv")
    if j == 0 or (is_emv is not None and j < len(is_emv) and is_emv[j]):
        return EMV
    obstacle = traj.get("obstacle")
    if obstacle is not None and j < len(obstacle) and obstacle[j]:
        return INCIDENT
    return CV if traj["is_cv"][j] else HV


def _legend(traj: dict[str, np.ndarray]) -> list:
    """Legend handles of the vehicle kinds (the incident only when there is one)."""
    kinds = [(EMV, "EMV"), (CV, "CV"), (HV, "HV")]
    if traj.get("obstacle") is not None and np.asarray(traj["obstacle"]).any():
        kinds.append((INCIDENT, "incident (stopped)"))
    return [patches.Patch(color=c, label=n) for c, n in kinds]


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def learning_curves(
    curves: dict[str, list[dict[str, list[float]]]],
    path: str | Path,
    floor: float | None = None,
    title: str = "Learning curves",
) -> Path:
    """Evaluation T_EMV vs training episodes: mean across runs (seeds), each run thin, and
    a 95 % t-band from 3 runs on. Curves are drawn in the order given."""
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.set_prop_cycle(color=plt.get_cmap("tab10" if len(curves) <= 10 else "tab20").colors)
    for label, runs in curves.items():
        n = min(len(r["t_emv"]) for r in runs)
        if n == 0:
            continue
        x = np.mean([r["episodes"][:n] for r in runs], axis=0)
        y = np.array([r["t_emv"][:n] for r in runs])
        mean = y.mean(0)
        k = len(runs)
        (line,) = ax.plot(x, mean, marker="o", lw=2, label=f"{label} ({k} run{'s' * (k > 1)})")
        for run_y in y if k > 1 else ():  # every seed, thin
            ax.plot(x, run_y, color=line.get_color(), lw=0.8, alpha=0.5)
        if k > 2:  # a t-interval from 2 runs (t = 12.7) says nothing; the seeds are shown
            half = stats.t.ppf(0.975, k - 1) * y.std(0, ddof=1) / np.sqrt(k)
            ax.fill_between(x, mean - half, mean + half, color=line.get_color(), alpha=0.2)
    if floor is not None:
        ax.axhline(floor, color="k", ls=":", label="physical floor")
    xs = [x for r in curves.values() for run in r for x in run["episodes"] if x > 0]
    if xs and max(xs) > 20 * min(xs):  # budgets more than 20x apart: keep the small ones readable
        ax.set_xscale("log")
    ax.set(xlabel="training episodes", ylabel="evaluation T_EMV [s]", title=title)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def time_space(traj: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """x vs t, one panel per lane; EMV red, CVs green, HVs grey."""
    lanes = int(traj["lanes"])
    fig, axes = plt.subplots(lanes, 1, figsize=(8, 2.6 * lanes), sharex=True, squeeze=False)
    t, x, lane, present = traj["t"], traj["x"], traj["lane"], traj["present"]
    order = [*range(1, x.shape[1]), 0]  # EMV drawn last, on top
    for k in range(lanes):
        ax = axes[lanes - 1 - k, 0]  # leftmost lane on top
        for j in order:
            on = present[:, j] & (lane[:, j] == k)
            if not on.any():
                continue
            xs = np.where(on, x[:, j], np.nan)
            color = _color(traj, j)
            ax.plot(t, xs, color=color, lw=2.5 if color == EMV else 1.0)
        ax.set_ylim(0, float(traj["road_length"]) + (5 if "signal" in traj else 0))
        ax.set_ylabel(f"lane {k}\nx [m]")
        if "signal" in traj:  # the stop line, coloured by the signal of the EMV's movement
            colors = [SIGNAL_COLORS[int(c)] for c in traj["signal"]]
            ax.scatter(t, np.full(len(t), float(traj["road_length"])), c=colors, s=6, marker="s")
    axes[-1, 0].set_xlabel("t [s]")
    handles = _legend(traj)
    axes[0, 0].legend(handles=handles, loc="upper left", fontsize=8)
    axes[0, 0].set_title(title or "Time-space diagram")
    return _save(fig, path)


def strategy_timeline(traj: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """The strategy each CV holds over time (hierarchical policies); blank when inactive."""
    strategy = traj["strategy"].astype(float)
    k = len(traj["cv_rows"])
    if k == 0 or (strategy[:, :k] < 0).all():
        raise ValueError("strategy timeline: the episode has no hierarchical plan to show")
    rows = traj["cv_rows"]
    shown = np.where(traj["present"][:, rows], strategy[:, :k], np.nan).T
    fig, ax = plt.subplots(figsize=(8, 0.35 * k + 1.5))
    cmap = plt.get_cmap("viridis", len(STRATEGIES))
    im = ax.imshow(
        shown, aspect="auto", cmap=cmap, vmin=-0.5, vmax=len(STRATEGIES) - 0.5,
        extent=(traj["t"][0], traj["t"][-1], k - 0.5, -0.5), interpolation="nearest",
    )  # fmt: skip
    bar = fig.colorbar(im, ax=ax, ticks=range(len(STRATEGIES)))
    bar.ax.set_yticklabels(STRATEGIES)
    ax.set(xlabel="t [s]", ylabel="CV slot", title=title or "Strategy timeline per CV")
    return _save(fig, path)


def attention_map(alpha: np.ndarray, labels: list[str], path: str | Path, title: str = "") -> Path:
    """Heat map of attention weights alpha[i, j] (row i attends to column j)."""
    n = len(labels)
    fig, ax = plt.subplots(figsize=(0.32 * n + 2.5, 0.32 * n + 2))
    im = ax.imshow(alpha[:n, :n], cmap="magma", vmin=0.0)
    ax.set_xticks(range(n), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    fig.colorbar(im, ax=ax, label="attention (mean over heads)")
    ax.set(xlabel="neighbour j", ylabel="vehicle i", title=title or "Planner attention")
    return _save(fig, path)


def sweep(table: dict[str, Any], path: str | Path, xlabel: str) -> Path:
    """T_EMV per column of a report (penetration / scalability) with 95 % CIs, floor and
    bluelight as dashed references; series are shifted sideways a little so that their
    error bars do not hide each other."""
    from sb3_corridor.results.methods import row_label

    cols = table["columns"]
    xs = np.arange(len(cols), dtype=float)
    fig, ax = plt.subplots(figsize=(9, 4))
    refs = {"empty": ("physical floor", "k"), "bluelight": ("SUMO bluelight", "tab:gray")}
    series = [k for k in table["rows"] if k not in refs]
    for key, (label, color) in refs.items():
        if key in table["rows"]:
            means = [table["rows"][key][c["key"]]["t_emv"]["mean"] for c in cols]
            ax.plot(xs, means, label=label, color=color, ls="--")
    colors = plt.get_cmap("tab10" if len(series) <= 10 else "tab20").colors
    for i, key in enumerate(series):
        row = table["rows"][key]
        means = [row[c["key"]]["t_emv"]["mean"] for c in cols]
        ci = [row[c["key"]]["t_emv"]["ci95"] or [m, m] for c, m in zip(cols, means, strict=True)]
        err = np.abs(np.array(ci).T - np.array(means))
        shift = 0.04 * (i - (len(series) - 1) / 2)
        ax.errorbar(xs + shift, means, yerr=err, marker="o", capsize=3, color=colors[i],
                    label=row_label(key))  # fmt: skip
    ax.set_xticks(xs, [c["label"] for c in cols])
    ax.set(xlabel=xlabel, ylabel="T_EMV [s]", title=table["title"])
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def road_snapshots(
    traj: dict[str, np.ndarray], path: str | Path, title: str = "", panels: int = 4
) -> Path:
    """Top views of the road at the moments the EMV's front passes evenly spaced points of
    the segment: every vehicle drawn to scale at its lateral position, so a rescue lane
    (or a cleared lane) opening ahead of the EMV and the EMV passing through it are seen."""
    length, lanes = float(traj["road_length"]), int(traj["lanes"])
    width = float(traj["lane_width"])
    sizes = traj.get("length"), traj.get("width")
    n = traj["x"].shape[1]
    lengths = sizes[0] if sizes[0] is not None else np.full(n, 4.5)
    widths = sizes[1] if sizes[1] is not None else np.full(n, 1.8)
    emv_x = np.where(traj["present"][:, 0], traj["x"][:, 0], -np.inf)
    marks = np.linspace(0.0, length, panels + 2)[1:-1]
    frames = [int(np.argmax(emv_x >= m)) if (emv_x >= m).any() else len(emv_x) - 1
              for m in marks]  # fmt: skip
    fig, axes = plt.subplots(panels, 1, figsize=(11, (0.55 * lanes + 0.5) * panels),
                             sharex=True, squeeze=False)  # fmt: skip
    for ax, i in zip(axes[:, 0], frames, strict=True):
        ax.set(xlim=(-10, length + 10), ylim=(0, lanes * width), yticks=[])
        for k in range(1, lanes):
            ax.axhline(k * width, color="k", lw=0.6, ls="--")
        for j in [*range(1, n), 0]:
            if not traj["present"][i, j]:
                continue
            color = _color(traj, j)
            x0, y0 = traj["x"][i, j] - lengths[j], traj["y"][i, j] - widths[j] / 2
            ax.add_patch(patches.Rectangle((x0, y0), lengths[j], widths[j], color=color))
        ax.set_ylabel(f"t = {traj['t'][i]:.1f} s", rotation=0, ha="right", va="center")
        if "signal" in traj:
            _stop_line(ax, traj, i, lanes * width)
    axes[-1, 0].set_xlabel("x [m] (segment; driving direction ->)")
    handles = _legend(traj)
    axes[0, 0].legend(handles=handles, loc="upper left", fontsize=8, ncol=3,
                      bbox_to_anchor=(0.0, 1.6))  # fmt: skip
    axes[0, 0].set_title(title or "The road as the EMV passes")
    return _save(fig, path)


def lateral_compare(trajs: dict[str, dict[str, np.ndarray]], path: str | Path, seed: int) -> Path:
    """Lateral position over time of every vehicle on the segment, one panel per policy
    (the same episode): a rescue lane is the white band between lanes that the vehicles
    ahead of the EMV leave open, the EMV's line (red) running through it. Only the
    vehicles on the segment are drawn (0 <= x <= road length)."""
    fig, axes = plt.subplots(1, len(trajs), figsize=(6 * len(trajs), 4.2), sharey=True,
                             squeeze=False)  # fmt: skip
    for ax, (name, traj) in zip(axes[0], trajs.items(), strict=True):
        t, x, y, present = traj["t"], traj["x"], traj["y"], traj["present"]
        length, lanes = float(traj["road_length"]), int(traj["lanes"])
        width = float(traj["lane_width"])
        for j in [*range(1, x.shape[1]), 0]:  # the EMV last, on top
            on = present[:, j] & (x[:, j] >= 0) & (x[:, j] <= length)
            if on.any():
                color = _color(traj, j)
                ax.plot(t, np.where(on, y[:, j], np.nan), color=color,
                        lw=2.5 if color == EMV else 0.8)  # fmt: skip
        for k in range(1, lanes):
            ax.axhline(k * width, color="k", lw=0.6, ls="--")
        ax.set(ylim=(0, lanes * width), xlabel="t [s]",
               title=f"{name}: T_EMV {float(traj['metric_t_emv']):.1f} s")  # fmt: skip
    axes[0, 0].set_ylabel("lateral position [m from the right road edge]")
    axes[0, 0].legend(handles=_legend(next(iter(trajs.values()))), loc="upper left", fontsize=8)
    fig.suptitle(f"Lateral positions on the segment, the same episode (seed {seed})")
    return _save(fig, path)


def _stop_line(ax, traj: dict[str, np.ndarray], i: int, road_width: float) -> None:
    """The junction's stop line at the segment's end in frame ``i``, coloured by the signal
    of the EMV's movement, and where the EMV goes."""
    length = float(traj["road_length"])
    ax.plot([length, length], [0, road_width], color=SIGNAL_COLORS[int(traj["signal"][i])], lw=4)
    ax.text(length + 1, road_width / 2, f"EMV {TURNS[int(traj['emv_turn'])]}", fontsize=7,
            rotation=90, va="center")  # fmt: skip


def birds_eye_gif(traj: dict[str, np.ndarray], path: str | Path, every: int = 2) -> Path:
    """Animated top view of the episode (GIF): EMV red, CVs green, HVs grey."""
    length, lanes = float(traj["road_length"]), int(traj["lanes"])
    width = float(traj["lane_width"])
    fig, ax = plt.subplots(figsize=(10, 0.6 * lanes + 1))
    ax.set(xlim=(-10, length + 10), ylim=(0, lanes * width), yticks=[], xlabel="x [m]")
    for k in range(1, lanes):
        ax.axhline(k * width, color="k", lw=0.5, ls="--")
    n = traj["x"].shape[1]
    colors = [_color(traj, j) for j in range(n)]
    boxes = [ax.add_patch(patches.Rectangle((0, 0), 5.0, 1.8, color=c)) for c in colors]
    clock = ax.text(0.01, 0.9, "", transform=ax.transAxes)
    frames = range(0, len(traj["t"]), every)

    def draw(i: int):
        for j, box in enumerate(boxes):
            box.set_visible(bool(traj["present"][i, j]))
            box.set_xy((traj["x"][i, j] - 5.0, traj["y"][i, j] - 0.9))
        clock.set_text(f"t = {traj['t'][i]:.1f} s")
        return [*boxes, clock]

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=animation.PillowWriter(fps=10))
    plt.close(fig)
    return path


def quality_curves(
    runs: list[dict[str, Any]], path: str | Path, title: str = "Time to quality"
) -> Path:
    """Delay removed at each periodic evaluation against wall clock (left) and agent-steps
    (right), one line per run (seed), a colour per group; each group's baselines of the
    same evaluation cell as dashed horizontal lines (``experiments.quality``)."""
    floor = -50.0  # [%] worse than that (an untrained policy blocking the EMV) is drawn here
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    colors = plt.get_cmap("tab10").colors
    groups = list(dict.fromkeys(r["group"] for r in runs))
    styles = {"heuristic": "--", "throttle": ":", "bluelight": "-."}
    for gi, group in enumerate(groups):
        color = colors[gi % len(colors)]
        members = [r for r in runs if r["group"] == group]
        for k, run in enumerate(members):
            y = [np.nan if v is None else max(100 * v, floor) for v in run["removed"]]
            label = f"{group} ({len(members)} run{'s' * (len(members) > 1)})" if k == 0 else None
            axes[0].plot(np.asarray(run["wall_s"]) / 60, y, color=color, marker="o", ms=3,
                         lw=1.2, label=label)  # fmt: skip
            axes[1].plot(run["timesteps"], y, color=color, marker="o", ms=3, lw=1.2)
        for name, value in members[0]["baselines"].items():
            if value is None:
                continue
            for ax in axes:
                ax.axhline(100 * value, color=color if len(groups) > 1 else "k",
                           ls=styles.get(name, "--"), lw=1, alpha=0.8)  # fmt: skip
            axes[1].annotate(name, (1.0, 100 * value), xycoords=("axes fraction", "data"),
                             fontsize=7, ha="left", va="center")  # fmt: skip
    ylabel = f"delay removed at evaluation [%]\n(below {floor:.0f} % drawn at it)"
    axes[0].set(xlabel="wall clock [min]", ylabel=ylabel, title=title)
    axes[1].set(xlabel="agent-steps", title="the same, against agent-steps")
    axes[0].legend(fontsize=8, loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)
