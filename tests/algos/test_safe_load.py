"""The weights-only loader: every model kind we save loads without unpickling, and a
crafted payload never runs (``algos.safe_load``). No SUMO: models on the scripted env."""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAAC, MAPPO, QMIX, TRPO
from sb3_corridor.algos.registry import check_model, load_model
from sb3_corridor.algos.safe_load import UnsafeModelError
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 4, 2
KINDS = {  # every model kind ``python -m sb3_corridor.train`` saves
    "mappo-hier-gat": (MAPPO, "hier-gat", "hierarchical", {"n_steps": 4, "batch_size": 8}),
    "mappo-flat-gat": (MAPPO, "flat-gat", "control", {"n_steps": 4, "batch_size": 8}),
    "mappo-mlp": (MAPPO, "mlp", "hierarchical", {"n_steps": 4, "batch_size": 8}),
    "mappo-gcn": (MAPPO, "gcn", "hierarchical", {"n_steps": 4, "batch_size": 8}),
    "trpo": (TRPO, "hier-gat", "hierarchical", {"n_steps": 4, "batch_size": 8}),
    "maac": (MAAC, "maac", "committed-yield", {"n_steps": 4, "batch_size": 8}),
    "maac-legacy": (
        MAAC,
        "maac",
        "committed-yield",
        {"n_steps": 4, "batch_size": 8, "legacy": True},
    ),
    "qmix": (QMIX, "qmix", "discrete", {"learning_starts": 0}),
}


def _env(mode: str) -> ScriptedVecEnv:
    active = np.ones((T + 1, SLOTS), bool)
    return ScriptedVecEnv(active, np.zeros((T, SLOTS)), np.zeros(T, bool), action_mode=mode)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("models")
    paths = {}
    for name, (cls, policy, mode, kwargs) in KINDS.items():
        model = cls(policy, _env(mode), seed=0, **kwargs)
        if cls is not QMIX:  # a trained model also saves its run state (last obs, ...)
            model.learn(T * SLOTS)
        paths[name] = folder / f"{name}.zip"
        model.save(paths[name])
    return paths


class _Payload:
    """Unpickling this creates ``marker``: proof that code from the file ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _tamper(src: Path, dst: Path, edit) -> Path:
    """Copy the zip ``src`` to ``dst`` with its ``data`` JSON changed by ``edit(data)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            content = zin.read(item)
            if item == "data":
                data = json.loads(content)
                edit(data)
                content = json.dumps(data).encode()
            zout.writestr(item, content)
    return dst


def _payload(marker: Path) -> str:
    return base64.b64encode(pickle.dumps(_Payload(marker))).decode()


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_loads_weights_only_as_sb3_loads_it(saved, kind):
    ours = load_model(saved[kind])
    sb3 = load_model(saved[kind], allow_pickle=True)
    assert type(ours) is type(sb3) and type(ours.policy) is type(sb3.policy)
    assert ours.observation_space == sb3.observation_space
    assert ours.action_space == sb3.action_space
    a, b = ours.policy.state_dict(), sb3.policy.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    obs = _env(KINDS[kind][2]).frames[0]
    start = np.ones(SLOTS, bool)
    act_a, _ = ours.predict(obs, episode_start=start, deterministic=True)
    act_b, _ = sb3.predict(obs, episode_start=start, deterministic=True)
    np.testing.assert_array_equal(act_a, act_b)
    assert ours.lr_schedule(0.5) == sb3.lr_schedule(0.5)


def test_a_payload_in_the_policy_class_never_runs(saved, tmp_path):
    marker = tmp_path / "ran"

    def edit(data):
        data["policy_class"][":serialized:"] = _payload(marker)

    evil = _tamper(saved["mappo-hier-gat"], tmp_path / "evil.zip", edit)
    model = load_model(evil)  # the class is rebuilt from its name, not from the payload
    assert not marker.exists()
    assert type(model.policy).__name__ == "HierGATPolicy"
    with pytest.raises(ValueError):  # the opt-in runs it (the test can fail)
        load_model(evil, allow_pickle=True)
    assert marker.exists()


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda d, p: d.update(extra={":type:": "<class 'x'>", ":serialized:": p}), "extra"),
        (lambda d, p: d["policy_class"].update(__module__="evil.module"), "evil.module"),
        (lambda d, p: d["action_space"].update({":type:": "<class 'x.Space'>"}), "x.Space"),
        (lambda d, p: d["lr_schedule"].update(value_schedule="<function f>"), "lr_schedule"),
    ],
)
def test_what_only_pickle_could_rebuild_is_refused_in_one_line(saved, tmp_path, edit, reason):
    marker = tmp_path / "ran"
    evil = _tamper(
        saved["mappo-hier-gat"], tmp_path / "evil.zip", lambda d: edit(d, _payload(marker))
    )
    for check in (load_model, check_model):
        with pytest.raises(UnsafeModelError) as err:
            check(evil)
        message = str(err.value)
        assert "\n" not in message and reason in message and "--allow-pickle" in message
    assert not marker.exists()


