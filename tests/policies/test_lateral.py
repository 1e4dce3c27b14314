"""CorridorPolicy with a lateral command (``lateral`` / ``hierarchical-lateral`` action
modes): it learns, stays in bounds, and its closed-form distribution (TRPO) agrees with the
sampled one. No SUMO: the scripted corridor env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.envs.actions import action_mode_of_space, make_action_space
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 8, 3


def _env(mode: str) -> ScriptedVecEnv:
    active = np.ones((T + 1, SLOTS), bool)
    rewards = np.random.default_rng(0).normal(size=(T, SLOTS))
    return ScriptedVecEnv(active, rewards, np.zeros(T, bool), action_mode=mode)


@pytest.mark.parametrize(("variant", "mode"), [("hier-gat", "hierarchical-lateral"),
                                               ("mlp", "hierarchical-lateral"),
                                               ("flat-gat", "lateral")])  # fmt: skip
def test_a_lateral_policy_learns_and_acts_in_bounds(variant, mode):
    env = _env(mode)
    model = MAPPO(variant, env, n_steps=T, batch_size=T * SLOTS, n_epochs=2, seed=0)
    assert model.policy.control_dim == 3 and model.policy.log_std.shape == (3,)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(2 * T * SLOTS)
    after = model.policy.state_dict()
    assert not torch.equal(before["controller.head.0.weight"], after["controller.head.0.weight"])
    acts, _ = model.predict(env.reset(), deterministic=False)
    space = env.action_space
    assert acts.shape == (SLOTS, space.shape[0]) and action_mode_of_space(space) == mode
    assert np.all((acts >= space.low) & (acts <= space.high))


def test_the_closed_form_distribution_matches_the_sampled_one_with_a_lateral_command():
    env = _env("hierarchical-lateral")
    policy = MAPPO("hier-gat", env, n_steps=T, seed=0).policy
    obs = torch.as_tensor(env.reset())
    with torch.no_grad():
        actions, _, logp = policy(obs)
        _, logp_eval, _ = policy.evaluate_actions(obs, actions)
        logp_joint = policy.get_distribution(obs).log_prob(actions)
    assert actions.shape == (SLOTS, 5)
    torch.testing.assert_close(logp_eval, logp)
    torch.testing.assert_close(logp_joint, logp)


def test_the_plan_and_lateral_command_sit_where_the_env_reads_them():
    space = make_action_space("hierarchical-lateral", 3)
    np.testing.assert_array_equal(space.low, [0, 0, -4, -1, -1])
    np.testing.assert_array_equal(space.high, [3, 2, 4, 1, 1])
