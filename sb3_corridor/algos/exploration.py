"""One uniform number per env copy and episode: the strategy draws of a platoon that
explores together (``CorridorPolicy``'s ``strategy_noise: episode``).

Why (``reports/findings.md``, "Two equilibria of the strategy head"): a corridor pays only
when the CVs ahead of the EMV all yield; drawn independently, a lone CV's yield among
accelerating ones changes nothing the EMV meets, so the per-row advantage of a platoon
that mostly accelerates says accelerate, and of one that mostly yields, yield. Drawn by
the inverse CDF of one number per episode, the CVs of an episode choose alike at every
decision (as far as their probabilities agree), so the rollout holds whole-platoon
yields and whole-platoon accelerations, and their advantages tell them apart. Each row's
marginal stays its categorical: PPO's ratios and the entropy are unchanged.

SB3's rollout loop has no hook for per-episode sampling state, hence this class: MAPPO
hands it to the policy during ``collect_rollouts`` (the episode starts SB3 keeps,
``_last_episode_starts``, mark where a copy's number is drawn again). Not saved: a
resumed run draws fresh numbers (its episodes restart too).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch


class EpisodeUniforms:
    """Uniform numbers of a vector env's entries, one per env copy, drawn again at each
    episode start of the copy (with torch's generator: SB3's seed fixes them).

    :param entries: vector entries (env copies x agent slots, consecutive per copy)
    :param group_size: agent slots per env copy
    :param episode_starts: ``() -> (entries,)`` whether each entry's current observation
        is its episode's first (SB3's ``_last_episode_starts``)
    """

    def __init__(
        self, entries: int, group_size: int, episode_starts: Callable[[], np.ndarray]
    ) -> None:
        if group_size < 1 or entries % group_size:
            raise ValueError(f"{entries} entries are not copies of {group_size} slots")
        self.group_size, self.episode_starts = group_size, episode_starts
        self.numbers = torch.rand(entries // group_size)

    def __call__(self) -> torch.Tensor:
        """(entries,) each entry's number; copies whose episode starts now draw anew."""
        starts = np.asarray(self.episode_starts(), dtype=bool).reshape(-1, self.group_size)
        fresh = torch.as_tensor(starts.any(1))
        if bool(fresh.any()):
            self.numbers[fresh] = torch.rand(int(fresh.sum()))
        return self.numbers.repeat_interleave(self.group_size)