def test_a_saved_env_id_never_reaches_gym_make(saved, tmp_path, monkeypatch):
    """SB3's load makes the saved ``env`` (gym.make imports the id's module): dropped."""
    import importlib

    imported = []
    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module", lambda n, *a: imported.append(n) or real(n, *a))
    evil = _tamper(
        saved["mappo-hier-gat"], tmp_path / "env.zip", lambda d: d.update(env="this:X-v0")
    )
    model = load_model(evil)
    assert "this" not in imported and model.get_env() is None


@pytest.mark.parametrize("value", ["MlpPolicy", {"__module__": ["x"]}])
def test_malformed_metadata_is_one_line(saved, tmp_path, value):
    bad = _tamper(
        saved["mappo-hier-gat"], tmp_path / "m.zip", lambda d: d.update(policy_class=value)
    )
    for check in (load_model, check_model):
        with pytest.raises(ValueError) as err:
            check(bad)
        assert "\n" not in str(err.value)


def test_a_payload_in_the_weights_never_runs(saved, tmp_path):
    marker = tmp_path / "ran"
    evil = tmp_path / "weights.zip"
    with zipfile.ZipFile(saved["mappo-hier-gat"]) as zin, zipfile.ZipFile(evil, "w") as zout:
        for item in zin.namelist():
            content = zin.read(item)
            if item == "policy.pth":
                content = pickle.dumps(_Payload(marker))
            zout.writestr(item, content)
    with pytest.raises(ValueError, match="does not load") as err:
        load_model(evil)
    assert "\n" not in str(err.value) and not marker.exists()


@pytest.mark.parametrize("content", [b"just text", None])
def test_a_file_that_is_not_a_model_is_one_line(saved, tmp_path, content):
    bad = tmp_path / "bad.zip"
    data = saved["maac"].read_bytes()
    bad.write_bytes(content if content is not None else data[: len(data) // 2])  # truncated
    for check in (load_model, check_model):
        with pytest.raises(ValueError, match="is not a saved SB3 model") as err:
            check(bad)
        assert "\n" not in str(err.value)


def test_a_model_of_another_library_is_refused(tmp_path):
    from stable_baselines3 import PPO

    env = _env("hierarchical")
    PPO("MlpPolicy", env, n_steps=4, batch_size=8).save(tmp_path / "sb3.zip")
    with pytest.raises(UnsafeModelError, match="stable_baselines3"):
        load_model(tmp_path / "sb3.zip")
    with pytest.raises(ValueError, match="does not load"):  # opted in: not our model
        load_model(tmp_path / "sb3.zip", allow_pickle=True)


def test_qmix_replay_buffer_round_trips_as_plain_arrays(saved, tmp_path):
    model = load_model(saved["qmix"], env=_env("discrete"))
    model.learn(T * SLOTS)
    path = tmp_path / "replay.npz"
    model.save_replay_buffer(path)
    with np.load(path, allow_pickle=False) as data:  # no object arrays inside
        assert "acts" in data
    other = load_model(saved["qmix"], env=_env("discrete"))
    other.load_replay_buffer(path)
    assert other.replay_buffer.pos == model.replay_buffer.pos > 0
    np.testing.assert_array_equal(other.replay_buffer.local, model.replay_buffer.local)


def test_evaluate_refuses_a_crafted_model_before_anything_starts(saved, tmp_path, capsys):
    from sb3_corridor.evaluation.cli import main

    marker = tmp_path / "ran"
    extra = {":type:": "<class 'x'>", ":serialized:": _payload(marker)}
    evil = _tamper(saved["mappo-hier-gat"], tmp_path / "evil.zip", lambda d: d.update(x=extra))
    with pytest.raises(SystemExit) as exit_:  # no SUMO starts (the fast tier's guard)
        main(["--policy", str(evil), "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and "--allow-pickle" in err[-1] and "Traceback" not in err
    assert not marker.exists()
