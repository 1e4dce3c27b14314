"""Find identical rows in a batch, so shared computations run once per distinct row.

All agent slots of one env step carry the same global part of the observation, so the
planner's and the critic's graph encoders only need to run once per *distinct* global
graph. Rows are hashed exactly (their float bits times random odd 64-bit integers,
summed with wrap-around), grouped by hash, and the grouping is verified with an exact
comparison; on a (never observed) collision the batch is simply not deduplicated.
"""

from __future__ import annotations

import torch

_MULTIPLIERS: dict[tuple[int, torch.device], torch.Tensor] = {}


def _multipliers(width: int, device: torch.device) -> torch.Tensor:
    key = (width, device)
    if key not in _MULTIPLIERS:
        gen = torch.Generator().manual_seed(12345)
        m = torch.randint(1, 2**62, (width,), generator=gen, dtype=torch.int64) | 1
        _MULTIPLIERS[key] = m.to(device)
    return _MULTIPLIERS[key]


def unique_rows(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(rows, inverse)`` with ``x == rows[inverse]`` and ``rows`` the distinct rows of ``x``.

    :param x: (B, S) float32 tensor
    :return: (U, S) distinct rows and (B,) long index of each input row's group
    """
    b = x.shape[0]
    if b <= 1:
        return x, torch.zeros(b, dtype=torch.long, device=x.device)
    bits = x.contiguous().view(torch.int32).to(torch.int64)
    h = (bits * _multipliers(x.shape[1], x.device)).sum(dim=1)
    keys, inverse = torch.unique(h, return_inverse=True)
    first = torch.full((keys.shape[0],), b, dtype=torch.long, device=x.device)
    first.scatter_reduce_(0, inverse, torch.arange(b, device=x.device), reduce="amin")
    rows = x[first]
    if not torch.equal(rows[inverse], x):  # hash collision: give up deduplicating
        return x, torch.arange(b, device=x.device)
    return rows, inverse
