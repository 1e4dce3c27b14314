"""Experiment suite: run recognition, cached resumable cells, reports, training-log facts."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from sb3_corridor.evaluation.stats import delay_removed
from sb3_corridor.experiments.tables import Column, TableSpec
from sb3_corridor.results.cells import pooled
from sb3_corridor.results.methods import discover, method_of
from sb3_corridor.results.report import render, write


@pytest.mark.parametrize(
    ("config", "method"),
    [
        ({"algo": "mappo", "policy": "hier-gat"}, "gnn-mappo"),
        ({"algo": "mappo", "policy": "flat-gat"}, "gnn-flat"),
        ({"algo": "mappo", "policy": "gcn"}, "gcn"),
        ({"algo": "maac", "policy": "maac"}, "maac"),
        ({"algo": "qmix", "policy": "qmix"}, "qmix"),
        ({"algo": "trpo", "policy": "hier-gat"}, "trpo"),
        (
            {"algo": "mappo", "policy": "hier-gat", "curriculum": {"uniform": "paper"}},
            "no-curriculum",
        ),
        ({"algo": "mappo", "policy": "hier-gat", "algo_kwargs": {"gae_lambda": 0}}, "no-gae"),
        (
            {
                "algo": "mappo",
                "policy": "hier-gat",
                "env_kwargs": {"reward_weights": [5, 2, 1, 0.5, 0]},
            },
            "no-smoothness",
        ),
        (
            {
                "algo": "mappo",
                "policy": "hier-gat",
                "env_kwargs": {"reward_weights": [5, 2, 4, 0.5, 0.2]},
            },
            "high-safety",
        ),
        ({"algo": "trpo", "policy": "gcn"}, None),  # two ablations at once: no table row
    ],
)
def test_runs_are_recognised_from_their_config(config, method):
    assert method_of(config) == method


def test_delay_removed_and_pooling():
    assert delay_removed(20.0, 30.0, 16.0) == pytest.approx(10 / 14)
    assert delay_removed(20.0, 16.0, 16.0) is None
    ep = {"t_emv": 20.0, "t_corridor": 1.0, "emv_blocked_time": 0.0, "traffic_efficiency": 1.0,
          "background_delay": 0.0, "collided": False, "emv_finished": True}  # fmt: skip
    a = {"per_episode": [ep, {**ep, "t_emv": 22.0, "collided": True}], "t_emv": {"mean": 21.0}}
    b = {"per_episode": [{**ep, "t_emv": 30.0}], "t_emv": {"mean": 30.0}}
    out = pooled([a, b])
    assert out["t_emv"]["mean"] == pytest.approx(24.0) and out["episodes"] == 3
    assert out["collision_rate"] == pytest.approx(1 / 3) and out["run_means"] == [21.0, 30.0]


@pytest.mark.slow
def test_cells_are_cached_and_the_report_regenerates(tmp_path, capsys):
    from sb3_corridor.experiments.cli import run_table

    spec = TableSpec(
        "scalability",  # borrows Table III's paper values for the rendering check
        "tiny",
        "Table III",
        (Column("light", "6 vehicles", {"vehicles": 6, "cv_rate": 1.0}),),
        rows=("gnn-mappo",),
    )
    args = argparse.Namespace(episodes=2, seed=3, jobs=2, out=str(tmp_path), allow_pickle=False)
    first = run_table(spec, {}, args, ["tiny"])
    assert "cached" not in capsys.readouterr().out
    assert len(list((tmp_path / "cells").glob("*.json"))) == 5  # the 5 baseline rows
    second = run_table(spec, {}, args, ["tiny"])
    assert capsys.readouterr().out.count("cached") == 5  # nothing evaluated again
    assert first["rows"] == second["rows"]
    rows = first["rows"]
    floor = rows["empty"]["light"]["t_emv"]["mean"]
    assert floor == pytest.approx(200 / 12, rel=1e-3)
    assert rows["nocontrol"]["light"]["delay_removed"] == pytest.approx(0.0)
    md, js = write(first, tmp_path)
    text = md.read_text()
    assert "| No Control | - |" in text and "24.2±2.1" in text  # ours next to the paper's
    assert json.loads(js.read_text())["rows"]["empty"]["light"]["episodes"] == 2
    assert "tiny" in (tmp_path / "README.md").read_text()
    assert render(first) == text


def test_discover_and_training_logs(tmp_path):
    import yaml

    from sb3_corridor.results.training_logs import learning_curve, sample_episodes

    run = tmp_path / "mappo" / "quick_1"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(
        yaml.safe_dump({"algo": "mappo", "policy": "hier-gat", "env": {"n_agent_slots": 2}})
    )
    (run / "best_model.zip").write_bytes(b"")
    assert discover(tmp_path) == {}  # still training: no final model yet
    (run / "final_model.zip").write_bytes(b"")
    # 2 slots: each simulation episode = 2 monitor rows of 10 agent-steps
    rows = "\n".join(f"-1.0,10,{t}.0,20.0,False" for t in range(1, 13))
    (run / "monitor.csv").write_text(
        '#{"t_start": 100.0, "env_id": "None"}\nr,l,t,t_emv,collided\n' + rows
    )
    evals = [{"timesteps": s, "t_emv": {"mean": t}, "collision_rate": 0.0}
             for s, t in ((40, 30.0), (80, 21.0), (120, 20.0))]  # fmt: skip
    (run / "evaluations.json").write_text(json.dumps(evals))
    assert discover(tmp_path) == {"gnn-mappo": [run / "best_model.zip"]}
    trial = tmp_path / "tune" / "mappo" / "study" / "trial_0"  # Optuna trials are no row
    trial.mkdir(parents=True)
    for name in ("config.yml", "best_model.zip", "final_model.zip"):
        (trial / name).write_bytes((run / name).read_bytes())
    assert discover(tmp_path) == {"gnn-mappo": [run / "best_model.zip"]}
    curve = learning_curve(run)
    assert curve["episodes"] == [2.0, 4.0, 6.0]
    # no wall_s recorded: the end of the last episode before each evaluation (row t = 4, 8, 12)
    assert curve["wall_s"] == [4.0, 8.0, 12.0]
    evals[1]["wall_s"] = 7.5  # a recorded one wins
    (run / "evaluations.json").write_text(json.dumps(evals))
    assert learning_curve(run)["wall_s"] == [4.0, 7.5, 12.0]
    # 90 % of final performance: T <= 20 / 0.9 = 22.2 s, first reached at 4 episodes
    assert sample_episodes(run) == 4.0


def test_runs_of_different_budgets_are_separate_rows(tmp_path):
    """Seeds pool; budgets never do: the largest keeps the method's key and paper claims."""
    import yaml

    from sb3_corridor.results.methods import row_label, rows_of

    def run(name: str, budget: float, seed: int):
        folder = tmp_path / "mappo" / name
        folder.mkdir(parents=True)
        cfg = {"algo": "mappo", "policy": "hier-gat", "n_timesteps": budget, "seed": seed}
        (folder / "config.yml").write_text(yaml.safe_dump(cfg))
        for f in ("best_model.zip", "final_model.zip"):
            (folder / f).write_bytes(b"")
        return folder / "best_model.zip"

    quick = [run("quick_1", 4e5, 0), run("quick_2", 4e5, 1)]
    assert discover(tmp_path) == {"gnn-mappo": quick}
    jam = run("congested-quick_1", 4e5, 0)
    cfg = yaml.safe_load((jam.parent / "config.yml").read_text())
    (jam.parent / "config.yml").write_text(yaml.safe_dump({**cfg, "scenario": "congested"}))
    assert discover(tmp_path) == {"gnn-mappo": quick}  # a congested run is no paper row
    assert discover(tmp_path, "congested") == {"gnn-mappo": [jam]}
    paper = run("paper_1", 7.2e6, 0)
    found = discover(tmp_path)
    assert found == {"gnn-mappo": [paper], "gnn-mappo@4e+05": quick}
    assert rows_of("gnn-mappo", found) == ["gnn-mappo", "gnn-mappo@4e+05"]
    assert row_label("gnn-mappo@4e+05") == "GNN-MAPPO (ours), 4e+05 steps"
    assert row_label("gnn-mappo") == "GNN-MAPPO (ours)"

    ep = {"t_emv": 20.0, "t_corridor": 1.0, "emv_blocked_time": 0.0, "traffic_efficiency": 1.0,
          "background_delay": 0.0, "collided": False, "emv_finished": True}  # fmt: skip
    cell = {**pooled([{"per_episode": [ep], "t_emv": {"mean": 20.0}}]), "delay_removed": 0.5}
    table = {
        "name": "scalability", "title": "t", "paper": "Table III", "episodes": 1, "seed": 1,
        "columns": [{"key": "light", "label": "6-9", "env": {"vehicles": 6}}],
        "metrics": ["t_emv"],
        "rows": {"gnn-mappo": {"light": cell}, "gnn-mappo@4e+05": {"light": cell}},
        "budgets": {"gnn-mappo": 7.2e6, "gnn-mappo@4e+05": 4e5},
        "meta": {"command": "c", "date": "d", "commit": "x", "dirty": False, "machine": "m"},
    }  # fmt: skip
    text = render(table)
    assert "| GNN-MAPPO (ours) | 1 x 7.2e+06 | 20.00" in text
    assert "| GNN-MAPPO (ours), 4e+05 steps | 1 x 4e+05 | 20.00" in text
    assert text.count("13.2±1.4") == 1  # the paper's claim: next to the largest budget only


