"""CorridorPolicy on the ``maneuver`` action mode with the options its preset uses
(``local_context``, per-dimension ``control_log_std``): it builds, starts from a random
planner, learns, stays in bounds and saves / loads. No SUMO: the scripted corridor env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.envs.actions import STRATEGIES, action_mode_of_space, model_action_mode
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 8, 3
KWARGS = {"action_mode": "maneuver", "local_context": True, "control_log_std": (-1.2, -1.5)}


def _env() -> ScriptedVecEnv:
    active = np.ones((T + 1, SLOTS), bool)
    rewards = np.random.default_rng(0).normal(size=(T, SLOTS))
    return ScriptedVecEnv(active, rewards, np.zeros(T, bool), action_mode="maneuver")


@pytest.mark.parametrize("variant", ["hier-gat", "mlp"])
def test_a_maneuver_policy_starts_random_learns_and_acts_in_bounds(variant):
    env = _env()
    model = MAPPO(variant, env, n_steps=T, batch_size=T * SLOTS, n_epochs=2, seed=0,
                  policy_kwargs=KWARGS)  # fmt: skip
    policy = model.policy
    assert policy.control_dim == 2 and model_action_mode(model) == "maneuver"
    torch.testing.assert_close(policy.log_std.detach(), torch.tensor([-1.2, -1.5]))
    obs = torch.as_tensor(env.reset())
    with torch.no_grad():
        dist, _ = policy._actor(obs)
    # a random planner at step 0, not the rule: every strategy and corridor near uniform
    probs = dist.strategy.probs
    assert torch.allclose(probs, torch.full_like(probs, 1 / len(STRATEGIES)), atol=0.02)
    assert torch.allclose(dist.corridor.probs, torch.full_like(dist.corridor.probs, 0.5), atol=0.02)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    model.learn(2 * T * SLOTS)
    after = policy.state_dict()
    assert not torch.equal(before["controller.head.0.weight"], after["controller.head.0.weight"])
    acts, _ = model.predict(env.reset(), deterministic=False)
    space = env.action_space
    assert acts.shape == (SLOTS, 4) and action_mode_of_space(space) == "maneuver"
    assert np.all((acts >= space.low) & (acts <= space.high))


def test_the_closed_form_distribution_matches_the_sampled_one():
    env = _env()
    policy = MAPPO(
        "hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0, policy_kwargs=KWARGS
    ).policy
    obs = torch.as_tensor(env.reset())
    with torch.no_grad():
        actions, _, logp = policy(obs)
        _, logp_eval, _ = policy.evaluate_actions(obs, actions)
        logp_joint = policy.get_distribution(obs).log_prob(actions)
    torch.testing.assert_close(logp_eval, logp)
    torch.testing.assert_close(logp_joint, logp)


def test_the_local_context_reaches_the_plan_and_the_control(tmp_path):
    env = _env()
    model = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0, policy_kwargs=KWARGS)
    obs = torch.as_tensor(env.reset())
    moved = obs.clone()
    lay = model.policy.layout
    moved[:, lay.local.start] += 0.5  # the EMV's distance only
    with torch.no_grad():
        for layer in (model.policy.planner.strategy_head, model.policy.controller.head[-1]):
            torch.nn.init.normal_(layer.weight)  # away from the near-zero output init
        a, _ = model.policy._actor(obs)
        b, _ = model.policy._actor(moved)
    assert not torch.allclose(a.strategy.logits, b.strategy.logits)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = MAPPO.load(path, env=env)
    assert loaded.policy.local_context and loaded.policy.control_log_std == (-1.2, -1.5)
    with torch.no_grad():
        c, _ = loaded.policy._actor(obs)
    torch.testing.assert_close(c.strategy.logits, a.strategy.logits)


@pytest.mark.parametrize("variant", ["hier-gat", "mlp"])
def test_the_corridor_head_reads_the_variant_s_fields_with_corridor_context(variant, tmp_path):
    """Which lane is closed reaches the corridor choice only with ``corridor_context``
    (the variants' presets); without it (models saved before) the corridor head sees the
    graph's pool or the local MLP alone. Saved and loaded back, the option stays."""
    active = np.ones((T + 1, SLOTS), bool)
    env = ScriptedVecEnv(active, np.zeros((T, SLOTS)), np.zeros(T, bool),
                         action_mode="maneuver", incident=True)  # fmt: skip
    lay = env.layout
    obs = torch.as_tensor(env.reset())
    closed = obs.clone()
    closed[:, lay.incident_info] = torch.tensor([2 / 3, 0.75])  # lane 2 of 3, 150 m in
    logits = {}
    for on in (False, True):
        model = MAPPO(variant, env, n_steps=T, batch_size=T * SLOTS, seed=0,
                      policy_kwargs={**KWARGS, "corridor_context": on})  # fmt: skip
        with torch.no_grad():
            torch.nn.init.normal_(model.policy.planner.corridor_head.weight)
            a, _ = model.policy._actor(obs)
            b, _ = model.policy._actor(closed)
        logits[on] = (a.corridor.logits, b.corridor.logits)
    torch.testing.assert_close(*logits[False])
    assert not torch.allclose(*logits[True])
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = MAPPO.load(path, env=env)
    assert loaded.policy.corridor_context
    with torch.no_grad():
        c, _ = loaded.policy._actor(closed)
    torch.testing.assert_close(c.corridor.logits, logits[True][1])


def test_control_log_std_must_match_the_control_dimensions():
    with pytest.raises(ValueError, match="control_log_std"):
        MAPPO(
            "hier-gat",
            _env(),
            n_steps=T,
            batch_size=T * SLOTS,
            policy_kwargs={**KWARGS, "control_log_std": [0.0]},
        )


@pytest.mark.parametrize("variant", ["hier-gat", "gcn"])
def test_shared_corridor_draws_one_corridor_per_env_step(variant, tmp_path):
    """With ``shared_corridor`` the CVs of one step (one global state) draw the same
    corridor lane on a decision step, their log-probabilities unchanged; without it each
    draws its own. Saved and loaded back, the option stays. (The mlp planner's corridor
    logits are each CV's own: its draws are tied, not equal.)"""
    env = _env()
    obs = torch.as_tensor(env.reset())
    lay = env.layout
    obs[:, lay.decision] = 1.0
    other = obs.clone()
    other[1:, lay.shared] += 0.01  # slots 1, 2: another env's step
    agree = {}
    for on in (False, True):
        model = MAPPO(variant, env, n_steps=T, batch_size=T * SLOTS, seed=0,
                      policy_kwargs={**KWARGS, "shared_corridor": on})  # fmt: skip
        policy = model.policy
        with torch.no_grad():
            acts = torch.stack([policy(obs)[0] for _ in range(64)])
            actions, _, logp = policy(obs)
            _, logp_eval, _ = policy.evaluate_actions(obs, actions)
            apart = torch.stack([policy(other)[0] for _ in range(64)])
        torch.testing.assert_close(logp_eval, logp)
        corridor = acts[:, :, 1]
        agree[on] = bool((corridor == corridor[:, :1]).all())
        assert 0 < corridor[:, 0].mean() < 1  # both lanes drawn (near-uniform head)
        if on:  # slots of different steps are not tied
            assert not (apart[:, 1:, 1] == apart[:, :1, 1]).all()
    assert agree == {False: False, True: True}
    path = tmp_path / "m.zip"
    model.save(path)
    assert MAPPO.load(path, env=env).policy.shared_corridor


def test_effect_credit_counts_the_corridor_only_where_it_acts(tmp_path):
    """``corridor_credit: effect``: a CV in lane 0, or one that holds or accelerates, draws
    a corridor lane that changes nothing; its log-probability and entropy leave that
    lane out. Sampling, the argmax and the other rows are those of ``all``; the option is
    saved with the model; another action mode refuses it."""
    from sb3_corridor.envs.maneuvers import LANE

    env = _env()
    obs = torch.as_tensor(env.reset())
    lay = env.layout
    obs[:, lay.decision] = 1.0
    obs[:, lay.local.start + LANE] = torch.tensor([0.0, 0.5, 0.5])  # lanes 0, 1, 1 of 2
    models = {
        c: MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0,
                 policy_kwargs={**KWARGS, "corridor_credit": c})
        for c in ("all", "effect")
    }  # fmt: skip
    models["effect"].policy.load_state_dict(models["all"].policy.state_dict())
    actions = torch.tensor([[0.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0], [2.0, 1.0, 0.0, 0.0]])
    out = {}
    with torch.no_grad():
        for c, model in models.items():
            dist, _ = model.policy._actor(obs)
            out[c] = (model.policy.evaluate_actions(obs, actions)[1:], dist)
    (lp_all, ent_all), dist = out["all"]
    (lp_eff, ent_eff), _ = out["effect"]
    corridor_lp = dist.corridor.log_prob(torch.ones(SLOTS, dtype=torch.long))
    # row 0 (lane 0, yields) and row 2 (lane 1, holds): no corridor term; row 1: all of it
    torch.testing.assert_close(lp_eff, lp_all - corridor_lp * torch.tensor([1.0, 0.0, 1.0]))
    p_yield = dist.strategy.probs[:, :2].sum(-1)
    h = dist.corridor.entropy()
    torch.testing.assert_close(ent_eff, ent_all - h + h * p_yield * torch.tensor([0.0, 1, 1]))
    with torch.no_grad():
        det = [m.policy._predict(obs, deterministic=True) for m in models.values()]
    torch.testing.assert_close(det[0], det[1])
    path = tmp_path / "m.zip"
    models["effect"].save(path)
    assert MAPPO.load(path, env=env).policy.corridor_credit == "effect"
    with pytest.raises(ValueError, match="corridor_credit: effect needs action_mode maneuver"):
        MAPPO("hier-gat", ScriptedVecEnv(np.ones((T + 1, SLOTS), bool), np.zeros((T, SLOTS)),
              np.zeros(T, bool), action_mode="hierarchical"),
              policy_kwargs={"corridor_credit": "effect"})  # fmt: skip


