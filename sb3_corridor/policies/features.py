"""Features extractors that read fields of the flat corridor observation."""

from __future__ import annotations

import gymnasium
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from sb3_corridor.envs.observation import LOCAL_FEATURES, ObservationLayout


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