def test_training_time_shared_with_another_run(tmp_path):
    """Wall time sums a run's (re)starts; the shared share is its overlap with other runs."""
    from sb3_corridor.results.training_logs import shared_time_share, training_hours

    def monitor(folder, name, start, ends):
        folder.mkdir(parents=True, exist_ok=True)
        rows = "\n".join(f"-1.0,10,{t},20.0,False" for t in ends)
        (folder / name).write_text(
            f'#{{"t_start": {start}, "env_id": "None"}}\nr,l,t,t_emv,collided\n{rows}'
        )

    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    monitor(a, "monitor.csv", 0.0, [1000.0, 3600.0])  # [0, 3600] then killed
    monitor(a, "resume5.monitor.csv", 7200.0, [3600.0])  # resumed: [7200, 10800]
    monitor(b, "monitor.csv", 1800.0, [900.0, 3600.0])  # [1800, 5400]
    monitor(c, "monitor.csv", 3000.0, [3600.0])  # [3000, 6600], overlaps b
    assert training_hours(a) == pytest.approx(2.0)
    # a overlaps b on [1800, 3600] and c on [3000, 3600] (counted once): 1800 of 7200 s
    assert shared_time_share(a, [a, b, c]) == pytest.approx(0.25)
    assert shared_time_share(a, [a]) == 0.0
    assert shared_time_share(tmp_path / "empty", [a]) is None


