"""The evaluate CLI, run as a user runs it: in a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sb3_corridor.evaluation.cli import format_corridor, format_paired
from sb3_corridor.evaluation.stats import episode_seeds, paired_difference, summarize


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sb3_corridor.evaluate", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_baselines_table_and_json(tmp_path):
    out = tmp_path / "res.json"
    res = _run(
        "--scenario",
        "paper",
        "--episodes",
        "6",
        "--vehicles",
        "9-12",
        "--cv-rate",
        "1.0",
        "--seed",
        "1",
        "--n-jobs",
        "2",
        "--json",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    for name in ("nocontrol", "siren", "bluelight", "throttle", "heuristic", "empty"):
        assert f"| {name} |" in res.stdout
    data = {r["policy"]: r for r in json.loads(out.read_text())}
    for r in data.values():
        assert {
            "policy",
            "episodes",
            "scenario",
            "t_emv",
            "t_corridor",
            "collision_rate",
            "traffic_efficiency",
            "background_delay",
        } <= set(r)
        assert set(r["t_emv"]) >= {"mean", "std", "ci95"}
        assert r["episodes"] == 6
        assert [e["seed"] for e in r["per_episode"]] == episode_seeds(1, 6)
    floor = 200.0 / 12.0
    assert abs(data["empty"]["t_emv"]["mean"] - floor) < 0.5
    assert data["empty"]["collision_rate"] == 0.0 and data["nocontrol"]["collision_rate"] == 0.0
    assert data["heuristic"]["t_emv"]["mean"] < data["nocontrol"]["t_emv"]["mean"]


@pytest.mark.slow
def test_congested_on_three_lanes(tmp_path):
    out = tmp_path / "res.json"
    res = _run("--scenario", "congested", "--lanes", "3", "--policy", "empty", "nocontrol",
               "throttle", "heuristic", "--cv-rate", "1.0", "--episodes", "3", "--json",
               str(out), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr[-800:]
    data = {r["policy"]: r for r in json.loads(out.read_text())}
    assert data["heuristic"]["scenario"]["lanes"] == 3
    assert data["heuristic"]["scenario"]["action_mode"] == "lateral"
    assert data["heuristic"]["t_emv"]["mean"] < data["nocontrol"]["t_emv"]["mean"] - 8
    assert data["nocontrol"]["background_delay"]["mean"] > 0


@pytest.mark.slow
def test_results_do_not_depend_on_worker_count(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for n_jobs, path in (("1", a), ("2", b)):
        res = _run(
            "--policy",
            "heuristic",
            "--episodes",
            "4",
            "--n-jobs",
            n_jobs,
            "--json",
            str(path),
            "--no-progress",
        )
        assert res.returncode == 0, res.stderr
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ja["per_episode"] == jb["per_episode"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--policy", "teleport"], "policy: unknown 'teleport'"),
        (["--policy", "missing_model.zip"], "does not exist"),
        (["--vehicles", "9-x"], "vehicles"),
        (["--vehicles", "80"], "vehicles must be at most"),
        (["--cv-rate", "1.5"], "cv_rate must be within [0, 1]"),
        (["--road-length", "-5"], "road_length must be"),
        (["--lanes", "0"], "lanes must be"),
        (["--emv-speed", "0"], "emv_speed must be"),
        (["--episodes", "0"], "--episodes must be"),
    ],
)
@pytest.mark.slow
def test_bad_input_is_one_clear_error(args, needle):
    res = _run(*args)
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr


def test_summarize_statistics():
    s = summarize([1.0, 2.0, 3.0, None])
    assert s["n"] == 3 and s["mean"] == 2.0 and s["std"] == 1.0
    lo, hi = s["ci95"]
    assert lo == pytest.approx(2.0 - 4.302653 / 3**0.5, rel=1e-5) and hi > 2.0
    assert summarize([])["mean"] is None


def test_seed_list_is_prefix_stable_and_seed_dependent():
    assert episode_seeds(0, 5) == episode_seeds(0, 8)[:5]
    assert not set(episode_seeds(0, 20)) & set(episode_seeds(1, 20))


@pytest.mark.slow
def test_a_recurrent_model_is_evaluated_with_its_state(tmp_path):
    """MAAC carries its LSTM state through an episode, as a manual rollout does."""
    import numpy as np

    from sb3_corridor.algos import MAAC
    from sb3_corridor.envs import CorridorParallelEnv
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.envs.vec import make_vec_env
    from sb3_corridor.evaluation.runner import evaluate_policies

    config = EnvConfig.from_kwargs(vehicles=6, cv_rate=1.0, action_mode="yield")
    vec = make_vec_env(config)
    try:
        model = MAAC("maac", vec, n_steps=8, seed=0)
    finally:
        vec.close()
    path = str(tmp_path / "maac.zip")
    model.save(path)
    base = EnvConfig.from_kwargs(vehicles=6, cv_rate=1.0)  # the runner adapts the action mode
    result = evaluate_policies([path], base, [1], progress=False, isolate=True)[0]

    env = CorridorParallelEnv(config)
    try:
        obs, _ = env.reset(seed=1)
        state, start = None, np.ones(env.config.agent_slots, dtype=bool)
        while env.agents:
            batch = np.stack([obs[a] for a in env.possible_agents])
            acts, state = model.predict(batch, state, start, deterministic=True)
            start[:] = False
            obs, *_ = env.step(dict(zip(env.possible_agents, acts, strict=True)))
        manual = env.last_episode_metrics
    finally:
        env.close()
    assert result["per_episode"][0]["t_emv"] == manual["t_emv"]
    # the runner hands the LSTM state of one step to the next (and drops it at reset)
    from sb3_corridor.evaluation.runner import _PolicyRunner

    runner = _PolicyRunner(path)
    env = CorridorParallelEnv(config)
    try:
        obs, _ = env.reset(seed=1)
        runner.reset()
        runner.actions(env, obs)
        batch = np.stack([obs[a] for a in env.possible_agents])
        _, first = model.predict(batch, None, np.ones(len(batch), bool), deterministic=True)
        np.testing.assert_allclose(runner._state[0], first[0], atol=1e-6)
        runner.reset()
        assert runner._state is None
    finally:
        env.close()


def test_model_labels_stay_unique():
    from sb3_corridor.evaluation.cli import policy_labels

    paths = ["a/maac/quick_1/final_model.zip", "b/maac/quick_1/final_model.zip"]
    labels = policy_labels([*paths, "logs/mappo/quick_2/best_model.zip", "heuristic"])
    assert labels[paths[0]] == "a/maac/quick_1/final_model.zip"
    assert labels[paths[1]] == "b/maac/quick_1/final_model.zip"
    assert labels["logs/mappo/quick_2/best_model.zip"] == "mappo/quick_2/best_model.zip"
    assert labels["heuristic"] == "heuristic"


def _episodes(values):
    return [{"seed": i, "t_emv": v} for i, v in enumerate(values)]


def test_paired_difference_pairs_by_seed_and_skips_unfinished():
    a = _episodes([10.0, 12.0, None, 14.0])
    b = list(reversed(_episodes([11.0, 11.0, 13.0, 15.0])))  # order must not matter
    d = paired_difference(a, b)
    assert d["n"] == 3 and d["mean"] == pytest.approx(-1 / 3)
    assert (d["lower"], d["higher"]) == (2, 1)
    assert paired_difference(a, _episodes([])) == {
        "mean": None, "std": None, "ci95": None, "n": 0, "lower": 0, "higher": 0,
    }  # fmt: skip


def test_paired_table_compares_models_with_baselines_only():
    def result(policy, values):
        return {"policy": policy, "per_episode": _episodes(values)}

    same = [20.0, 30.0, 25.0, 18.0]
    results = [
        result("empty", [16.7] * 4),
        result("nocontrol", [40.0] * 4),
        result("throttle", same),
        result("logs/mappo/paper_1/best_model.zip", [v - 1.0 for v in same]),
    ]
    table = format_paired(results)
    assert "vs throttle" in table and "vs empty" not in table and "vs nocontrol" not in table
    # a constant 1 s gain has no spread: the CI is the point, every episode faster
    assert "mappo/paper_1/best_model.zip | -1.00 [-1.00, -1.00] (4 / 0) |" in table
    assert format_paired(results[:3]) == ""  # no learned policy: nothing to pair
    results[2]["per_episode"][0]["t_emv"] = None  # throttle left the EMV unfinished once
    assert "-1.00 [-1.00, -1.00] (3 / 0, 3 pairs) |" in format_paired(results)


def test_the_committed_corridor_is_counted_per_case():
    """A committing planner's episodes record the lane it held (``corridor``): shares per
    closed lane; a rule's episodes have none and give no line."""
    eps = [{"seed": k, "t_emv": 20.0, "incident_lane": lane, "corridor": c}
           for k, (lane, c) in enumerate([(0, 1), (0, 1), (0, 0), (2, 0)])]  # fmt: skip
    results = [
        {"policy": "heuristic", "per_episode": _episodes([20.0] * 4)},
        {"policy": "logs/mappo/incident_1/best_model.zip", "per_episode": eps},
    ]
    text = format_corridor(results)
    assert "(incident_lane 0): lane 0 33 %, lane 1 67 % of 3 episodes" in text
    assert "(incident_lane 2): lane 0 100 % of 1 episodes" in text
    assert "heuristic" not in text and format_corridor(results[:1]) == ""
