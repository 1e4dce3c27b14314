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
    for name in ("m_s0-aa", "m_s1-bb", "m_s2-cc"):
        (runs / name / "checkpoints").mkdir(parents=True)
        for f in ("config.yml", "evaluations.json", "monitor.csv", "best_model.zip"):
            (runs / name / f).write_text("x")
    (runs / "m_s2-cc" / "evaluations.json").unlink()  # not started: skipped
    dest = tmp_path / "kept"
    copied = keep_runs.keep(tmp_path / "grid", dest, monitor=("m_s1",))
    assert [p.name for p in copied] == ["m_s0-aa", "m_s1-bb"]
    kept = sorted(p.name for p in (dest / "m_s0-aa").iterdir())
    assert kept == ["config.yml", "evaluations.json"]
    assert (dest / "m_s1-bb" / "monitor.csv").is_file()
    assert not list(dest.rglob("*.zip")) and not list(dest.rglob("checkpoints"))
    assert [p.name for p in run_folders(dest)] == ["m_s0-aa", "m_s1-bb"]
    with pytest.raises(SystemExit, match="no runs folder"):
        keep_runs.keep(tmp_path / "nothing", dest)
