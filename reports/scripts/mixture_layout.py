"""What the mixture's size-read observation layout cost: distinct graphs and update time.

``congested-mix``'s observation has all four optional fields (15 entries, more than one
vehicle row's 14), so ``ObservationLayout.from_size`` read it as one more vehicle row and
``v2x`` alone (fixed in 3dcabf3: training now gives the policy the env's layout). This
plays 64 steps of each variant of the mixture (the quick preset's env and hier-gat
options, the mixture's observation, one simulation, random actions, seed 1) and prints,
for the size-read layout and the env's own: the distinct global graphs among the active
rows (a policy runs its planner and critic once per distinct graph; about one per
simulation step is right), and the time of one forward + backward of hier-gat's
``evaluate_actions`` over those rows (one torch thread). Used by
``reports/findings.md`` ("The mixture's observation was misread"). Run from the
repository root: ``python reports/scripts/mixture_layout.py`` (minutes).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.envs.vec import make_vec_env
from sb3_corridor.policies.corridor_policy import CorridorPolicy
from sb3_corridor.policies.dedup import unique_rows
from sb3_corridor.training.hyperparams import run_settings
from sb3_corridor.training.run import TrainingRun

STEPS, REPEATS = 64, 3


def rollout(config: EnvConfig) -> tuple[np.ndarray, np.ndarray, object]:
    """Active rows' observations and random actions of ``STEPS`` steps of one simulation."""
    vec = make_vec_env(config, n_envs=1)
    vec.seed(1)
    vec.action_space.seed(1)
    obs, acts = [], []
    o = vec.reset()
    for _ in range(STEPS):
        a = np.stack([vec.action_space.sample() for _ in range(vec.num_envs)])
        active = o[:, 0] > 0.5
        obs.append(o[active])
        acts.append(a[active])
        o, *_ = vec.step(a)
    space = (vec.observation_space, vec.action_space)
    vec.close()
    return np.concatenate(obs), np.concatenate(acts), space


def update_time(policy: CorridorPolicy, obs: torch.Tensor, acts: torch.Tensor) -> float:
    """Best of ``REPEATS`` forward + backward passes of ``evaluate_actions`` [s]."""
    best = float("inf")
    for _ in range(REPEATS):
        start = time.perf_counter()
        values, logp, _ = policy.evaluate_actions(obs, acts)
        (values.sum() + logp.sum()).backward()
        policy.zero_grad()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:  # the quick preset's env and policy options
        run, algo_kwargs = run_settings("mappo", "quick", None, "congested-mix")
        training = TrainingRun("mappo", run, algo_kwargs, Path(tmp))
    mix = training.config
    kwargs = {k: v for k, v in training.algo_kwargs["policy_kwargs"].items()
              if k != "observation_layout"}  # fmt: skip
    print("variant   layout      rows  graphs  fwd+bwd [s]")
    for name in mix.mixture:
        config = mix.variant_config(name)  # the mixture's observation, this variant only
        obs, acts, (obs_space, act_space) = rollout(config)
        obs_t, acts_t = torch.as_tensor(obs), torch.as_tensor(acts)
        env_layout = config.layout
        for label, layout in (("size-read", None), ("env", env_layout.to_dict())):
            torch.manual_seed(0)
            policy = CorridorPolicy(
                obs_space, act_space, lambda _: 3e-4, observation_layout=layout, **kwargs
            )
            lay = policy.layout
            graphs = len(unique_rows(obs_t[:, lay.shared])[0])
            seconds = update_time(policy, obs_t, acts_t)
            print(f"{name:9s} {label:10s} {len(obs):5d} {graphs:7d}  {seconds:.2f}")
        assert ObservationLayout.from_size(env_layout.size) != env_layout


if __name__ == "__main__":
    main()
