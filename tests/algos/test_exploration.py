"""The platoon's strategy numbers (``algos.exploration``, ``strategy_noise: episode``): one
uniform number per env copy and episode; the CVs of an episode draw their strategies by
its inverse CDF, at every decision; the marginals (log-probabilities) are unchanged. No
SUMO: the scripted corridor env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_corridor.algos import MAPPO
from sb3_corridor.algos.exploration import EpisodeUniforms
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 12, 3


def test_one_number_per_copy_drawn_again_when_its_episode_starts():
    torch.manual_seed(0)
    starts = np.zeros(6, bool)
    numbers = EpisodeUniforms(6, 3, lambda: starts)
    first = numbers()
    assert first.shape == (6,) and len(set(first[:3].tolist())) == 1  # one per copy
    assert first[0] != first[3]
    torch.testing.assert_close(numbers(), first)  # no episode started: the same
    starts[3] = True  # copy 1's next episode
    again = numbers()
    torch.testing.assert_close(again[:3], first[:3])
    assert again[3] != first[3] and len(set(again[3:].tolist())) == 1
    with pytest.raises(ValueError, match="not copies of 4 slots"):
        EpisodeUniforms(6, 4, lambda: starts)


def _env() -> ScriptedVecEnv:
    env = ScriptedVecEnv(
        np.ones((T + 1, SLOTS), bool),
        np.random.default_rng(0).normal(size=(T, SLOTS)),
        np.zeros(T, bool),  # one episode the whole rollout
        action_mode="maneuver",
    )
    for frame in env.frames:
        frame[:, env.layout.decision] = 1.0  # every step decides
    return env


class _Rollout(BaseCallback):
    """Each rollout's decision rows: the strategy drawn and the policy's CDF there."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[np.ndarray, np.ndarray]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf, policy = self.model.rollout_buffer, self.model.policy
        obs = torch.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
        with torch.no_grad():  # the policy has not changed since the rollout
            cdf = policy._actor(obs)[0].strategy.probs.cumsum(-1).numpy()
        strategy = np.rint(buf.actions.reshape(-1, buf.actions.shape[-1])[:, 0]).astype(int)
        self.rows.append((strategy, cdf))


def _drawn_intervals(noise: str, seed: int) -> tuple[float, float, MAPPO]:
    """The widest [lo, hi) of uniform numbers consistent with every draw of a rollout."""
    env = _env()
    kwargs = {"action_mode": "maneuver", "local_context": True, "strategy_noise": noise}
    model = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, n_epochs=1, seed=seed,
                  policy_kwargs=kwargs)  # fmt: skip
    seen = _Rollout()
    model.learn(T * SLOTS, callback=seen)
    strategy, cdf = seen.rows[0]
    rows = np.arange(len(strategy))
    lo = np.where(strategy > 0, cdf[rows, np.maximum(strategy - 1, 0)], 0.0)
    hi = cdf[rows, strategy]
    return float(lo.max()), float(hi.min()), model


def test_an_episode_s_strategies_are_the_inverse_cdf_of_one_number(tmp_path):
    """With ``episode`` every draw of the rollout's one episode comes from one number (the
    intervals its rows allow overlap); independent draws of the same policy do not; the
    choice is saved, the numbers are not, and only MAPPO's rollouts set them."""
    for seed in range(3):
        lo, hi, model = _drawn_intervals("episode", seed)
        assert lo < hi
        assert model.policy.strategy_uniforms is None  # only during rollouts
    assert any(lo >= hi for lo, hi, _ in (_drawn_intervals("independent", s) for s in range(3)))
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = MAPPO.load(path, env=_env())
    assert loaded.policy.strategy_noise == "episode" and loaded._strategy_uniforms is None


def test_the_numbers_change_sampling_only():
    env = _env()
    kwargs = {"action_mode": "maneuver", "local_context": True}
    policy = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0,
                   policy_kwargs={**kwargs, "strategy_noise": "episode"}).policy  # fmt: skip
    obs = torch.as_tensor(env.reset())
    policy.strategy_uniforms = lambda: torch.full((SLOTS,), 0.999999)
    with torch.no_grad():
        actions, _, log_prob = policy(obs)
        _, again, _ = policy.evaluate_actions(obs, actions)
        det, _, _ = policy(obs, deterministic=True)
    assert (actions[:, 0] == 3).all()  # the last strategy: the CDF's top
    torch.testing.assert_close(log_prob, again)  # each row's own marginal
    policy.strategy_uniforms = None
    with torch.no_grad():
        torch.testing.assert_close(policy(obs, deterministic=True)[0], det)
    with pytest.raises(ValueError, match="strategy_noise must be one of"):
        MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS,
              policy_kwargs={**kwargs, "strategy_noise": "step"})  # fmt: skip
