"""The models shipped in the package (``sb3_corridor.pretrained``): listed, small, weights
only, and evaluated by name."""

from __future__ import annotations

import os

import pytest

from sb3_corridor.algos.registry import check_model
from sb3_corridor.evaluation import cli as evaluate
from sb3_corridor.pretrained import FOLDER, format_list, index, model_file

KEYS = {"file", "scenario", "policy", "description", "command", "commit", "measured"}


def test_every_shipped_model_is_listed_complete_small_and_weights_only():
    models = index()
    assert {"paper-hier-gat", "congested-hier-gat"} <= set(models)
    total = 0
    for name, entry in models.items():
        assert set(entry) >= KEYS, name
        path = model_file(f"pretrained:{name}")
        check_model(path, allow_pickle=False)  # raises if the safe loader refuses it
        total += os.path.getsize(path)
    assert total <= 10 * 2**20  # the budget for all of them
    shipped = {p.name for p in FOLDER.glob("*.zip")}
    assert shipped == {e["file"] for e in models.values()}  # no stray, no missing file


def test_an_unknown_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="paper-hier-gat"):
        model_file("pretrained:nope")


def test_pretrained_list_prints_each_model_with_its_command(capsys):
    assert evaluate.main(["--policy", "pretrained:list"]) == 0
    out = capsys.readouterr().out
    assert out.strip() == format_list()
    for name, entry in index().items():
        assert f"pretrained:{name}" in out and entry["command"] in out


@pytest.mark.slow
def test_a_pretrained_model_evaluates_by_name(tmp_path):
    out = tmp_path / "r.json"
    argv = ["--policy", "pretrained:congested-hier-gat", "--scenario", "congested"]
    argv += ["--cv-rate", "1.0", "--episodes", "1", "--no-progress", "--json", str(out)]
    assert evaluate.main(argv) == 0
    assert "pretrained:congested-hier-gat" in out.read_text()
