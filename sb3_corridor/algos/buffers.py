"""A rollout buffer whose minibatches keep the agent slots of one env step together.

All slots of one env step share their global graph, and the policy runs the planner and
the critic once per distinct graph in a batch (``policies.dedup``). SB3's buffer shuffles
single rows, so a minibatch rarely holds two slots of the same step; this buffer shuffles
*groups* (one env copy at one step = ``group_size`` consecutive vector entries) instead.
Minibatches hold whole groups (``batch_size`` is rounded to a multiple of ``group_size``).

With ``active_index`` set, rows of inactive agent slots are dropped from the minibatches
altogether (for algorithms whose loss has no mask of its own, e.g. sb3-contrib's TRPO).

With ``value_fn`` set, the buffer's values are replaced by ``value_fn(observations)``
before returns and advantages are computed: the values of a whole rollout in one batched
call instead of one critic call per env step (MAPPO sets it while it collects).
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.type_aliases import RolloutBufferSamples


class GroupedRolloutBuffer(RolloutBuffer):
    """:class:`RolloutBuffer` with group-preserving minibatches.

    :param group_size: vector entries per env copy (agent slots); 1 behaves like SB3's
    :param active_index: observation column of the ``active`` flag; drop inactive rows
        (``None``: keep every row)
    """

    def __init__(
        self, *args: Any, group_size: int = 1, active_index: int | None = None, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        if self.n_envs % group_size:
            raise ValueError(f"n_envs={self.n_envs} is not a multiple of group_size={group_size}")
        self.group_size = group_size
        self.active_index = active_index
        self.value_fn: Callable[[np.ndarray], np.ndarray] | None = None

    def compute_returns_and_advantage(self, last_values, dones: np.ndarray) -> None:
        if self.value_fn is not None:
            self.values = self.value_fn(self.observations).reshape(self.values.shape)
        super().compute_returns_and_advantage(last_values, dones)

    def get(self, batch_size: int | None = None) -> Generator[RolloutBufferSamples, None, None]:
        assert self.full, ""
        if not self.generator_ready:  # SB3's flattening: (steps, envs, ...) -> (envs * steps, ...)
            for name in ("observations", "actions", "values", "log_probs", "advantages", "returns"):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            self.generator_ready = True
        g, steps = self.group_size, self.buffer_size
        copies = self.n_envs // g
        # flattened row of (entry e, step t) is e * steps + t; group (copy c, step t)
        # holds entries c * g .. c * g + g - 1
        groups = np.random.permutation(copies * steps)
        c, t = np.divmod(groups, steps)
        rows = ((c[:, None] * g + np.arange(g)[None, :]) * steps + t[:, None]).reshape(-1)
        if self.active_index is not None:
            rows = rows[self.observations[rows, self.active_index] > 0.5]
        total = rows.shape[0]
        # None: everything in one batch (sb3-contrib's TRPO relies on a single batch)
        batch_size = total if batch_size is None else max(g, batch_size // g * g)
        for start in range(0, total, batch_size):
            yield self._get_samples(rows[start : start + batch_size])