def test_a_held_corridor_is_kept_and_not_credited():
    """The env's ``corridor_commit``: a decision row whose lane is held (``decision``
    0.75) chooses its strategy and keeps the held lane; its corridor log-probability and
    entropy do not count; an open decision row (1.0) draws as before."""
    from sb3_corridor.envs.observation import COMMITTED_DECISION

    env = _env()
    obs = torch.as_tensor(env.reset())
    lay = env.layout
    obs[:, lay.decision] = torch.tensor([[1.0], [COMMITTED_DECISION], [COMMITTED_DECISION]])
    obs[:, lay.corridor] = 1.0  # the held lane
    policy = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0,
                   policy_kwargs=KWARGS).policy  # fmt: skip
    with torch.no_grad():
        drawn = torch.stack([policy(obs)[0][:, 1] for _ in range(64)])
        dist, _ = policy._actor(obs)
        actions = torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]])
        _, logp, ent = policy.evaluate_actions(obs, actions)
    assert set(drawn[:, 0].tolist()) == {0.0, 1.0}  # open: both lanes drawn
    assert (drawn[:, 1:] == 1.0).all()  # held: kept
    with torch.no_grad():
        dist2, controller = policy._actor(obs)
        dist2.set_control(controller(dist2.plan_from_actions(actions)), policy.log_std)
    gauss = dist2.gaussian.log_prob(actions[:, 2:]).sum(-1)
    strategy = dist.strategy.log_prob(actions[:, 0].long())
    corridor = dist.corridor.log_prob(actions[:, 1].long()) * torch.tensor([1.0, 0.0, 0.0])
    torch.testing.assert_close(logp, gauss + strategy + corridor)
    h = dist.strategy.entropy() + dist.corridor.entropy() * torch.tensor([1.0, 0.0, 0.0])
    torch.testing.assert_close(ent, dist2.gaussian.entropy().sum(-1) + h)
