"""QMIX (Rashid et al. 2018) on SB3's off-policy machinery, for parameter-shared agent slots.

SB3 has no value-decomposition algorithm. This class subclasses SB3's
``OffPolicyAlgorithm`` (rollout collection, ``train_freq`` / ``gradient_steps``,
``learning_starts``, logging, save / load, ``predict``) and adds what QMIX needs:

* **joint replay** (``QMixReplayBuffer``): whole simulation steps, so a sample holds every
  agent's local observation and action, the global state and the team reward;
* **mixing** (``QMixer``): Q_tot = monotonic mix of the chosen per-agent Q-values,
  conditioned on the global state; TD target from target copies of both networks, with
  double-Q action selection by the online agent network;
* **inactive slots** enter the mixer with q = 0 and never choose the bootstrap action;
* **epsilon-greedy per agent** (DQN's schedule: ``exploration_initial_eps`` ->
  ``exploration_final_eps`` over ``exploration_fraction`` of the budget) and a hard
  target update every ``target_update_interval`` agent-steps.

Agents act on their 19-d local observation only (decentralized execution); a QMIX model
loads with ``QMIX.load`` and ``predict`` is greedy with ``deterministic=True``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import LinearSchedule, polyak_update

from sb3_corridor.algos.qmix.buffer import QMixReplayBuffer
from sb3_corridor.algos.qmix.policy import QMixPolicy
from sb3_corridor.envs.vec import slots_per_env


class QMIX(OffPolicyAlgorithm):
    """Value decomposition with a monotonic mixing network.

    :param buffer_size: replay capacity in agent-steps (vector entries), like SB3's
    :param batch_size: joint transitions (simulation steps) per gradient step
    :param target_update_interval: agent-steps between hard target-network updates
    :param exploration_fraction: share of the budget over which epsilon decays
    :param exploration_initial_eps: initial epsilon
    :param exploration_final_eps: final epsilon
    :param max_grad_norm: gradient clipping
    :param group_size: agent slots per simulation; ``None``: read from the env
    :param kwargs: everything ``OffPolicyAlgorithm`` takes
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"qmix": QMixPolicy}
    policy: QMixPolicy

    def __init__(
        self,
        policy: str | type[QMixPolicy] = "qmix",
        env: Any = None,
        learning_rate: float = 5e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 5_000,
        batch_size: int = 32,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        target_update_interval: int = 20_000,
        exploration_fraction: float = 0.3,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10.0,
        group_size: int | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self.group_size = group_size if group_size is not None else slots_per_env(env)
        policy_kwargs = {"n_agents": self.group_size, **(policy_kwargs or {})}
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=1.0,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=QMixReplayBuffer,
            replay_buffer_kwargs={"group_size": self.group_size},
            policy_kwargs=policy_kwargs,
            support_multi_env=True,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
            **kwargs,
        )
        self.target_update_interval = target_update_interval
        self.exploration_fraction = exploration_fraction
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.max_grad_norm = max_grad_norm
        self.exploration_rate = exploration_initial_eps
        self._n_calls = 0
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )

    def _on_step(self) -> None:
        """Epsilon schedule and hard target update (called after every vector step)."""
        self._n_calls += 1
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            p = self.policy
            polyak_update(p.q_net.parameters(), p.q_net_target.parameters(), 1.0)
            polyak_update(p.mixer.parameters(), p.mixer_target.parameters(), 1.0)
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def td_loss(self, batch) -> th.Tensor:
        """Smooth-L1 TD loss of Q_tot on a batch of joint transitions."""
        p = self.policy
        q = p.q_values(batch.local)  # (B, K, A)
        chosen = q.gather(-1, batch.actions[..., None].long())[..., 0] * batch.active
        with th.no_grad():
            best = p.q_values(batch.next_local).argmax(-1, keepdim=True)  # double Q
            nxt = p.q_values(batch.next_local, target=True).gather(-1, best)[..., 0]
            q_next = p.mixer_target(nxt * batch.next_active, batch.next_state)
            target = batch.rewards + (1.0 - batch.dones) * self.gamma * q_next
        return th.nn.functional.smooth_l1_loss(p.mixer(chosen, batch.state), target)

    def train(self, gradient_steps: int, batch_size: int = 32) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        params = [*self.policy.q_net.parameters(), *self.policy.mixer.parameters()]
        for _ in range(gradient_steps):
            loss = self.td_loss(self.replay_buffer.sample(batch_size))
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
            self.policy.optimizer.step()
            losses.append(loss.item())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy actions; with ``deterministic=False`` each agent explores (epsilon)."""
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        if not deterministic and self.exploration_rate > 0 and np.ndim(action) > 0:
            explore = np.random.rand(len(action)) < self.exploration_rate
            action = np.where(
                explore, np.random.randint(self.action_space.n, size=len(action)), action
            )
        return action, state

    def save_replay_buffer(self, path) -> None:
        """Write the joint replay buffer as plain arrays (``QMixReplayBuffer.save_arrays``;
        SB3's version pickles it, and loading a pickle runs code)."""
        self.replay_buffer.save_arrays(path)

    def load_replay_buffer(self, path, truncate_last_traj: bool = True) -> None:
        """Load a replay buffer written by ``save_replay_buffer`` (resume), running no code.

        :raises ValueError: the file's arrays do not fit this model's buffer
        """
        self.replay_buffer.load_arrays(path)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []
