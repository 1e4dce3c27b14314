"""The one MLP builder every policy uses (Linear + activation per layer)."""

from __future__ import annotations

from torch import nn


def mlp(
    sizes: tuple[int, ...], act: type[nn.Module] = nn.ReLU, last_act: bool = True
) -> nn.Sequential:
    """Linear layers between consecutive ``sizes``, each followed by ``act`` (the last one
    only with ``last_act``)."""
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if last_act or k < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)