def test_a_paper_column_only_next_to_metrics_the_paper_gives():
    table = {
        "name": "compute", "title": "t", "paper": "Table VIII",
        "columns": [{"key": "all", "label": "", "env": {}}],
        "metrics": ["inference_ms", "shared_pct"],
        "rows": {"gnn-mappo": {"runs": 1, "inference_ms": 2.0, "shared_pct": 25.0}},
        "meta": {"command": "c", "date": "d", "commit": "x", "dirty": False, "machine": "m"},
    }  # fmt: skip
    header = next(line for line in render(table).splitlines() if line.startswith("| method"))
    assert header == "| method | runs | inference [ms/step] | *paper* | shared [%] |"
    row = next(line for line in render(table).splitlines() if line.startswith("| GNN-MAPPO"))
    assert row == "| GNN-MAPPO (ours) | 1 | 2 | 6.8±0.8 | 25 |"


def test_the_report_lists_unfinished_episodes():
    ep = {"t_emv": 20.0, "t_corridor": 1.0, "emv_blocked_time": 0.0, "traffic_efficiency": 1.0,
          "background_delay": 0.0, "collided": False, "emv_finished": True}  # fmt: skip
    late = {**ep, "t_emv": 103.0, "emv_finished": False}
    done = {**pooled([{"per_episode": [ep, ep], "t_emv": {"mean": 20.0}}]), "delay_removed": 0.5}
    cut = {**pooled([{"per_episode": [ep, late], "t_emv": {"mean": 61.5}}]), "delay_removed": 0.0}
    table = {
        "name": "penetration", "title": "t", "paper": "Table II", "episodes": 2, "seed": 1,
        "columns": [{"key": "cv67", "label": "67 % CV", "env": {}},
                    {"key": "cv100", "label": "100 % CV", "env": {}}],
        "metrics": ["t_emv"],
        "rows": {"trpo": {"cv67": done, "cv100": cut}, "heuristic": {"cv67": done, "cv100": done}},
        "meta": {"command": "c", "date": "d", "commit": "x", "dirty": False, "machine": "m"},
    }  # fmt: skip
    text = render(table)
    assert "Unfinished episodes" in text
    assert "- PPO -> TRPO: 100 % CV: 1 / 2" in text.splitlines()
    assert not any(line.startswith("- rule heuristic:") for line in text.splitlines())
    table["rows"]["trpo"]["cv100"] = done
    assert "Unfinished episodes" not in render(table)


