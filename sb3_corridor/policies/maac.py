"""``MAACPolicy``: the MAAC / DQJL baseline's recurrent actor and centralized critic.

Paper Appendix C: actor = 19-d local observation -> [64, 128] ReLU -> LSTM 128 -> binary
yield / no-yield distribution; critic = all agents' observations -> [256, 256, 512]
ReLU -> V. The critic here reads the global state every slot's observation carries
(``policies.features.CriticStateExtractor``), a fixed-size view of all vehicles, instead
of a concatenation of a varying number of agents' vectors.

Built on sb3-contrib's ``RecurrentActorCriticPolicy`` (its LSTM state handling, sequence
padding and ``predict(obs, state, episode_start)``); only the critic path is replaced: the
contrib policy's value features come from a copy of the actor's extractor plus one linear
layer, which would not be a centralized critic. What this adds for a fair baseline:

* ``action_mode`` (default ``committed-yield``): the env mode the policy is built for; a
  yield is a committed maneuver, asked only of CVs that can matter (``envs.actions``).
  ``yield`` is the fresh 0.5 s choice of models trained before;
* an **agent-aware critic** (``agent_aware_critic``): the global state ‖ the slot's local
  observation, decision flag and held yield, so slots of one step get their own values;
* **value normalisation** (``value_norm``, updated by ``MAAC``) and V = 0 for inactive
  slots (their return has ended, see ``policies.corridor_policy``);
* two optimizer param groups, actor then critic, which ``MAAC`` clips separately.

Models saved before these options (no ``value_norm`` in their weights) are recognised
on load and rebuilt as they were (``yield`` mode, pooled global state critic).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import torch
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn

from sb3_corridor.envs.actions import ACTION_TYPES
from sb3_corridor.nn.value_norm import ValueNormalizer
from sb3_corridor.policies.features import CriticStateExtractor, LocalMLPExtractor

YIELD_MODES = tuple(n for n in ACTION_TYPES if n in ("yield", "committed-yield"))


class MaskedValueHead(nn.Linear):
    """V = denormalise(linear(h)) x active, reading ``active`` from the last feature column
    (``CriticStateExtractor(append_active=True)``); an ``nn.Linear`` so its weights keep
    the plain value head's names."""

    def __init__(self, in_features: int, value_norm: ValueNormalizer) -> None:
        super().__init__(in_features, 1)
        self._norm = [value_norm]  # not a submodule: the policy owns it

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        h, active = latent[:, :-1], latent[:, -1:]
        return self._norm[0].denormalize(super().forward(h)) * (active > 0.5).to(h.dtype)


class MAACPolicy(RecurrentActorCriticPolicy):
    """Recurrent decentralized actor + feed-forward centralized critic (MAAC baseline).

    :param actor_hidden: actor layers before the LSTM
    :param lstm_hidden_size: LSTM units
    :param critic_hidden: critic layers on the global state
    :param action_mode: ``committed-yield`` or ``yield`` (the env mode it acts in)
    :param agent_aware_critic: the critic also reads the slot's own fields
    :param kwargs: everything ``RecurrentActorCriticPolicy`` takes (its extractor / LSTM
        sharing options are fixed here)
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        action_space: gymnasium.spaces.Discrete,
        lr_schedule,
        actor_hidden: tuple[int, ...] = (64, 128),
        lstm_hidden_size: int = 128,
        critic_hidden: tuple[int, ...] = (256, 256, 512),
        action_mode: str = "committed-yield",
        agent_aware_critic: bool = True,
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, gymnasium.spaces.Discrete):
            raise ValueError(
                "MAACPolicy needs a discrete action space: use the env's action_mode="
                f"'committed-yield' or 'yield' (binary yield / no-yield), got {action_space}"
            )
        if action_mode not in YIELD_MODES:
            raise ValueError(f"action_mode must be one of {YIELD_MODES}, got {action_mode!r}")
        self.actor_hidden = tuple(actor_hidden)
        self.critic_hidden = tuple(critic_hidden)
        self.action_mode = action_mode
        self.agent_aware_critic = bool(agent_aware_critic)
        for fixed in (
            "features_extractor_class",
            "share_features_extractor",
            "shared_lstm",
            "enable_critic_lstm",
        ):
            kwargs.pop(fixed, None)
        kwargs.setdefault("net_arch", {"pi": [], "vf": []})
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            lstm_hidden_size=lstm_hidden_size,
            features_extractor_class=LocalMLPExtractor,
            features_extractor_kwargs={"hidden": self.actor_hidden},
            share_features_extractor=False,
            shared_lstm=False,
            enable_critic_lstm=False,
            **kwargs,
        )
        self.value_norm = ValueNormalizer()  # identity until MAAC updates it
        self._lr0 = lr_schedule(1)
        self._build_critic()

    def _build_critic(self, one_group: bool = False) -> None:
        """The centralized critic (global state [‖ own fields] -> critic_hidden -> V) and
        the optimizer's two param groups, actor then critic (``one_group``: all
        parameters in one, as models saved before had it)."""
        device = self.action_net.weight.device
        self.vf_features_extractor = CriticStateExtractor(
            self.observation_space, self.critic_hidden, agent_aware=self.agent_aware_critic
        ).to(device)
        self.critic = nn.Identity()
        self.value_net = MaskedValueHead(self.critic_hidden[-1], self.value_norm).to(device)
        critic = {
            id(p) for m in (self.vf_features_extractor, self.value_net) for p in m.parameters()
        }
        groups = [
            {"params": [p for p in self.parameters() if id(p) not in critic], "lr_scale": 1.0},
            {"params": [p for p in self.parameters() if id(p) in critic], "lr_scale": 1.0},
        ]
        if one_group:
            groups = [{"params": list(self.parameters()), "lr_scale": 1.0}]
        self.optimizer = self.optimizer_class(groups, lr=self._lr0, **self.optimizer_kwargs)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """PyTorch's, recognising models saved before the options above (no
        ``value_norm`` in their weights): they get their old critic and ``yield`` mode."""
        if "value_norm.mean" not in state_dict:
            self.action_mode, self.agent_aware_critic = "yield", False
            self._build_critic(one_group=True)
            state_dict = {**state_dict, **{f"value_norm.{k}": v for k, v in
                                           self.value_norm.state_dict().items()}}  # fmt: skip
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for fixed in (
            "features_extractor_class",
            "features_extractor_kwargs",
            "share_features_extractor",
            "shared_lstm",
            "enable_critic_lstm",
        ):
            data.pop(fixed, None)
        data.update(
            actor_hidden=self.actor_hidden,
            critic_hidden=self.critic_hidden,
            lstm_hidden_size=self.lstm_output_dim,
            action_mode=self.action_mode,
            agent_aware_critic=self.agent_aware_critic,
        )
        return data
