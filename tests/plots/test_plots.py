"""Plots from a recorded episode, run folders and reports; bad arguments."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest


def _plot(*args):
    return subprocess.run(
        [sys.executable, "-m", "sb3_corridor.plot", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_episode_figures_from_a_baseline(tmp_path):
    res = _plot("episode", "--scenario", "paper", "--policy", "heuristic", "--vehicles", "6",
                "--cv-rate", "0.5", "--out", str(tmp_path))  # fmt: skip
    assert res.returncode == 0, res.stderr[-800:]
    for name in ("time_space.png", "episode.gif", "episode.npz"):
        assert (tmp_path / name).stat().st_size > 1000, name
    assert not (tmp_path / "strategies.png").exists()  # no plan without a hierarchical policy
    from sb3_corridor.plots.recording import load_episode

    traj = load_episode(tmp_path / "episode.npz")
    assert traj["x"].shape == traj["present"].shape and traj["x"].shape[1] == 7
    # the EMV (row 0) moves forward and the clock is the simulation's
    assert np.all(np.diff(traj["x"][traj["present"][:, 0], 0]) >= 0)
    assert float(traj["metric_t_emv"]) >= 200 / 12 - 1e-9


@pytest.mark.slow
def test_congested_episode_records_the_lateral_positions(tmp_path):
    res = _plot("episode", "--scenario", "congested", "--policy", "heuristic", "--cv-rate", "1",
                "--out", str(tmp_path))  # fmt: skip
    assert res.returncode == 0, res.stderr[-800:]
    assert (tmp_path / "road.png").stat().st_size > 1000
    from sb3_corridor.plots.recording import load_episode

    traj = load_episode(tmp_path / "episode.npz")
    lane_width = float(traj["lane_width"])
    centre = (traj["lane"] + 0.5) * lane_width
    # CVs ahead of the EMV moved off their lane centre (the rescue lane)
    off = np.abs(traj["y"] - centre)[:, traj["cv_rows"]]
    assert off.max() > 0.7
    assert traj["width"][0] > traj["width"][1]  # the EMV is the wide one


@pytest.mark.slow
def test_a_junction_episode_records_its_signal_and_compares_two_policies(tmp_path):
    res = _plot("episode", "--scenario", "congested-junction", "--policy", "informed",
                "--compare", "heuristic", "--cv-rate", "1", "--seed", "1000",
                "--out", str(tmp_path))  # fmt: skip
    assert res.returncode == 0, res.stderr[-800:]
    assert (tmp_path / "lateral.png").stat().st_size > 1000
    from sb3_corridor.plots.recording import load_episode

    traj = load_episode(tmp_path / "episode.npz")
    assert int(traj["emv_turn"]) in (-1, 0, 1)
    assert traj["signal"].shape == traj["t"].shape and set(np.unique(traj["signal"])) <= {0, 1, 2}


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["episode"], "--policy"),
        (["episode", "--policy", "nope"], "unknown 'nope'"),
        (["curves", "--models", "/nonexistent"], "is not a folder"),
        (["sweeps", "--reports", "/tmp"], "no penetration.json"),
    ],
)
@pytest.mark.slow
def test_bad_arguments(args, needle, tmp_path):
    res = _plot(*args, "--out", str(tmp_path))
    assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr


def test_strategy_timeline_and_attention_figures(tmp_path):
    from sb3_corridor.plots.figures import attention_map, strategy_timeline

    t = np.arange(1, 11) * 0.5
    traj = {
        "t": t,
        "strategy": np.tile([0, 1, 3], (10, 1)),
        "cv_rows": np.array([1, 2, 3]),
        "present": np.ones((10, 4), bool),
    }
    assert strategy_timeline(traj, tmp_path / "s.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="no hierarchical plan"):
        strategy_timeline({**traj, "strategy": -np.ones((10, 3))}, tmp_path / "x.png")
    alpha = np.random.default_rng(0).random((3, 3))
    assert attention_map(alpha, ["EMV", "CV 1", "HV 2"], tmp_path / "a.png").stat().st_size > 1000


def test_learning_curves_split_compared_algorithms_from_ablations(tmp_path):
    import json

    import yaml

    from sb3_corridor.plots.cli import plot_curves

    def run(name: str, cfg: dict, t_emv: list[float]) -> None:
        folder = tmp_path / "runs" / name
        folder.mkdir(parents=True)
        cfg = {"algo": "mappo", "policy": "hier-gat", "n_timesteps": 100, **cfg,
               "env": {"n_agent_slots": 1}}  # fmt: skip
        (folder / "config.yml").write_text(yaml.safe_dump(cfg))
        for f in ("best_model.zip", "final_model.zip"):
            (folder / f).write_bytes(b"")
        rows = "\n".join(f"-1.0,10,{t}.0,20.0,False" for t in range(1, 11))
        (folder / "monitor.csv").write_text(
            '#{"t_start": 0.0, "env_id": "None"}\nr,l,t,t_emv,collided\n' + rows
        )
        evals = [{"timesteps": 50 * (i + 1), "t_emv": {"mean": t}, "collision_rate": 0.0}
                 for i, t in enumerate(t_emv)]  # fmt: skip
        (folder / "evaluations.json").write_text(json.dumps(evals))

    run("mappo", {}, [30.0, 20.0])
    made = plot_curves(str(tmp_path / "runs"), tmp_path / "out")
    assert [p.name for p in made] == ["learning_curves.png"]  # no ablation run: one figure
    run("mlp", {"policy": "mlp"}, [32.0, 22.0])
    made = plot_curves(str(tmp_path / "runs"), tmp_path / "out")
    assert [p.name for p in made] == ["learning_curves.png", "learning_curves_ablation.png"]
    assert all(p.stat().st_size > 1000 for p in made)


def test_compare_panels_of_two_runs_best_models_are_two():
    from sb3_corridor.plots.cli import panel_names

    a = "logs/grids/x/runs/run_s0/best_model.zip"
    b = "logs/grids/x/runs/run_s9/best_model.zip"
    assert panel_names(a, b) == ("run_s0/best_model", "run_s9/best_model")
    assert panel_names(a, "heuristic") == ("best_model", "heuristic")
