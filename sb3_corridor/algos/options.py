"""The platoon's corridor draw as an option, credited with the team's return to the episode's end.

Why (``reports/findings.md``, "Seeds that stop"; issue 40, cause 2): with
``corridor_commit`` the CVs draw their corridor lane once, at their first decision knowing
the EMV (t = 2.5 s on ``congested``), and hold it for the approach. Trained as one term of
each CV row's joint log-probability, the draw gets that row's per-step GAE advantage
(gamma * lambda = 0.94: a ~17-step horizon), while what the side is worth shows when the
EMV passes, 40-80 steps later: the signal reaches the draw attenuated ~50-fold, and which
side a seed ends on was a coin.

Here each draw is an *option* (the semi-MDP view: one decision held over many steps):

* its rows are the CVs that drew at that env step (``CorridorPolicy.corridor_draws``),
  their observations, drawn lanes and the log-probabilities they were drawn with;
* a draw whose CVs all draw again before the episode ends is dropped (on ``congested`` the
  open draw at t = 0, before any CV knows the EMV, redrawn 2.5 s later when each commits):
  what it held lasted until the redraw, and its return to the episode's end would credit
  it with the redraw's choice, an independent draw of the same head (noise of the
  gradient's size);
* its return is the team's from the draw to the episode's end: per step the mean reward
  of the env copy's active slots (the mean, not the sum: the sum grows with the number of
  CVs, which the CV rate of the curriculum triples, and would drown the side's effect),
  discounted by ``gamma`` per step, summed across rollouts (an episode of the quick preset
  spans 2-4 of them);
* completed options wait in a first-in-first-out buffer of ``size``: ~1 episode ends per
  rollout of the quick preset, too few to update on alone. MAPPO trains the corridor head
  on them with a PPO clip against the log-probability each was drawn with (an option
  drawn several updates ago whose ratio has left the clip band stops pulling), and the
  policy's ``option_value`` head as their baseline (``MAPPO._option_loss``).

SB3's rollout buffer has no notion of an option spanning rollouts, hence this class. It is
not saved with the model: a resumed run starts with an empty one.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class Option:
    """One corridor draw: its rows (k CVs) and its team return so far."""

    rows: np.ndarray  # (k,) vector entries (slots) that drew
    obs: np.ndarray  # (k, obs_dim)
    lanes: np.ndarray  # (k,) drawn corridor lanes
    log_prob: np.ndarray  # (k,) their log-probabilities when drawn
    ret: float = 0.0
    discount: float = 1.0


@dataclass
class OptionBatch:
    """Completed options as flat rows: ``index`` maps each row to its option."""

    obs: np.ndarray  # (R, obs_dim)
    lanes: np.ndarray  # (R,)
    log_prob: np.ndarray  # (R,)
    index: np.ndarray  # (R,) option of each row, 0 .. n - 1
    returns: np.ndarray  # (n,)


class OptionBuffer:
    """Corridor draws followed across rollouts until their episode ends.

    :param group_size: agent slots per env copy (consecutive vector entries)
    :param gamma: per-step discount of an option's return
    :param size: completed options kept (the oldest leave first)
    """

    def __init__(self, group_size: int, gamma: float, size: int) -> None:
        if size < 1:
            raise ValueError(f"option buffer size must be >= 1, got {size!r}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"option gamma must be in (0, 1], got {gamma!r}")
        self.group_size, self.gamma = group_size, float(gamma)
        self.pending: dict[int, list[Option]] = {}
        self.completed: deque[Option] = deque(maxlen=size)
        self.added = 0  # options completed since the start
        self.dropped = 0  # options redrawn by the same CVs before their episode's end

    def add_rollout(
        self,
        observations: np.ndarray,
        rewards: np.ndarray,
        episode_starts: np.ndarray,
        draws: np.ndarray,
        lanes: np.ndarray,
        log_prob: np.ndarray,
        opened: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Follow one rollout (arrays (steps, entries, ...) in SB3's buffer layout).

        :param observations: (steps, entries, obs_dim)
        :param rewards: (steps, entries) per-slot rewards
        :param episode_starts: (steps, entries): the observation is an episode's first
        :param draws: (steps, entries) bool: the row drew its corridor lane
        :param lanes: (steps, entries) the lanes in the actions
        :param log_prob: (steps, entries) the corridor log-probability of those lanes
        :param opened: (steps, entries) bool: the row's corridor lane was open (drawn), whether
            or not the draw counts
        :param active: (steps, entries) bool: the slot holds a CV
        """
        steps, entries = rewards.shape
        g = self.group_size
        copies = entries // g
        n_active = active.reshape(steps, copies, g).sum(-1)
        team = rewards.reshape(steps, copies, g).sum(-1) / np.maximum(n_active, 1)
        starts = episode_starts.reshape(steps, copies, g).max(-1) > 0.5
        for t in range(steps):
            for c in range(copies):
                if starts[t, c]:  # the episode of this copy ended at the step before
                    self._complete(c)
                part = slice(c * g, (c + 1) * g)
                if opened[t, part].any():
                    self._redrawn(c, c * g + np.nonzero(opened[t, part])[0])
                rows = c * g + np.nonzero(draws[t, part])[0]
                if rows.size:
                    drawn = Option(rows, observations[t, rows], lanes[t, rows], log_prob[t, rows])
                    self.pending.setdefault(c, []).append(drawn)
                for option in self.pending.get(c, ()):
                    option.ret += option.discount * float(team[t, c])
                    option.discount *= self.gamma

    def _redrawn(self, copy: int, rows: np.ndarray) -> None:
        """Drop the pending options of ``copy`` whose CVs all draw again now."""
        pending = self.pending.get(copy, [])
        keep = [o for o in pending if not np.isin(o.rows, rows).all()]
        self.dropped += len(pending) - len(keep)
        self.pending[copy] = keep

    def _complete(self, copy: int) -> None:
        done = self.pending.pop(copy, [])
        self.completed.extend(done)
        self.added += len(done)

    def __len__(self) -> int:
        return len(self.completed)

    def batch(self) -> OptionBatch:
        """Every completed option in the buffer, flattened to rows."""
        opts = list(self.completed)
        return OptionBatch(
            obs=np.concatenate([o.obs for o in opts]),
            lanes=np.concatenate([o.lanes for o in opts]),
            log_prob=np.concatenate([o.log_prob for o in opts]),
            index=np.concatenate([np.full(len(o.lanes), i) for i, o in enumerate(opts)]),
            returns=np.array([o.ret for o in opts], dtype=np.float32),
        )
