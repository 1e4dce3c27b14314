"""Warm start from a rule (``training.pretrain``) on the scripted env, without SUMO: the
clone acts like the rule, the planner is left alone, the critic learns the returns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.sim.config import ConfigError, ScenarioConfig
from sb3_corridor.training.pretrain import PretrainSettings, discounted_returns, pretrain
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 6, 3


def _model(variant: str, mode: str) -> MAPPO:
    active = np.ones((T + 1, SLOTS), bool)
    active[3:, 2] = False  # slot 2 leaves
    rewards = np.tile(np.array([[-1.0], [-1.0], [-2.0], [-1.0], [-3.0], [-1.0]]), (1, SLOTS))
    rewards[3:, 2] = 0.0
    env = ScriptedVecEnv(active, rewards, np.eye(T, dtype=bool)[-1], action_mode=mode)
    return MAPPO(variant, env, n_steps=T, batch_size=T * SLOTS, seed=0)


@pytest.mark.parametrize(
    ("variant", "mode"), [("flat-gat", "control"), ("hier-gat", "hierarchical")]
)
def test_the_clone_drives_like_the_rule_and_leaves_the_planner_alone(variant, mode):
    model = _model(variant, mode)
    planner = {k: v.clone() for k, v in model.policy.state_dict().items() if "planner" in k}
    settings = PretrainSettings(
        rule="throttle", steps=3 * T, epochs=150, batch_size=64, learning_rate=1e-2
    )
    stats = pretrain(model, settings, ScenarioConfig(), progress=False)
    obs = model.env.reset()
    acts, _ = model.predict(obs, deterministic=True)
    control = acts[:, -2:]
    # throttle: full acceleration (the target kept inside the tanh range), keep the lane
    np.testing.assert_allclose(control[:, 0], 4.0, atol=0.3)
    np.testing.assert_allclose(control[:, 1], 0.0, atol=0.1)
    # RL starts from the clone with 0.3 x each command's half range of noise
    np.testing.assert_allclose(model.policy.log_std.exp().detach().numpy(), [1.2, 0.3], rtol=1e-5)
    if variant == "hier-gat":
        after = model.policy.state_dict()
        assert all(torch.equal(v, after[k]) for k, v in planner.items())
    assert stats["pretrain/rows"] > 0 and np.isfinite(stats["pretrain/critic_mse"])


def test_returns_end_at_episode_ends():
    rew = np.array([[1.0], [1.0], [1.0], [1.0]])
    done = np.array([[0.0], [1.0], [0.0], [0.0]])
    np.testing.assert_allclose(discounted_returns(rew, done, 0.5)[:, 0], [1.5, 1.0, 1.5, 1.0])


@pytest.mark.parametrize(
    ("value", "needle"),
    [("dance", "unknown rule"), ("nocontrol", "sends no commands"),
     ({"rule": "heuristic", "steps": 0}, "steps must be"), ({"rules": "x"}, "unknown field")],
)  # fmt: skip
def test_bad_pretrain_settings_are_one_line(value, needle):
    with pytest.raises(ConfigError, match=needle):
        PretrainSettings.from_any(value)


def test_a_rule_with_other_commands_than_the_policy_is_refused():
    model = _model("flat-gat", "lateral")  # 3 commands; the lane-based rule sends 2
    with pytest.raises(ConfigError, match="sends 2 commands, the policy 3"):
        pretrain(model, PretrainSettings(rule="heuristic", steps=2), ScenarioConfig(), False)


def test_pretrain_refuses_a_residual_action_mode(tmp_path):
    from sb3_corridor.training.settings import build_settings

    with pytest.raises(ConfigError, match="already starts at the rule"):
        build_settings(
            "mappo",
            "quick",
            "congested",
            run_overrides={"pretrain": "heuristic"},
            env_kwargs={"action_mode": "hierarchical-residual"},
        )