def test_benchmark_puts_the_learned_paper_rows_beside_throttle(tmp_path):
    import argparse
    import json

    from sb3_corridor.experiments.benchmark import _learned_paper_rows

    stat = {"mean": 20.0, "std": 1.0, "ci95": [19.0, 21.0], "n": 100}
    cell = {"t_emv": stat, "t_corridor": {"mean": 3.0}, "collision_rate": 0.0, "unfinished": 0,
            "runs": 3}  # fmt: skip
    nocontrol = {**cell, "t_emv": {**stat, "mean": 30.0}}
    report = {
        "episodes": 100, "seed": 1,
        "columns": [{"key": "cv67", "env": {"vehicles": "9-12", "cv_rate": 0.67}}],
        "rows": {"nocontrol": {"cv67": nocontrol}, "gnn-mappo": {"cv67": cell}},
        "budgets": {"gnn-mappo": 7.2e6},
    }  # fmt: skip
    (tmp_path / "penetration.json").write_text(json.dumps(report))
    col = {"env": {"scenario": "paper", "vehicles": "9-12", "cv_rate": 0.67}}
    args = argparse.Namespace(out=str(tmp_path), episodes=100, seed=1)
    rows = _learned_paper_rows(col, args, 30.0, 16.67)
    assert len(rows) == 1 and "GNN-MAPPO (ours) (3 x 7.2e+06" in rows[0]
    assert "| 75 % |" in rows[0]  # (30 - 20) / (30 - 16.67)
    # other seeds or another scenario: no rows
    assert _learned_paper_rows(col, argparse.Namespace(out=str(tmp_path), episodes=50,
                                                       seed=1), 30.0, 16.67) == []  # fmt: skip
    assert _learned_paper_rows({"env": {"scenario": "congested", "cv_rate": 0.67}}, args,
                               30.0, 16.67) == []  # fmt: skip


def test_the_index_skips_json_that_is_not_a_report(tmp_path):
    import json

    from sb3_corridor.results.report import write_index

    (tmp_path / "other.json").write_text(json.dumps([1, 2]))
    text = write_index(tmp_path).read_text()
    assert "other" not in text and text.startswith("# Reports")


def test_experiments_point_a_congested_table_to_the_benchmark(capsys):
    from sb3_corridor.experiments.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["penetration", "--scenario", "congested"])
    assert exc.value.code == 2
    assert "experiments benchmark" in capsys.readouterr().err


def test_update_statistics_read_the_last_quarter_of_a_runs_tensorboard_log(tmp_path):
    from stable_baselines3.common.logger import configure

    from sb3_corridor.diagnose import main as diagnose
    from sb3_corridor.results.training_logs import update_statistics

    logger = configure(str(tmp_path / "run" / "tb" / "mappo_1"), ["tensorboard"])
    for step in range(8):  # an update without a policy step logs NaN (MAAC)
        logger.record("train/approx_kl", float(step) if step != 6 else float("nan"))
        logger.dump(step)
    logger.close()
    stats = update_statistics(tmp_path / "run")
    assert stats["train/approx_kl"] == pytest.approx(7.0)  # the last 2 of 8, NaN left out
    assert stats["train/explained_variance"] is None
    assert diagnose(["training", str(tmp_path / "run")]) == 0
    with pytest.raises(SystemExit):
        diagnose(["training", str(tmp_path / "nothing")])


