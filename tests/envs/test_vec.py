"""SuperSuit flattening into an SB3 VecEnv, and a short real PPO run on it."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import PPO

from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.policies import LocalObservationExtractor
from sb3_corridor.sim.config import ConfigError


@pytest.mark.slow
def test_ppo_learns_a_few_steps_with_an_mlp_on_the_local_observation(tmp_path):
    vec = make_vec_env(vehicles="6-9", cv_rate=1.0)
    try:
        assert vec.num_envs == 9  # one vector entry per agent slot
        model = PPO(
            "MlpPolicy",
            vec,
            n_steps=32,
            batch_size=96,
            n_epochs=2,
            seed=None,
            policy_kwargs={
                "features_extractor_class": LocalObservationExtractor,
                "net_arch": [32, 32],
            },
        )
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=2 * 32 * vec.num_envs)
        assert model.num_timesteps >= 2 * 32 * vec.num_envs
        changed = any(
            not np.allclose(b.numpy(), p.detach().numpy())
            for b, p in zip(before, model.policy.parameters(), strict=False)
        )
        assert changed
        model.save(tmp_path / "mlp.zip")
        obs = vec.reset()
        loaded = PPO.load(tmp_path / "mlp.zip")
        a1, _ = model.predict(obs, deterministic=True)
        a2, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_allclose(a1, a2)
        assert a1.shape == (vec.num_envs, 2)
    finally:
        vec.close()


@pytest.mark.slow
def test_episode_end_resets_and_reports_metrics():
    vec = make_vec_env(vehicles=3, cv_rate=1.0, time_limit=5.0)
    try:
        vec.reset()
        for _ in range(20):
            _, _, dones, infos = vec.step(np.zeros((vec.num_envs, 2), np.float32))
            if dones.any():
                assert dones.all()
                assert "t_emv" in infos[0] and "terminal_observation" in infos[0]
                break
        else:
            pytest.fail("episode never ended at the 5 s time limit")
    finally:
        vec.close()


def test_several_explicit_libsumo_copies_in_one_process_are_refused_up_front():
    with pytest.raises(ConfigError, match="n_cpus must equal n_envs"):
        make_vec_env(n_envs=2, n_cpus=0, backend="libsumo")


@pytest.mark.slow
def test_seed_reaches_the_envs_and_time_limit_is_flagged():
    vec = make_vec_env(vehicles=4, cv_rate=1.0, time_limit=3.0)
    try:
        vec.seed(7)
        first = vec.reset()
        vec.seed(7)
        again = vec.reset()
        np.testing.assert_array_equal(first, again)
        vec.seed(8)
        assert not np.array_equal(first, vec.reset())
        for _ in range(20):
            _, _, dones, infos = vec.step(np.zeros((vec.num_envs, 2), np.float32))
            if dones.any():
                assert all(info.get("TimeLimit.truncated") for info in infos)
                break
        else:
            pytest.fail("no time-limit end")
    finally:
        vec.close()
