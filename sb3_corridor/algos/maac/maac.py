"""MAAC: the multi-agent advantage actor-critic baseline of DQJL (paper Appendix C).

A recurrent, parameter-shared actor on each CV's 19-d local observation with a binary
yield / no-yield action (env ``action_mode="yield"``), and a centralized critic on the
global state (``policies.maac.MAACPolicy``), trained on-policy with advantages.

Implemented on sb3-contrib's ``RecurrentPPO`` machinery (LSTM states through rollouts,
sequence padding, masks), configured so that one update is one advantage actor-critic
step: a single epoch over the whole rollout as one minibatch. The PPO ratio of that one
step is exactly 1, so the clipped surrogate's gradient is the policy gradient
``-A * grad log pi``; no value clipping. What is added here:

* **active masks**: the recurrent buffer's padding mask is multiplied by the slots'
  ``active`` flag, so inactive agent slots never enter advantage normalisation, the
  losses or the statistics, and minibatches with fewer than two active rows are
  skipped (``ActiveRecurrentRolloutBuffer``).

A MAAC model loads with ``MAAC.load`` (or ``RecurrentPPO.load``); ``predict`` takes and
returns the LSTM state as in sb3-contrib (``sb3_corridor.algos.load_model`` and the
evaluation runner handle that).
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, ClassVar

import numpy as np
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples
from stable_baselines3.common.policies import BasePolicy

from sb3_corridor.policies.maac import MAACPolicy


class ActiveRecurrentRolloutBuffer(RecurrentRolloutBuffer):
    """``RecurrentRolloutBuffer`` whose sample mask also drops inactive agent slots.

    :param active_index: observation column holding the slot's ``active`` flag
    """

    def __init__(self, *args: Any, active_index: int = 0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.active_index = active_index

    def get(self, batch_size: int | None = None) -> Generator[RecurrentRolloutBufferSamples]:
        """The parent's minibatches, less those with fewer than two active rows.

        A minibatch is a run of consecutive rows (whole slots' sequences), so with small
        batches it can hold only empty slots; ``RecurrentPPO.train`` would then normalise
        advantages by the std of <= 1 value and average losses over nothing (NaN weights).
        """
        for samples in super().get(batch_size):
            if int(samples.mask.sum()) >= 2:
                yield samples

    def _get_samples(self, batch_inds: np.ndarray, env_change: np.ndarray, env=None):
        samples: RecurrentRolloutBufferSamples = super()._get_samples(batch_inds, env_change, env)
        active = (self.observations[batch_inds, self.active_index] > 0.5).astype(np.float32)
        return samples._replace(mask=samples.mask * self.pad_and_flatten(active))


class MAAC(RecurrentPPO):
    """Advantage actor-critic with an LSTM actor, on sb3-contrib's recurrent PPO.

    :param learning_rate: Adam learning rate (actor and critic)
    :param n_steps: rollout length per agent slot between updates
    :param active_index: observation column of the slot's ``active`` flag
    :param kwargs: everything ``RecurrentPPO`` takes; ``n_epochs`` (1), ``batch_size``
        (the whole rollout) and ``clip_range_vf`` (none) keep their A2C values unless given
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"maac": MAACPolicy}

    def __init__(
        self,
        policy: str | type[MAACPolicy] = "maac",
        env: Any = None,
        learning_rate: float = 5e-4,
        n_steps: int = 32,
        active_index: int = 0,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("n_epochs", 1)
        kwargs.setdefault("ent_coef", 0.01)
        kwargs.setdefault("gae_lambda", 0.95)
        kwargs.setdefault("max_grad_norm", 0.5)
        self.active_index = active_index
        if env is not None and kwargs.get("batch_size") is None:
            kwargs["batch_size"] = n_steps * env.num_envs
        super().__init__(policy, env, learning_rate=learning_rate, n_steps=n_steps, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        # RecurrentPPO hard-codes its buffer class; rebuild it with the active mask
        old = self.rollout_buffer
        self.rollout_buffer = ActiveRecurrentRolloutBuffer(
            self.n_steps,
            self.observation_space,
            self.action_space,
            old.hidden_states_pi.shape,
            self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
            active_index=self.active_index,
        )
