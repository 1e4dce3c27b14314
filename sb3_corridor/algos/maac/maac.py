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
  skipped (``ActiveRecurrentRolloutBuffer``);
* **decisions only where asked** (``committed-yield``, the default): the policy loss and
  entropy take only the rows whose ``decision`` flag is set (a CV ahead of the EMV in its
  lane, within reach, not already yielding); the critic learns on every active row;
* **separate gradient clipping** of the actor and the critic and a **normalised,
  Huber value loss** (``algos.updates``, as MAPPO): with one clip over both, the critic's
  gradient (returns of -15 to -34 in raw units) took the whole norm budget and the actor
  did not move.

``legacy=True`` is the configuration of the rows trained before: the ``yield`` mode (a
fresh choice every step), the pooled global state critic and sb3-contrib's update (one
joint clip, raw-unit MSE, no value normalisation).

A MAAC model loads with ``MAAC.load`` (or ``RecurrentPPO.load``); ``predict`` takes and
returns the LSTM state as in sb3-contrib (``sb3_corridor.algos.load_model`` and the
evaluation runner handle that).
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, ClassVar

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples
from stable_baselines3.common.policies import BasePolicy

from sb3_corridor.algos.updates import ActorCriticUpdates
from sb3_corridor.policies.maac import MAACPolicy

LOG_NAMES = {  # MAAC.train's statistics -> SB3 log keys (train/...)
    "pg": "policy_gradient_loss",
    "value": "value_loss",
    "entropy": "entropy_loss",
    "kl": "approx_kl",
    "clip": "clip_fraction",
    "actor": "actor_grad_norm",
    "critic": "critic_grad_norm",
    "asked": "decision_fraction",
}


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


class MAAC(ActorCriticUpdates, RecurrentPPO):
    """Advantage actor-critic with an LSTM actor, on sb3-contrib's recurrent PPO.

    :param learning_rate: Adam learning rate (actor and critic)
    :param n_steps: rollout length per agent slot between updates
    :param legacy: the configuration trained before (see module)
    :param separate_grad_clip: clip the actor's and critic's gradients each
    :param value_loss: ``huber`` or ``mse`` (normalised units)
    :param huber_delta: the Huber loss's delta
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
        legacy: bool = False,
        separate_grad_clip: bool = True,
        value_loss: str = "huber",
        huber_delta: float = 10.0,
        active_index: int = 0,
        **kwargs: Any,
    ) -> None:
        self.legacy = bool(legacy)
        self._init_updates(separate_grad_clip, value_loss, huber_delta)
        if self.legacy:
            kwargs["policy_kwargs"] = {
                "action_mode": "yield", "agent_aware_critic": False,
                **(kwargs.get("policy_kwargs") or {}),
            }  # fmt: skip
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

    def train(self) -> None:
        """One advantage actor-critic update (``legacy``: sb3-contrib's ``train``)."""
        if self.legacy:
            super().train()
            return
        clip_range, clip_vf, explained_var, _ = self._begin_update()
        buf = self.rollout_buffer
        decision = _decision_column(self.policy)
        logs: dict[str, list[float]] = {k: [] for k in LOG_NAMES}
        for _ in range(self.n_epochs):
            for data in buf.get(self.batch_size):
                mask = data.mask > 1e-8  # real (not padded) and active rows
                asked = mask if decision is None else mask & (data.observations[:, decision] > 0.5)
                values, log_prob, entropy = self.policy.evaluate_actions(
                    data.observations,
                    data.actions.long().flatten(),
                    data.lstm_states,
                    data.episode_starts,
                )
                values = values.flatten()
                loss = self.vf_coef * self._value_loss(
                    values[mask], data.returns[mask], data.old_values[mask], clip_vf
                )
                logs["value"].append(loss.item() / self.vf_coef)
                logs["asked"].append(float(asked.sum()) / max(float(mask.sum()), 1.0))
                if int(asked.sum()) >= 2:  # a policy step needs decisions to learn from
                    adv = data.advantages[asked]
                    if self.normalize_advantage:
                        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    log_ratio = log_prob[asked] - data.old_log_prob[asked]
                    ratio = th.exp(log_ratio)
                    policy_loss = -th.min(
                        adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                    ).mean()
                    entropy_loss = -th.mean(entropy[asked])
                    loss = loss + policy_loss + self.ent_coef * entropy_loss
                    logs["pg"].append(policy_loss.item())
                    logs["entropy"].append(entropy_loss.item())
                    logs["clip"].append(float(((ratio - 1).abs() > clip_range).float().mean()))
                    with th.no_grad():
                        logs["kl"].append(float(((ratio - 1) - log_ratio).mean()))
                self.policy.optimizer.zero_grad()
                loss.backward()
                for name, norm in self._clip_gradients().items():
                    logs[name].append(norm)
                self.policy.optimizer.step()
            self._n_updates += 1

        def mean(key: str) -> float:
            return float(np.mean(logs[key])) if logs[key] else float("nan")

        for key, name in LOG_NAMES.items():
            self.logger.record(f"train/{name}", mean(key))
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/value_norm_mean", float(self.policy.value_norm.mean))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")


def _decision_column(policy: MAACPolicy) -> int | None:
    """The observation column of ``decision`` for a ``committed-yield`` policy, else None."""
    from sb3_corridor.envs.actions import action_type
    from sb3_corridor.policies.corridor_policy import layout_from_space

    if not action_type(policy.action_mode).committed:
        return None
    return layout_from_space(policy.observation_space).decision.start