def test_the_benchmark_summary_gives_each_policys_share_per_column():
    from sb3_corridor.experiments.benchmark import summary

    def col(section, label, times):
        rows = [{"policy": p, "t_emv": {"mean": t}} for p, t in times.items()]
        return {"section": section, "label": label, "rows": rows}

    base = {"empty": 16.0, "nocontrol": 26.0}
    results = [
        col("congested", "33% CV", {**base, "throttle": 25.0, "heuristic": 21.0}),
        col("congested", "67% CV", {**base, "throttle": 24.0, "heuristic": 18.0}),
        col("paper (9-12 vehicles)", "33% CV", {**base, "throttle": 16.0}),
    ]
    lines = summary(results)
    assert lines[2] == "| policy | congested 33 % | congested 67 % | paper 33 % |"
    rows = {line.split(" | ")[0][2:]: line for line in lines[4:]}
    assert rows["throttle"] == "| throttle | 10 % | 20 % | 100 % |"
    assert rows["heuristic"] == "| heuristic | 50 % | 80 % | n/a |"
    assert summary([]) == []
    results[0]["rows"].append({"policy": "pretrained:x", "t_emv": {"mean": 19.0}})
    rows = {line.split(" | ")[0][2:]: line for line in summary(results, ("pretrained:x",))[4:]}
    assert rows["pretrained:x"] == "| pretrained:x | 70 % | n/a | n/a |"


def test_benchmark_models_join_every_congested_column_with_cvs_and_no_paper_one():
    from sb3_corridor.experiments.benchmark import _grid

    for section, _, env, policies in _grid(("m.zip",)):
        has_cvs = env["cv_rate"] > 0
        assert ("m.zip" in policies) == (env["scenario"] != "paper" and has_cvs), section
        assert ("heuristic" in policies) == has_cvs, section
        # the constant rescue lane needs the sublane model: every congested column with CVs
        assert ("yield-always" in policies) == (has_cvs and env["scenario"] != "paper"), section


def test_reports_written_before_collision_rate_still_read():
    from sb3_corridor.experiments.benchmark import _collisions

    assert _collisions({"collision_rate": 0.25}) == 0.25
    assert _collisions({"collision_pct": 25.0}) == 0.25


def test_time_to_quality_is_the_first_collision_free_evaluation_at_the_level():
    from sb3_corridor.experiments.quality import format_quality, group_name, time_to

    run = {
        "run": "logs/x/mappo/congested-quick_2", "wall_s": [60.0, 120.0, 180.0, 240.0],
        "timesteps": [10, 20, 30, 40], "removed": [None, 0.8, 0.75, 0.9],
        "collision_rate": [0.0, 0.1, 0.0, 0.0], "baselines": {"heuristic": 0.8, "throttle": 0.1},
    }  # fmt: skip
    assert time_to(run, 0.72) == (180.0, 30)  # 0.8 at 120 s collided: not counted
    assert time_to(run, 0.95) is None
    table = format_quality({"runs": [run]})
    assert "| 90 % | 80 % | 10 % | 3.0 | 30 |" in table
    root = Path("logs/x")
    assert group_name(root / "mappo" / "congested-quick_2", root) == "mappo/congested-quick"


def _bench_column(times: dict[str, list[float]]) -> dict:
    """A benchmark column whose policies ran the same seeds with these T_EMV values."""
    rows = []
    for policy, values in times.items():
        eps = [{"seed": s, "t_emv": t, "background_delay": 0.0, "episode_time": 30.0}
               for s, t in enumerate(values)]  # fmt: skip
        mean = sum(values) / len(values)
        row = {"t_corridor": {"mean": 0.0}, "collision_rate": 0.0, "unfinished": 0}
        rows.append({**row, "policy": policy, "per_episode": eps, "t_emv": {"mean": mean}})
    return {"section": "congested-heavy", "label": "67% CV", "rows": rows}


def test_benchmark_rows_are_paired_with_the_rule_in_every_column():
    from sb3_corridor.experiments.benchmark import learned_vs_rule
    from sb3_corridor.experiments.columns import column_table

    col = _bench_column({"empty": [16.0, 16.0], "nocontrol": [26.0, 30.0],
                         "heuristic": [20.0, 22.0], "m.zip": [19.0, 21.0]})  # fmt: skip
    table = column_table(col)
    assert table[0].endswith("| vs rule [s] |")
    rows = {line.split(" | ")[0][2:]: line for line in table[2:]}
    assert rows["m.zip"].endswith("| -1.00 [-1.00, -1.00] |")  # paired: -1 on both seeds
    assert rows["heuristic"].endswith("|  |")
    lines = learned_vs_rule([col], ("m.zip",))
    assert "M1 = `m.zip`" in lines[2]
    assert lines[-1] == "| congested-heavy, 67% CV | 58 % | 67 %; -1.00 [-1.00, -1.00] |"
    # a column without the rule has no pairing column, and no learned rows: no table
    del col["rows"][2]
    assert "vs rule" not in column_table(col)[0] and learned_vs_rule([col], ("m.zip",)) == []


