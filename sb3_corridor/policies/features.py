"""Features extractors that read fields of the flat corridor observation."""

from __future__ import annotations

import gymnasium
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from sb3_corridor.envs.observation import LOCAL_FEATURES, NODE_FEATURES, ObservationLayout
from sb3_corridor.nn.mlp import mlp


class LocalObservationExtractor(BaseFeaturesExtractor):
    """Pass on only the paper's 19-d local observation (for MLP / MAAC / QMIX baselines).

    The slice position does not depend on ``max_vehicles`` (``local`` comes right after
    ``active`` and ``ego_index``), so no argument is needed.

    :param observation_space: the flat corridor observation ``Box``
    """

    def __init__(self, observation_space: gymnasium.spaces.Box) -> None:
        super().__init__(observation_space, features_dim=LOCAL_FEATURES)
        self._slice = ObservationLayout(1).local

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations[:, self._slice]


class LocalMLPExtractor(BaseFeaturesExtractor):
    """An MLP on the 19-d local observation (the MAAC actor's layers before its LSTM).

    :param observation_space: the flat corridor observation ``Box``
    :param hidden: hidden layer sizes (ReLU); the last one is ``features_dim``
    """

    def __init__(
        self, observation_space: gymnasium.spaces.Box, hidden: tuple[int, ...] = (64, 128)
    ) -> None:
        super().__init__(observation_space, features_dim=hidden[-1])
        self._slice = ObservationLayout(1).local
        self.net = mlp((LOCAL_FEATURES, *hidden))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.net(observations[:, self._slice])


class GlobalStateExtractor(BaseFeaturesExtractor):
    """The global state every slot's observation carries: node features ‖ vehicle mask.

    A fixed-size view of all vehicles (the "concatenated observations of all agents" of
    a centralized critic, for any number of agents), then an MLP.

    :param observation_space: the flat corridor observation ``Box``
    :param hidden: hidden layer sizes (ReLU); the last one is ``features_dim``
    """

    def __init__(
        self, observation_space: gymnasium.spaces.Box, hidden: tuple[int, ...] = (256, 256, 512)
    ) -> None:
        from sb3_corridor.policies.corridor_policy import layout_from_space

        super().__init__(observation_space, features_dim=hidden[-1])
        self.layout = layout_from_space(observation_space)
        m = self.layout.max_vehicles
        self.net = mlp((m * (NODE_FEATURES + 1), *hidden))

    def state(self, observations: torch.Tensor) -> torch.Tensor:
        """(B, M * 9) global state rows of a batch of observations."""
        lay = self.layout
        return torch.cat([observations[:, lay.nodes], observations[:, lay.mask]], dim=1)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.net(self.state(observations))


class CriticStateExtractor(GlobalStateExtractor):
    """The MAAC critic's input: the global state, optionally the slot's own fields, then an
    MLP; the slot's ``active`` flag is appended as a last, untouched column (for
    ``policies.maac.MaskedValueHead``).

    :param observation_space: the flat corridor observation ``Box``
    :param hidden: hidden layer sizes (ReLU)
    :param agent_aware: also read the slot's 19-d local observation, ``decision`` flag and
        held yield (``strategy``), so the slots of one step get their own values
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        hidden: tuple[int, ...] = (256, 256, 512),
        agent_aware: bool = True,
    ) -> None:
        super().__init__(observation_space, hidden)
        self.agent_aware = agent_aware
        m = self.layout.max_vehicles
        own = LOCAL_FEATURES + 2 if agent_aware else 0
        self.net = mlp((m * (NODE_FEATURES + 1) + own, *hidden))
        self._features_dim = hidden[-1] + 1

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        lay = self.layout
        parts = [self.state(observations)]
        if self.agent_aware:
            parts += [observations[:, lay.local], observations[:, lay.decision],
                      observations[:, lay.strategy]]  # fmt: skip
        return torch.cat([self.net(torch.cat(parts, 1)), observations[:, lay.active]], 1)
