"""The env benchmark runs and writes the documented JSON (no timing assertions)."""

from __future__ import annotations

import json

import pytest

from sb3_corridor.benchmark.__main__ import main


def test_env_benchmark_json(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["env", "--min-steps", "60", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["vehicles"] for r in rows] == [6, 12, 18]
    for r in rows:
        assert {"vehicles", "env_steps_per_s", "raw_steps_per_s", "ratio"} <= set(r)
        assert r["env_steps_per_s"] > 0 and r["raw_steps_per_s"] > 0
        assert r["ratio"] == pytest.approx(r["raw_steps_per_s"] / r["env_steps_per_s"], abs=0.02)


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
