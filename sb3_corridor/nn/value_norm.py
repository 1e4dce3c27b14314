"""Running normalisation of value targets (MAPPO's ``ValueNorm``), as a module.

The critic predicts in normalised units; :meth:`ValueNormalizer.denormalize` maps its
output back to returns, so the rest of SB3 (GAE, logging) sees real values. The running
statistics are buffers of the policy, saved and loaded with it.
"""

from __future__ import annotations

import torch
from torch import nn


class ValueNormalizer(nn.Module):
    """Running mean / variance of returns (parallel Welford update).

    :param epsilon: initial pseudo-count (keeps the first update well defined)
    """

    def __init__(self, epsilon: float = 1e-4) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(()))
        self.register_buffer("var", torch.ones(()))
        self.register_buffer("count", torch.tensor(float(epsilon)))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch of returns into the statistics."""
        x = x.detach().flatten().to(self.mean.dtype)
        if x.numel() == 0:
            return
        b_mean, b_var, b_n = x.mean(), x.var(unbiased=False), float(x.numel())
        delta = b_mean - self.mean
        total = self.count + b_n
        self.mean += delta * b_n / total
        m2 = self.var * self.count + b_var * b_n + delta.square() * self.count * b_n / total
        self.var.copy_((m2 / total).clamp_min(1e-8))
        self.count.copy_(total)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.var.sqrt()

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.var.sqrt() + self.mean

    def extra_repr(self) -> str:
        return f"mean={float(self.mean):.3f}, std={float(self.var.sqrt()):.3f}"
