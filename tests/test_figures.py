"""``tools/figures.py``: README's figures come from measurements, and CI notices a stale
test count."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def figures(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("figures", ROOT / "tools" / "figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "README", tmp_path / "README.md")
    monkeypatch.setattr(module, "git", lambda *a, **k: "abc1234")
    return module


def test_the_headline_table_is_the_benchmark_s_delay_removed(figures, monkeypatch):
    from sb3_corridor.evaluation.stats import delay_removed

    monkeypatch.setattr(figures, "current", lambda entry: f"at {entry['commit']}")  # no git

    table = figures.headline_table()
    data = json.loads(figures.BENCHMARK.read_text())
    column = next(
        c for c in data["columns"] if c["section"] == "congested" and c["label"] == "67% CV"
    )
    t = {r["policy"]: r["t_emv"]["mean"] for r in column["rows"]}
    rule = delay_removed(t["heuristic"], t["nocontrol"], t["empty"])
    row = next(line for line in table.splitlines() if line.startswith("| `heuristic`"))
    assert row.split(" | ")[2] == f"{100 * rule:.0f} %"  # congested, 67 % CV
    assert data["meta"]["commit"] in table


def test_render_fills_the_marked_figures_and_leaves_unmeasured_ones(figures):
    figures.README.write_text(
        "a <!-- figure:tests.count -->?<!-- /figure --> b "
        "<!-- figure:tests.fast_seconds -->old<!-- /figure --> c"
    )
    figures.render({"tests.count": {"value": 812, "commit": "abc1234"}})
    assert figures.README.read_text() == (
        "a <!-- figure:tests.count -->812<!-- /figure --> b "
        "<!-- figure:tests.fast_seconds -->old<!-- /figure --> c"
    )


def test_run_figure_names_its_commit_and_the_baselines(figures):
    shares = {"best_model.zip": 81, "heuristic": 79, "yield-always": 81, "throttle": 9}
    entry = {
        "value": {"minutes": 17.5, "removed": {"0.67": shares, "1.0": shares}, "episodes": 50},
        "commit": "abc1234",
        "machine": "x86_64, 2 cores",
    }
    text = figures.render_figure("run", {"run": entry})
    assert text.startswith("17.5 min on a fresh clone at abc1234")
    assert "removed 81 %" in text and "`heuristic` 79 %" in text and "50 held-out" in text


def test_check_fails_on_a_stale_count(figures, monkeypatch):
    figures.README.write_text("<!-- figure:tests.count -->700<!-- /figure -->")
    monkeypatch.setattr(figures, "collected", lambda *m: 812)
    assert figures.check() == 1
    figures.README.write_text("<!-- figure:tests.count -->812<!-- /figure -->")
    assert figures.check() == 0


def test_delay_shares_of_an_evaluate_json(figures):
    results = [
        {"policy": "logs/mappo/congested-quick_1/best_model.zip", "t_emv": {"mean": 20.0}},
        {"policy": "nocontrol", "t_emv": {"mean": 40.0}},
        {"policy": "empty", "t_emv": {"mean": 15.0}},
    ]
    assert figures.delay_shares(results) == {"best_model.zip": 80, "nocontrol": 0, "empty": 100}
