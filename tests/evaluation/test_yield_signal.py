"""The yield-signal diagnostic: advantage gaps on a known buffer, and the CLI end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from sb3_corridor.baselines.heuristic import HeuristicPolicy
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.evaluation.yield_signal import rollout_signal

LOCAL = 5  # envs._kernels.LOCAL_OFFSET: columns of dx_emv, dv_emv, dlane_emv follow


def _buffer(n: int, layout: ObservationLayout, gap_sign: float) -> SimpleNamespace:
    """n rows: first half ahead of the EMV in its lane (20 m), second half next lane."""
    obs = np.zeros((n, 1, layout.size), dtype=np.float32)
    obs[:, 0, 0] = 1.0  # active
    obs[:, 0, LOCAL] = -0.1  # EMV 0.1 * 200 m behind
    obs[n // 2 :, 0, LOCAL + 2] = 1.0  # one lane over
    actions = (np.arange(n) % 2).reshape(n, 1, 1).astype(float)  # alternate keep / yield
    adv = np.where(actions[..., 0] == 1, gap_sign, -gap_sign)
    adv[n // 2 :] = 0.0  # no signal outside the relevant rows
    log_probs = np.full((n, 1), np.log(0.5))
    return SimpleNamespace(observations=obs, actions=actions, advantages=adv, log_probs=log_probs)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_gap_has_the_sign_of_the_advantage_of_yielding(sign):
    config = EnvConfig.from_kwargs(action_mode="yield")
    layout = ObservationLayout(config.max_vehicles)
    out = rollout_signal(_buffer(40, layout, sign), layout, config.scenario, HeuristicPolicy())
    assert out["relevant_rows"] == 20 and out["other_rows"] == 20
    assert np.sign(out["relevant_gap"]) == sign and abs(out["relevant_gap"]) > 1
    assert out["other_gap"] == pytest.approx(0.0, abs=1e-6)
    assert out["p_yield_mean"] == pytest.approx(0.5) and out["p_yield_spread"] < 1e-6


@pytest.mark.slow
def test_cli_on_a_saved_maac_model(tmp_path):
    from sb3_corridor.algos import MAAC
    from sb3_corridor.envs.vec import make_vec_env

    env = make_vec_env(vehicles=6, cv_rate=1.0, n_agent_slots=6, action_mode="yield")
    try:
        tb = str(tmp_path / "tb")  # the diagnostic must not log into the run folder
        # the yield mode asks every active row (committed-yield only a few)
        MAAC("maac", env, n_steps=8, seed=0, tensorboard_log=tb, legacy=True).save(
            tmp_path / "maac.zip"
        )
    finally:
        env.close()
    out = tmp_path / "signal.json"
    cmd = [sys.executable, "-m", "sb3_corridor.diagnose", "yield-signal",
           str(tmp_path / "maac.zip"), "--rollouts", "2", "--n-envs", "1", "--vehicles", "6",
           "--cv-rate", "1.0", "--json", str(out), "--no-progress"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "| relevant |" in res.stdout and "p_yield" in res.stdout
    data = json.loads(out.read_text())
    assert data["rollouts"] == 2 and data["rows_per_rollout"] == 8 * 6
    assert 0.3 < data["p_yield_mean"]["mean"] < 0.7  # an untrained actor is near uniform
    assert not (tmp_path / "tb").exists()
    bad = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.diagnose", "yield-signal", str(tmp_path / "no.zip")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    ppo = tmp_path / "ppo.zip"
    ppo.write_bytes(b"not a zip")
    bad = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.diagnose", "yield-signal", str(ppo)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2 and "not a saved SB3 model" in bad.stderr