def test_benchmark_embeds_a_grid_report_and_refuses_a_bad_one_in_one_line(tmp_path, capsys):
    import json

    from sb3_corridor.experiments.benchmark import ablation_section, main

    meta = {"command": "python -m sb3_corridor.experiments grid spec.yml", "date": "today",
            "commit": "abc", "dirty": False, "machine": "here"}  # fmt: skip
    cell = {"t_emv": {"mean": 20.0}, "collision_rate": 0.0, "delay_removed": 0.5,
            "vs_rule": {"mean": 1.0, "ci95": [0.5, 1.5], "run_means": [0.5, 1.5]}}  # fmt: skip
    table = {"title": "Grid ablation: congested", "meta": meta, "episodes": 100, "seed": 1,
             "env": {"scenario": "congested"}, "columns": [{"key": "cv1", "label": "100% CV"}],
             "rows": {"mlp": {"cv1": cell}}, "budgets": {"mlp": 8e5},
             "runs": {"mlp": 2}}  # fmt: skip
    path = tmp_path / "ablation-congested.json"
    path.write_text(json.dumps(table))
    lines = ablation_section(path)
    assert lines[0] == f"## Ablations: Grid ablation: congested (from `{path}`)"
    assert "### T_EMV minus the rule's (`heuristic`), paired on the same episodes [s]" in lines
    assert any("+1.00 [+0.50, +1.50] (+0.50, +1.50)" in line for line in lines)
    assert any(meta["command"] in line for line in lines)
    (tmp_path / "bad.json").write_text("[1]")
    with pytest.raises(SystemExit):
        main(["--ablation", str(tmp_path / "bad.json"), "--cached-only"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--ablation: cannot read a grid report from" in err


def test_benchmark_states_the_headroom_in_the_columns_of_the_variants_only(tmp_path):
    import argparse
    import json

    from sb3_corridor.experiments.benchmark import render

    times = {"empty": [16.0, 16.0], "nocontrol": [26.0, 30.0], "heuristic": [20.0, 22.0],
             "informed": [18.0, 20.0]}  # fmt: skip
    variant = {**_bench_column(times), "section": "congested-incident",
               "env": {"scenario": "congested-incident", "cv_rate": 0.67}}  # fmt: skip
    plain = {**_bench_column(times), "section": "congested",
             "env": {"scenario": "congested", "cv_rate": 0.67}}  # fmt: skip
    prov = {"argv": [], "machine": "m", "commit": "c", "dirty": False, "date": "d"}
    cell = {"t_emv": {"mean": 19.0}, "t_corridor": {"mean": 1.0}, "collision_rate": 0.0,
            "unfinished": 0, "vs_rule": {"mean": -2.0, "ci95": [-3.0, -1.0]}}  # fmt: skip
    grid = {"scenario": "congested-incident", "episodes": 2, "seed": 1,
            "columns": [{"key": "cv0.67", "env": {"cv_rate": 0.67}}],
            "rows": {"mix": {"cv0.67": cell}}, "labels": {"mix": "the mixture model"}}  # fmt: skip
    (tmp_path / "g.json").write_text(json.dumps(grid))
    args = argparse.Namespace(episodes=2, seed=1, models=[], out="nowhere",
                              grids=[str(tmp_path / "g.json")])  # fmt: skip
    text = render([plain, variant], args, prov)
    head, tail = text.split("## congested-incident")
    assert "headroom over the rule" not in head
    # informed is 2 s faster than the rule on both episodes: 2 / 12 s of avoidable delay
    assert "| all (T_EMV) | +17 [+17, +17] (n=2) |" in tail
    # the grid's learned row: in its scenario's column only, a row of the column's table
    assert "the mixture model" not in head
    assert "| -2.00 [-3.00, -1.00] |" in tail.split("the mixture model", 1)[1].splitlines()[0]
    table = tail.split("the mixture model", 1)[0].rsplit("\n\n", 1)[1]
    assert table.startswith("| policy | T_EMV [s] |")


def test_benchmark_leaves_a_model_out_of_the_columns_it_cannot_run_on(monkeypatch):
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.experiments import benchmark, columns

    def fake(policy, config, allow_pickle=False):
        if policy == "junction.zip" and not config.scenario.junction:
            raise ValueError("policy: the model was trained with the junction field")
        return config

    monkeypatch.setattr(columns, "runner_config", fake)
    plain = EnvConfig.from_kwargs(scenario="congested")
    assert columns.runs_on("heuristic", plain) and columns.runs_on("m.zip", plain)
    assert not columns.runs_on("junction.zip", plain)
    assert columns.runs_on("junction.zip", EnvConfig.from_kwargs(scenario="congested-junction"))
    col = _bench_column({"empty": [16.0, 16.0], "nocontrol": [26.0, 30.0],
                         "heuristic": [20.0, 22.0], "m.zip": [19.0, 21.0]})  # fmt: skip
    lines = benchmark.learned_vs_rule([col], ("m.zip", "junction.zip"))
    assert lines[-1].endswith("| 67 %; -1.00 [-1.00, -1.00] | - |")


def test_benchmark_puts_a_grids_learned_rows_in_the_columns_of_its_scenario(tmp_path, capsys):
    import argparse

    from sb3_corridor.experiments.benchmark import main, report_rows

    stat = {"mean": 20.0, "std": 1.0, "ci95": [19.0, 21.0], "n": 200}
    cell = {"t_emv": stat, "t_corridor": {"mean": 3.0}, "collision_rate": 0.0, "unfinished": 0,
            "runs": 2, "run_delay_removed": [0.5, 1.0],
            "vs_rule": {"mean": -1.0, "ci95": [-1.5, -0.5]}}  # fmt: skip
    base = {"t_emv": {"mean": 30.0}, "t_corridor": {"mean": 0.0}, "collision_rate": 0.0,
            "unfinished": 0}  # fmt: skip
    grid = {
        "scenario": "congested-incident", "episodes": 100, "seed": 1,
        "columns": [{"key": "cv0.67", "env": {"cv_rate": 0.67}}],
        "rows": {"nocontrol": {"cv0.67": base}, "heuristic": {"cv0.67": base},
                 "mix": {"cv0.67": cell}},
        "labels": {"mix": "hier-gat on the mixture"}, "budgets": {"mix": 1.2e6},
        "meta": {"commit": "abc"},
    }  # fmt: skip
    col = {"env": {"scenario": "congested-incident", "cv_rate": 0.67},
           "rows": [{"policy": "nocontrol", "t_emv": {"mean": 30.0}},
                    {"policy": "heuristic", "t_emv": {"mean": 30.0}}]}  # fmt: skip
    args = argparse.Namespace(episodes=100, seed=1)
    rows = report_rows(col, "g.json", grid, "congested-incident", args, 30.0, 16.67)
    assert len(rows) == 1, rows  # same nocontrol and rule: no footing note
    assert rows[0].startswith("| hier-gat on the mixture (2 x 1.2e+06 agent-steps; `g.json`, "
                              "commit abc) | 20.00 [19.00, 21.00] | 75 % (50, 100) |")  # fmt: skip
    assert rows[0].endswith("| -1.00 [-1.50, -0.50] |")
    col["rows"][1]["t_emv"] = {"mean": 28.0}  # this report's rule differs from the grid's
    rows = report_rows(col, "g.json", grid, "congested-incident", args, 30.0, 16.67)
    assert len(rows) == 2 and "measured `heuristic` at 30.00 s" in rows[1]
    # another scenario, CV rate or episode count: no rows
    other = {**col, "env": {"scenario": "congested-2emv", "cv_rate": 0.67}}
    assert report_rows(other, "g.json", grid, "congested-incident", args, 30.0, 16.67) == []
    other = {**col, "env": {"scenario": "congested-incident", "cv_rate": 1.0}}
    assert report_rows(other, "g.json", grid, "congested-incident", args, 30.0, 16.67) == []
    assert report_rows(col, "g.json", grid, "congested-incident",
                       argparse.Namespace(episodes=50, seed=1), 30.0, 16.67) == []  # fmt: skip
    (tmp_path / "bad.json").write_text('{"rows": {}}')
    with pytest.raises(SystemExit):
        main(["--grids", str(tmp_path / "bad.json"), "--cached-only"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--grids: cannot read a grid report from" in err and "'scenario'" in err
