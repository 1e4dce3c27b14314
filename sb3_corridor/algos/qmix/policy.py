"""QMIX networks (paper Appendix C): per-agent Q-network and monotonic mixing network."""

from __future__ import annotations

from typing import Any

import gymnasium
import torch as th
from stable_baselines3.common.policies import BasePolicy
from torch import nn

from sb3_corridor.envs.observation import LOCAL_FEATURES, ObservationLayout
from sb3_corridor.nn.mlp import mlp
from sb3_corridor.policies.corridor_policy import layout_from_space


class QMixer(nn.Module):
    """Monotonic mixing of per-agent Q-values conditioned on the global state.

    ``Q_tot = w2 . elu(W1 q + b1) + V(s)`` with ``W1 = |hyper_w1(s)|``, ``w2 = |hyper_w2(s)|``
    (non-negative, so dQ_tot / dq_i >= 0: the monotonicity of Rashid et al. 2018);
    inactive agents enter with q = 0.

    :param state_dim: global state size
    :param n_agents: agent slots
    :param hidden: mixing embedding / hypernetwork hidden size
    """

    def __init__(self, state_dim: int, n_agents: int, hidden: int = 64) -> None:
        super().__init__()
        self.n_agents, self.hidden = n_agents, hidden
        self.hyper_w1 = mlp((state_dim, hidden, n_agents * hidden), last_act=False)
        self.hyper_b1 = nn.Linear(state_dim, hidden)
        self.hyper_w2 = mlp((state_dim, hidden, hidden), last_act=False)
        self.hyper_v = mlp((state_dim, hidden, 1), last_act=False)

    def forward(self, q: th.Tensor, state: th.Tensor) -> th.Tensor:
        """Q_tot (B,) of per-agent values ``q`` (B, K) and ``state`` (B, S)."""
        b = q.shape[0]
        w1 = self.hyper_w1(state).abs().view(b, self.n_agents, self.hidden)
        h = nn.functional.elu(th.bmm(q[:, None, :], w1)[:, 0] + self.hyper_b1(state))
        w2 = self.hyper_w2(state).abs()
        return (h * w2).sum(-1) + self.hyper_v(state)[:, 0]


class QMixPolicy(BasePolicy):
    """Agent Q-network on the 19-d local observation, mixer and their target copies.

    ``predict`` is greedy per agent (decentralized execution); the mixer is used in
    training only.

    :param n_agents: agent slots per simulation (mixer input size)
    :param agent_hidden: Q-network hidden sizes
    :param mixing_hidden: mixer hidden size
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        action_space: gymnasium.spaces.Discrete,
        lr_schedule,
        n_agents: int = 1,
        agent_hidden: tuple[int, ...] = (128, 128),
        mixing_hidden: int = 64,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(action_space, gymnasium.spaces.Discrete):
            raise ValueError(
                "QMIX needs a discrete action space: use the env's action_mode='discrete' or "
                f"'yield', got {action_space}"
            )
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        self.n_agents, self.agent_hidden = n_agents, tuple(agent_hidden)
        self.mixing_hidden = mixing_hidden
        layout = layout_from_space(observation_space)
        self._local = ObservationLayout(1).local
        from sb3_corridor.algos.qmix.buffer import state_size

        state_dim = state_size(layout)
        n = int(action_space.n)
        self.q_net = mlp((LOCAL_FEATURES, *self.agent_hidden, n), last_act=False)
        self.q_net_target = mlp((LOCAL_FEATURES, *self.agent_hidden, n), last_act=False)
        self.mixer = QMixer(state_dim, n_agents, mixing_hidden)
        self.mixer_target = QMixer(state_dim, n_agents, mixing_hidden)
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.mixer_target.load_state_dict(self.mixer.state_dict())
        self.q_net_target.requires_grad_(False)
        self.mixer_target.requires_grad_(False)
        params = [*self.q_net.parameters(), *self.mixer.parameters()]
        self.optimizer = self.optimizer_class(params, lr=lr_schedule(1), **self.optimizer_kwargs)

    def q_values(self, local: th.Tensor, target: bool = False) -> th.Tensor:
        """Per-agent Q-values (..., n_actions) of local observations (..., 19)."""
        return (self.q_net_target if target else self.q_net)(local)

    def forward(self, obs: th.Tensor, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: th.Tensor, deterministic: bool = True) -> th.Tensor:
        return self.q_values(observation[:, self._local]).argmax(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_agents=self.n_agents,
            agent_hidden=self.agent_hidden,
            mixing_hidden=self.mixing_hidden,
            lr_schedule=self._dummy_schedule,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        self.q_net.train(mode)
        self.mixer.train(mode)
        self.training = mode
