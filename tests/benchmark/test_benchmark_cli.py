"""The env benchmark runs and writes the documented JSON (no timing assertions)."""

from __future__ import annotations

import json

import pytest

from sb3_corridor.benchmark.__main__ import main


@pytest.mark.slow
def test_env_benchmark_json(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["env", "--min-steps", "60", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["vehicles"] for r in rows] == [6, 12, 18]
    for r in rows:
        assert {"vehicles", "env_steps_per_s", "raw_steps_per_s", "ratio"} <= set(r)
        assert r["env_steps_per_s"] > 0 and r["raw_steps_per_s"] > 0
        assert r["ratio"] == pytest.approx(r["raw_steps_per_s"] / r["env_steps_per_s"], abs=0.02)


@pytest.mark.slow
def test_env_benchmark_on_the_congested_levels(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["env", "--scenario", "congested", "--min-steps", "30", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["config"] for r in rows] == ["congested-light", "congested-medium", "congested-heavy"]
    assert all(r["env_steps_per_s"] > 0 and r["raw_steps_per_s"] > 0 for r in rows)


def test_layers_benchmark_json(tmp_path):
    out = tmp_path / "layers.json"
    assert main(["layers", "--min-time", "0.01", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert [(r["batch"], r["nodes"]) for r in result["rows"]] == [
        (1, 15),
        (64, 15),
        (256, 15),
        (1, 25),
        (64, 25),
        (256, 25),
    ]
    for r in result["rows"]:
        assert r["dense_us_per_graph"] > 0 and r["sparse_us_per_graph"] > 0
        assert r["ratio"] == pytest.approx(
            r["sparse_us_per_graph"] / r["dense_us_per_graph"], abs=0.02
        )
    assert "sparse_wins_from_nodes" in result


@pytest.mark.slow
def test_policy_benchmark_json(tmp_path):
    out = tmp_path / "policy.json"
    assert main(["policy", "--calls", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    names = [r["policy"] for r in result["rows"]]
    assert names == ["hier-gat", "flat-gat", "gcn", "no-edge", "mlp"]
    for r in result["rows"]:
        assert r["median_ms"] > 0 and r["params"] == r["actor_params"] + r["critic_params"]
    assert all(r["ratio"] > 0 for r in result["dedup"])


@pytest.mark.slow
def test_train_benchmark_json(tmp_path):
    out = tmp_path / "train.json"
    assert main(["train", "--iterations", "1", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert {
        "agent_steps_per_s",
        "env_s",
        "forward_s",
        "update_s",
        "projected_paper_curriculum_h",
    } <= set(r)
    assert r["timesteps"] > 0 and r["update_s"] > 0
    assert r["env_s"] + r["forward_s"] + r["update_s"] == pytest.approx(r["total_s"], abs=0.05)


def test_steady_rate_reads_the_second_half_of_sb3_s_time_reports():
    from sb3_corridor.benchmark.threads import steady_rate

    def report(steps, elapsed):  # SB3's rows: fps = steps / elapsed, elapsed in whole s
        return (
            f"|    fps     | {int(steps / elapsed)} |\n|    time_elapsed     | {int(elapsed)} |\n"
            f"|    total_timesteps  | {steps} |\n"
        )

    # a fast random phase (learning_starts) then 100 agent-steps/s
    log = report(5000, 1) + report(6000, 10) + report(7000, 20) + report(8000, 30)
    assert steady_rate(log) == pytest.approx(100.0, rel=0.01)  # fps is logged as an int
    with pytest.raises(RuntimeError, match="fewer than 2"):
        steady_rate(report(5000, 1))


@pytest.mark.slow
def test_threads_benchmark_json(tmp_path):
    out = tmp_path / "threads.json"
    args = ["threads", "--algos", "qmix", "--threads", "0", "1", "-n", "2000"]
    assert main([*args, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["threads"] for r in rows] == ["torch default", 1]
    assert rows[0]["ratio"] == 1.0 and all(r["agent_steps_per_s"] > 0 for r in rows)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--algos", "dqn"], "invalid choice: 'dqn'"),
        (["--threads", "-1"], "--threads must be >= 0"),
    ],
)
def test_threads_benchmark_bad_arguments(args, needle, capsys):
    with pytest.raises(SystemExit):
        main(["threads", *args])
    assert needle in capsys.readouterr().err


def _fake_measurement(rate: float) -> dict:
    steps = 9216
    total = steps / rate
    return {"agent_steps_per_s": rate, "env_s": 0.2 * total, "forward_s": 0.3 * total,
            "update_s": 0.5 * total, "total_s": total, "timesteps": steps, "episodes": 10,
            "mean_episode_env_steps": 70.0, "projected_paper_curriculum_h": 1.0,
            "code": "x"}  # fmt: skip


def test_compare_alternates_the_two_codes_and_divides_the_summed_rates(monkeypatch, tmp_path):
    from sb3_corridor.benchmark import train

    calls = []

    def fake_measure(root, iterations):
        side = "ref" if str(root) != str(train.Path(train.__file__).resolve().parents[2]) else "new"
        calls.append(side)
        return _fake_measurement({"ref": 500.0, "new": 1000.0}[side])

    monkeypatch.setattr(train, "_export", lambda ref, repo, into: "abc1234")
    monkeypatch.setattr(train, "_head", lambda repo: "def5678+")
    monkeypatch.setattr(train, "_measure_in", fake_measure)
    table, readme = tmp_path / "speed.md", tmp_path / "README.md"
    readme.write_text("# x\n<!-- benchmark-train -->\nold\n<!-- /benchmark-train -->\nend\n")
    assert main(["train", "--compare", "HEAD~1", "--rounds", "3", "--iterations", "2",
                 "--json", str(tmp_path / "r.json"),
                 "--markdown", str(table), str(readme)]) == 0  # fmt: skip
    assert calls == ["ref", "new", "new", "ref", "ref", "new"]  # ABBA: drift cancels
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["ratio"] == 2.0 and result["agent_steps_per_s"] == 1000.0
    assert result["reference"]["revision"] == "abc1234"
    assert result["current"]["rounds"] == [1000.0] * 3
    assert result["current"]["timesteps"] == 3 * 9216
    text = table.read_text()
    assert "| agent-steps/s | 500.0 | 1000.0 | 2.00 |" in text
    assert "before (abc1234)" in text and "after (def5678+)" in text and "--compare HEAD~1" in text
    # the marked block of a README is replaced, the rest kept
    kept = readme.read_text()
    assert kept.startswith("# x\n<!-- benchmark-train -->\n| `benchmark train`")
    assert "old" not in kept and kept.endswith("<!-- /benchmark-train -->\nend\n")


def test_compare_refuses_two_revisions_with_different_workloads(monkeypatch, capsys):
    from sb3_corridor.benchmark import train

    sizes = iter([128, 256])

    def fake_measure(root, iterations):
        return {**_fake_measurement(500.0), "workload": {"n_steps": next(sizes, 256)}}

    monkeypatch.setattr(train, "_export", lambda ref, repo, into: "abc1234")
    monkeypatch.setattr(train, "_measure_in", fake_measure)
    with pytest.raises(SystemExit):
        main(["train", "--compare", "HEAD~1", "--rounds", "1"])
    assert "different workloads" in capsys.readouterr().err


def test_contention_divides_each_side_by_side_rate_by_the_solo_one(monkeypatch, tmp_path):
    """Fake processes: one solo measurement, then two started together; the fast tier
    alone and beside a training; ``--markdown`` fills the docs block."""
    from sb3_corridor.benchmark import contention

    rates = iter([900.0, 450.0, 440.0, 700.0, 350.0, 360.0, 800.0, 420.0, 300.0])
    started = []

    class Proc:
        def __init__(self, iterations, env):
            started.append((iterations, env))

        def kill(self):
            pass

        def communicate(self):
            return "", ""

    presets = set()

    def start(root, iterations, env, preset):
        presets.add(preset)
        return Proc(iterations, env)

    monkeypatch.setattr(contention, "start_measurement", start)
    monkeypatch.setattr(
        contention, "measurement_result", lambda proc, root: {"agent_steps_per_s": next(rates)}
    )
    times = iter([30.0, 45.0, 31.0, 40.0])  # shared, fixed 1; the unsized one skips the tests
    monkeypatch.setattr(contention, "_fast_tier", lambda root, env: next(times))
    monkeypatch.setattr(contention.time, "sleep", lambda s: None)
    doc = tmp_path / "performance.md"
    doc.write_text("a\n<!-- benchmark-contention -->\n<!-- /benchmark-contention -->\nb\n")
    out = tmp_path / "c.json"
    argv = ["contention", "--iterations", "1", "--unsized", "--preset", "maneuver", "--fixed", "1"]
    argv += ["--json", str(out)]
    assert main([*argv, "--markdown", str(doc)]) == 0
    sized, one, unsized = json.loads(out.read_text())["runs"]
    assert presets == {"maneuver"}  # every training of every variant, the tests' one too
    assert sized["training"]["ratios"] == [0.5, 0.49]
    assert sized["tests"] == {"alone_s": 30.0, "beside_training_s": 45.0, "ratio": 1.5}
    assert one["training"]["ratios"] == [0.5, 0.51] and one["tests"]["ratio"] == 1.29
    assert unsized["training"]["ratios"] == [0.53, 0.38] and "tests" not in unsized
    shared = {"SB3_CORRIDOR_THREADS": ""}  # unset for the child: the shared default
    assert started[:3] == [(1, shared)] * 3
    assert started[3][0] == contention.LONG_ITERATIONS  # the training beside the tests
    assert started[4:7] == [(1, {"SB3_CORRIDOR_THREADS": "1"})] * 3
    assert started[8:] == [(1, {"SB3_CORRIDOR_THREADS": "off"})] * 3
    text = doc.read_text()
    sized_row = (
        "| shared (the default: the cores / the live tools) | congested --preset maneuver | "
        "900.0 | 450.0 / 440.0 | 0.50 / 0.49 | 30.0 | 45.0 |"
    )
    assert f"{sized_row} 1.5 |" in text
    assert "| fixed 1 (SB3_CORRIDOR_THREADS=1) | congested --preset maneuver | 700.0 |" in text
    off_row = (
        "| off (library defaults) | congested --preset maneuver | 800.0 | 420.0 / 300.0 "
        "| 0.53 / 0.38 | n/a |"
    )
    assert off_row in text
    assert text.startswith("a\n<!-- benchmark-contention -->\n|") and text.endswith("b\n")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["train", "--markdown", "x.md"], "--markdown needs --compare"),
        (["env", "--compare", "HEAD"], "--compare applies to the train target only"),
        (["env", "--markdown", "x.md"], "--markdown applies to the train and contention"),
        (["train", "--unsized"], "--unsized, --unsized-tests, --fixed and --no-tests apply"),
        (["layers", "--preset", "quick"], "--preset applies to the train and contention"),
        (["train", "--preset", "quick", "--compare", "HEAD"], "--preset and --compare do not"),
        (["env", "--scenario", "congested-mix"], "--scenario for env must be paper or congested"),
        (["train", "--preset", "quick", "--scenario", "paper"], "--scenario for train --preset"),
        (["train", "--scenario", "congested-mix"], "--scenario applies to the env target and"),
        (["contention", "--scenario", "congested"], "--scenario applies to the env target and"),
        (["contention", "--unsized-tests"], "--unsized-tests needs --unsized"),
        (["train", "--compare", "HEAD", "--rounds", "0"], "--rounds must be >= 1"),
        (["train", "--rounds", "3"], "--rounds needs --compare"),
    ],
)
def test_train_benchmark_bad_arguments(args, needle, capsys):
    with pytest.raises(SystemExit):
        main(args)
    assert needle in capsys.readouterr().err


def test_train_measures_a_preset_on_the_scenario_asked_for(monkeypatch, capsys):
    from sb3_corridor.benchmark import train

    calls = []

    def measure(iterations, warmup=1, preset=None, scenario="congested"):
        calls.append((iterations, preset, scenario))
        return {"agent_steps_per_s": 1.0, "scenario": f"{scenario} --preset {preset}"}

    monkeypatch.setattr(train, "measure", measure)
    assert main(["train", "--preset", "quick", "--scenario", "congested-mix"]) == 0
    assert main(["train", "--preset", "quick", "--iterations", "2"]) == 0
    assert calls == [(3, "quick", "congested-mix"), (2, "quick", "congested")]
    assert "congested-mix --preset quick" in capsys.readouterr().out


@pytest.mark.slow
def test_compare_exports_a_revision_s_package_and_refuses_an_unknown_one(tmp_path):
    from sb3_corridor.benchmark import train

    repo = train.Path(train.__file__).resolve().parents[2]
    if not (repo / ".git").exists():
        pytest.skip("not a git checkout")
    rev = train._export("HEAD", repo, tmp_path)
    assert len(rev) >= 7 and (tmp_path / "sb3_corridor" / "algos" / "__init__.py").exists()
    with pytest.raises(ValueError, match="not a revision"):
        train._export("no-such-revision-xyz", repo, tmp_path)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["soak", "--policy", "rule"], "policy: unknown 'rule'"),
        (["soak", "--scenario", "jammed"], "--scenario: unknown 'jammed'"),
        (["soak", "--episodes", "0"], "--episodes must be >= 1"),
        (["soak", "--cv-rate", "1.5"], "--cv-rate must be in [0, 1]"),
        (["env", "--episodes", "5"], "apply to the soak target only"),
        (
            ["env", "--episodes", "5", "--policy", "heuristic", "--cv-rate", "0.5"],
            "apply to the soak target only",
        ),
    ],
)
def test_soak_bad_arguments(args, needle, capsys):
    with pytest.raises(SystemExit):
        main(args)
    assert needle in capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.slow  # real SUMO in a spawned worker
def test_a_soak_reads_the_worker_s_memory_and_counts_what_it_left(tmp_path, monkeypatch):
    from sb3_corridor.benchmark import soak

    out = tmp_path / "soak.json"
    assert main(["soak", "--episodes", "20", "--cv-rate", "0.5", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert [p["episode"] for p in res["rss_mb"]] == [1, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20]
    assert all(p["mb"] > 50 for p in res["rss_mb"])  # libsumo + torch loaded: the worker's
    assert res["growth_mb"] == round(res["rss_mb"][-1]["mb"] - res["rss_mb"][0]["mb"], 1)
    assert res["left_behind"] == {"children": [], "sumo": []}
    # a process this one started and did not end is found (the check can fail)
    monkeypatch.setattr(soak, "_cmdline", lambda pid: "not the resource tracker")
    assert soak.left_behind(set())["children"]  # the resource tracker, counted now
