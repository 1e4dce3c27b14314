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


PPO_LOAD = """
from stable_baselines3 import PPO
from sb3_corridor.algos import MAPPO
from sb3_corridor.pretrained import index, model_file
from sb3_corridor.saved import SavedModel
for name in index():
    policy = f"pretrained:{name}"
    vec = SavedModel.read(policy).make_vec_env(cv_rate=0.67)
    try:
        obs = vec.reset()
        for cls in (PPO, MAPPO):
            model = cls.load(model_file(policy), device="cpu")
            actions, _ = model.predict(obs, deterministic=True)
            assert len(actions) == len(obs), (name, cls.__name__)
            assert all(vec.action_space.contains(a) for a in actions), (name, cls.__name__)
            print(name, cls.__name__, "ok", flush=True)
    finally:
        vec.close()
"""


@pytest.mark.slow
def test_sb3_s_own_loader_reads_every_shipped_model_in_a_fresh_process(tmp_path):
    """The design card's path: ``PPO.load`` (and ``MAPPO.load``), SB3's pickle loader,
    then ``.predict`` on the observation of ``SavedModel.make_vec_env``, in a process that
    imported nothing of ours before."""
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-c", PPO_LOAD], capture_output=True, text=True, cwd=tmp_path,
        timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-1500:]
    for name in index():
        for cls in ("PPO", "MAPPO"):
            assert f"{name} {cls} ok" in res.stdout
