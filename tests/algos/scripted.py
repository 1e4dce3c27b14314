"""A scripted ``VecEnv`` of corridor observations, for algorithm tests without SUMO.

One simulation with ``slots`` agent slots: every step's observations, rewards and dones
are fixed in advance, so a test can hand-compute what an algorithm should make of them.
Observations have the corridor layout (``envs.observation``) with random vehicle rows,
so the graph policies run on them as on real ones.
"""

from __future__ import annotations

import copy

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv

from sb3_corridor.envs.actions import action_type
from sb3_corridor.envs.observation import ObservationLayout


def corridor_obs(
    layout: ObservationLayout,
    active: np.ndarray,
    rng: np.random.Generator,
    vehicles: int = 3,
    exited: np.ndarray | None = None,
) -> np.ndarray:
    """One step's observations (slots, size): slot k is ego row k + 1; inactive slots zero,
    except ``exited`` ones (``exited_slots: team``): ego index -1 and the global fields."""
    slots = len(active)
    m = layout.max_vehicles
    nodes = rng.uniform(0, 1, (m, 8)).astype(np.float32)
    raw = np.zeros((m, 5), np.float32)
    raw[:, 0] = np.sort(rng.uniform(0, 200, m))  # x
    raw[:, 1] = rng.uniform(0, 7, m)  # y
    raw[:, 2] = rng.uniform(0, 12, m)  # v
    raw[:, 3] = rng.integers(0, 2, m)  # lane
    raw[:, 4] = 5.0
    mask = (np.arange(m) < vehicles).astype(np.float32)
    nodes, raw = nodes * mask[:, None], raw * mask[:, None]
    obs = np.zeros((slots, layout.size), np.float32)
    for k in range(slots):
        if exited is not None and exited[k]:
            obs[k, layout.ego_index] = -1.0
            obs[k, layout.nodes] = nodes.reshape(-1)
            obs[k, layout.raw] = raw.reshape(-1)
            obs[k, layout.mask] = mask
        if not active[k]:
            continue
        obs[k, layout.active] = 1.0
        obs[k, layout.ego_index] = k + 1
        obs[k, layout.local] = rng.uniform(-1, 1, layout.local.stop - layout.local.start)
        obs[k, layout.nodes] = nodes.reshape(-1)
        obs[k, layout.raw] = raw.reshape(-1)
        obs[k, layout.mask] = mask
    return obs


class ScriptedVecEnv(VecEnv):
    """Replays ``active`` (T + 1, slots), ``rewards`` (T, slots), ``dones`` (T,) in a loop.

    Step t's observation has slots ``active[t]`` (and ``exited[t]``: slots of CVs that
    have left, valued by the critic, see ``corridor_obs``); after step t the env returns
    ``rewards[t]`` and, when ``dones[t]``, ends the episode (every slot ``done``) and
    returns the next step's observation as the first of a new episode, like SuperSuit.
    """

    def __init__(
        self,
        active: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        action_mode: str = "hierarchical",
        max_vehicles: int = 4,
        seed: int = 0,
        exited: np.ndarray | None = None,
        **layout_fields: bool,
    ) -> None:
        self.render_mode = None
        # layout_fields: a variant's observation fields (incident=True...), left at 0
        self.layout = ObservationLayout(max_vehicles, **layout_fields)
        self.active, self.rewards, self.dones = active, rewards, dones
        rng = np.random.default_rng(seed)
        exited = np.zeros_like(active) if exited is None else exited
        pairs = zip(active, exited, strict=True)
        self.frames = [corridor_obs(self.layout, a, rng, exited=e) for a, e in pairs]
        space = gymnasium.spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        super().__init__(active.shape[1], space, action_type(action_mode).space(2))
        self.slots_per_env = active.shape[1]
        self.t = 0

    def reset(self) -> np.ndarray:
        self.t = 0
        return self.frames[0].copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        t = self.t % len(self.rewards)
        self.t += 1
        rewards = self.rewards[t].astype(np.float32)
        done = bool(self.dones[t])
        obs = self.frames[(t + 1) % len(self.frames)].copy()
        infos = [{} for _ in range(self.num_envs)]
        if done:
            for k, info in enumerate(infos):
                info["terminal_observation"] = obs[k].copy()
        return obs, rewards, np.full(self.num_envs, done), infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * self.num_envs

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs

    def seed(self, seed=None):
        return [seed] * self.num_envs


def hand_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    last_values: np.ndarray,
    ends: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """GAE (T, slots) where ``ends[t, k]``: slot k's return ends with step t (terminal)."""
    adv = np.zeros_like(rewards)
    nxt_adv = np.zeros(rewards.shape[1])
    nxt_val = last_values
    for t in reversed(range(len(rewards))):
        keep = 1.0 - ends[t]
        delta = rewards[t] + gamma * nxt_val * keep - values[t]
        nxt_adv = delta + gamma * lam * keep * nxt_adv
        adv[t], nxt_val = nxt_adv, values[t]
    return adv


def train_from(model, state: dict, opt_state: dict, buffer, seed: int = 123) -> dict:
    """One ``model.train()`` from the given policy / optimizer state on a copy of
    ``buffer``, under fixed seeds; returns the policy's state dict after it."""
    model.policy.load_state_dict(state)
    model.policy.optimizer.load_state_dict(opt_state)
    model.rollout_buffer = copy.deepcopy(buffer)
    np.random.seed(seed)
    torch.manual_seed(seed)
    model.train()
    return {k: v.clone() for k, v in model.policy.state_dict().items()}
