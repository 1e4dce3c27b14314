"""Replay of *joint* transitions for QMIX: all agent slots of one simulation at one step.

SB3's ``ReplayBuffer`` stores and samples single vector entries (here: single agent
slots), with each slot's full observation (~400 floats, mostly the global graph that every
slot repeats). QMIX needs whole joint transitions (every agent's local observation and
action, the global state, the team reward), so this buffer regroups the ``group_size``
consecutive entries of one simulation and stores only what QMIX reads: per slot the 19-d
local observation, action and ``active`` flag; per simulation the global state once, the
team reward, ``done`` and the time-limit flag. It keeps SB3's ``add`` / ``sample``
interface, so ``OffPolicyAlgorithm``'s rollout collection feeds it unchanged.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer

from sb3_corridor.envs.observation import LOCAL_FEATURES, NODE_FEATURES
from sb3_corridor.policies.corridor_policy import layout_from_space


class QMixSamples(NamedTuple):
    """A batch of joint transitions (B sampled simulation steps, K agent slots)."""

    local: th.Tensor  # (B, K, 19)
    actions: th.Tensor  # (B, K) long
    active: th.Tensor  # (B, K) float
    state: th.Tensor  # (B, S)
    rewards: th.Tensor  # (B,)
    dones: th.Tensor  # (B,) 1.0 where the episode terminated (not time-limit truncated)
    next_local: th.Tensor
    next_active: th.Tensor
    next_state: th.Tensor


def state_size(layout) -> int:
    """Size of the mixer's global state: normalised node features ‖ vehicle mask."""
    return layout.max_vehicles * (NODE_FEATURES + 1)


def split_groups(obs: np.ndarray, group_size: int, layout) -> tuple[np.ndarray, ...]:
    """(local (G, K, 19), active (G, K), state (G, S), first active slot (G,), any active
    (G,)) of flat slot observations (G*K, size).

    The global state (normalised node features ‖ mask; the raw metre / m/s columns are
    left out) is taken from a slot that is active (all active slots carry the same one;
    inactive slots are all zeros); zeros when no slot is active.
    """
    grouped = obs.reshape(-1, group_size, obs.shape[-1])
    active = grouped[:, :, layout.active.start] > 0.5
    first = active.argmax(1)
    row = grouped[np.arange(grouped.shape[0]), first]
    shared = np.concatenate([row[:, layout.nodes], row[:, layout.mask]], axis=1)
    anyone = active.any(1)
    state = np.where(anyone[:, None], shared, 0.0)
    return (
        grouped[:, :, layout.local],
        active.astype(np.float32),
        state.astype(np.float32),
        first,
        anyone,
    )


class QMixReplayBuffer(BaseBuffer):
    """Circular buffer of joint transitions; ``buffer_size`` counts agent-steps, as SB3's.

    :param group_size: vector entries (agent slots) per simulation
    :param handle_timeout_termination: time-limit truncations are not terminal (bootstrap)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Box,
        action_space: spaces.Discrete,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        group_size: int = 1,
    ) -> None:
        if n_envs % group_size:
            raise ValueError(f"n_envs={n_envs} is not a multiple of group_size={group_size}")
        self.group_size = group_size
        self.n_groups = n_envs // group_size
        # like SB3's, ``buffer_size`` counts vector entries (agent-steps): positions hold
        # one vector step = ``n_groups`` joint transitions
        super().__init__(
            max(buffer_size // n_envs, 1), observation_space, action_space, device, n_envs
        )
        self.layout = layout_from_space(observation_space)
        self.handle_timeout_termination = handle_timeout_termination
        n, g, k = self.buffer_size, self.n_groups, group_size
        s = state_size(self.layout)
        self.local = np.zeros((n, g, k, LOCAL_FEATURES), np.float32)
        self.next_local = np.zeros_like(self.local)
        self.active = np.zeros((n, g, k), np.float32)
        self.next_active = np.zeros_like(self.active)
        self.state = np.zeros((n, g, s), np.float32)
        self.next_state = np.zeros_like(self.state)
        self.acts = np.zeros((n, g, k), np.int64)
        self.rewards = np.zeros((n, g), np.float32)
        self.dones = np.zeros((n, g), np.float32)
        self.timeouts = np.zeros((n, g), np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one vector step (n_envs slot entries = n_groups joint transitions)."""
        k, p = self.group_size, self.pos
        # the team reward is paid to every slot that acted on the step (active before it,
        # 0 to the others): read it from one of them (0 when none did: nobody is paid)
        self.local[p], self.active[p], self.state[p], first, anyone = split_groups(
            obs, k, self.layout
        )
        self.next_local[p], self.next_active[p], self.next_state[p], _, _ = split_groups(
            next_obs, k, self.layout
        )
        self.acts[p] = np.asarray(action).reshape(self.n_groups, k)
        grouped_reward = np.asarray(reward, np.float32).reshape(self.n_groups, k)
        team = grouped_reward[np.arange(self.n_groups), first]
        self.rewards[p] = np.where(anyone, team, 0.0)
        self.dones[p] = np.asarray(done, np.float32).reshape(self.n_groups, k).max(1)
        if self.handle_timeout_termination:
            trunc = np.array([bool(i.get("TimeLimit.truncated", False)) for i in infos])
            self.timeouts[p] = trunc.reshape(self.n_groups, k).any(1)
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full, self.pos = True, 0

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> QMixSamples:
        groups = np.random.randint(0, self.n_groups, size=len(batch_inds))
        ix = (batch_inds, groups)
        t = self.to_torch
        return QMixSamples(
            local=t(self.local[ix]),
            actions=th.as_tensor(self.acts[ix], device=self.device),
            active=t(self.active[ix]),
            state=t(self.state[ix]),
            rewards=t(self.rewards[ix]),
            dones=t(self.dones[ix] * (1.0 - self.timeouts[ix])),
            next_local=t(self.next_local[ix]),
            next_active=t(self.next_active[ix]),
            next_state=t(self.next_state[ix]),
        )

    ARRAYS = ("local", "next_local", "active", "next_active", "state", "next_state")
    ARRAYS += ("acts", "rewards", "dones", "timeouts")

    def save_arrays(self, path) -> None:
        """Write the buffer as plain arrays (``.npz``: loading it runs no code, unlike
        SB3's pickled buffer)."""
        with open(path, "wb") as fh:
            np.savez(
                fh,
                pos=self.pos,
                full=self.full,
                **{name: getattr(self, name) for name in self.ARRAYS},
            )

    def load_arrays(self, path) -> None:
        """Fill this buffer from ``save_arrays``' file (``ValueError`` if it does not fit)."""
        with np.load(path, allow_pickle=False) as data:
            for name in self.ARRAYS:
                saved, mine = data[name], getattr(self, name)
                if saved.shape != mine.shape or saved.dtype != mine.dtype:
                    raise ValueError(
                        f"replay buffer {path}: {name} is {saved.shape} {saved.dtype}, "
                        f"this model's is {mine.shape} {mine.dtype}"
                    )
                mine[...] = saved
            self.pos, self.full = int(data["pos"]), bool(data["full"])
