"""Models saved by earlier code still load and answer exactly as they did.

The fixtures (``tests/policies/fixtures``, written by ``make_saved_models``) are small
``CorridorPolicy`` models of each structural kind saved before the policy was split into
Planner / Controller / Critic modules, with what they answered then. No SUMO.
"""

from __future__ import annotations

import numpy as np
import pytest

from sb3_corridor.algos import MAPPO
from sb3_corridor.algos.registry import load_model
from tests.policies.fixtures.make_saved_models import HERE, KINDS, SLOTS, T, answers, env


@pytest.mark.parametrize("name", KINDS)
@pytest.mark.parametrize("loader", ["sb3", "weights-only"])
def test_a_saved_model_loads_and_answers_as_before(name, loader):
    path = HERE / f"{name}.zip"
    model = MAPPO.load(path, device="cpu") if loader == "sb3" else load_model(path)
    want = np.load(HERE / f"{name}.npz")
    got = answers(model, want["obs"])
    for key in ("actions", "values", "log_prob", "entropy"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-5, atol=1e-6, err_msg=key)


@pytest.mark.parametrize("name", KINDS)
def test_a_saved_model_keeps_its_optimizer_state_and_trains_on(name):
    model = MAPPO.load(HERE / f"{name}.zip", env=env(KINDS[name][1]), device="cpu")
    state = model.policy.optimizer.state_dict()["state"]
    assert state and all(s["step"] > 0 for s in state.values())  # Adam moments were saved
    # saved by the loop Adam, loaded as the fused one (the policy's default)
    assert all(g["fused"] is True for g in model.policy.optimizer.param_groups)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(T * SLOTS)
    after = list(model.policy.parameters())
    assert any(not np.allclose(a.detach(), b) for a, b in zip(after, before, strict=True))
