"""``tools/keep_runs.py``: a grid's run files, without models, land where `plot quality`
finds them."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def keep_runs():
    spec = importlib.util.spec_from_file_location("keep_runs", ROOT / "tools" / "keep_runs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_small_files_are_kept_and_the_models_are_not(keep_runs, tmp_path):
    from sb3_corridor.experiments.quality import run_folders

    runs = tmp_path / "grid" / "runs"
    for name, steps in (("m_s0-aa", 100), ("m_s1-bb", 120), ("m_s2-cc", 50)):
        (runs / name / "checkpoints").mkdir(parents=True)
        for f in ("evaluations.json", "monitor.csv", "best_model.zip"):
            (runs / name / f).write_text("x")
        (runs / name / "config.yml").write_text("n_timesteps: 100.0\n")
        (runs / name / "run_state.json").write_text(f'{{"timesteps": {steps}}}')
    # m_s2-cc stopped at half its budget: skipped unless asked for
    dest = tmp_path / "kept"
    copied = keep_runs.keep(tmp_path / "grid", dest, monitor=("m_s1",))
    assert [p.name for p in copied] == ["m_s0-aa", "m_s1-bb"]
    kept = sorted(p.name for p in (dest / "m_s0-aa").iterdir())
    assert kept == ["config.yml", "evaluations.json", "run_state.json"]
    assert (dest / "m_s1-bb" / "monitor.csv").is_file()
    assert not list(dest.rglob("*.zip")) and not list(dest.rglob("checkpoints"))
    assert [p.name for p in run_folders(dest)] == ["m_s0-aa", "m_s1-bb"]
    every = keep_runs.keep(tmp_path / "grid", tmp_path / "all", unfinished=True)
    assert [p.name for p in every] == ["m_s0-aa", "m_s1-bb", "m_s2-cc"]
    with pytest.raises(SystemExit, match="no runs folder"):
        keep_runs.keep(tmp_path / "nothing", dest)
