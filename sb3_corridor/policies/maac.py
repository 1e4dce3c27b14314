"""``MAACPolicy``: the MAAC / DQJL baseline's recurrent actor and centralized critic.

Paper Appendix C: actor = 19-d local observation -> [64, 128] ReLU -> LSTM 128 -> binary
yield / no-yield distribution (env ``action_mode="yield"``); critic = all agents'
observations -> [256, 256, 512] ReLU -> V. The critic here reads the global state every
slot's observation carries (``policies.features.GlobalStateExtractor``), a fixed-size
view of all vehicles, instead of a concatenation of a varying number of agents' vectors.

Built on sb3-contrib's ``RecurrentActorCriticPolicy`` (its LSTM state handling, sequence
padding and ``predict(obs, state, episode_start)``); only the critic path is replaced: the
contrib policy's value features come from a copy of the actor's extractor plus one linear
layer, which would not be a centralized critic.
"""

from __future__ import annotations

from typing import Any

import gymnasium
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn

from sb3_corridor.policies.features import GlobalStateExtractor, LocalMLPExtractor


class MAACPolicy(RecurrentActorCriticPolicy):
    """Recurrent decentralized actor + feed-forward centralized critic (MAAC baseline).

    :param actor_hidden: actor layers before the LSTM
    :param lstm_hidden_size: LSTM units
    :param critic_hidden: critic layers on the global state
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
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, gymnasium.spaces.Discrete):
            raise ValueError(
                "MAACPolicy needs a discrete action space: use the env's action_mode='yield' "
                f"(binary yield / no-yield), got {action_space}"
            )
        self.actor_hidden = tuple(actor_hidden)
        self.critic_hidden = tuple(critic_hidden)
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
        # the centralized critic: global state -> critic_hidden -> V
        self.vf_features_extractor = GlobalStateExtractor(observation_space, self.critic_hidden)
        self.critic = nn.Identity()
        self.value_net = nn.Linear(self.critic_hidden[-1], 1)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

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
        )
        return data
