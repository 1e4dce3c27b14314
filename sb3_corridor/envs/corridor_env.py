"""``CorridorParallelEnv``: the corridor scenario as a PettingZoo ``ParallelEnv``.

Agents are fixed *slots* ``cv_0 .. cv_{K-1}`` (K = ``EnvConfig.agent_slots``) because the
number of CVs varies between episodes and SuperSuit's vector conversion needs a fixed
agent set. Slot k holds the episode's k-th CV; a slot without a CV, or whose CV has left
the network, is *inactive*: zero observation, zero reward, actions ignored (see
``envs.observation`` for the ``active`` flag). All slots stay in ``agents`` until the
episode ends, and every slot receives the shared team reward.

Actions: ``Box([-4, -1], [4, 1])`` = [acceleration m/s^2, lane command] by default;
the other action modes (hierarchical plan + control, binary yield, a discrete grid) are
described in ``envs.actions``. See ``sim.simulation`` for how commands reach SUMO.

An episode terminates when the EMV's front leaves the segment and is truncated at
``time_limit``. The final ``info`` of every slot carries the episode metrics
(``envs.metrics``); they are also kept in :attr:`CorridorParallelEnv.last_episode_metrics`.
"""

from __future__ import annotations

import functools
import json
import os
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from sb3_corridor.envs.actions import (
    ACCEL_LIMIT,
    DISCRETE_MODES,
    STRATEGIES,
    discrete_commands,
    make_action_space,
)
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import LocalView, Maneuvers
from sb3_corridor.envs.metrics import EpisodeMetrics
from sb3_corridor.envs.observation import ObservationEncoder
from sb3_corridor.envs.reward import reward_terms, step_statistics, team_reward
from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.scenario import EpisodeSpec, sample_episode
from sb3_corridor.sim.simulation import CorridorSimulation, Snapshot

_NO_ACTION = (np.nan,) * 4


class CorridorParallelEnv(ParallelEnv):
    """Connected vehicles opening a corridor for an emergency vehicle, on real SUMO.

    :param config: an :class:`EnvConfig`; keyword arguments (scenario or env fields, flat)
        override it, e.g. ``CorridorParallelEnv(vehicles="12-18", cv_rate=0.67)``
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "corridor_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no renderer yet), got {render_mode!r}")
        base = config or EnvConfig()
        self.config = base.replace(**kwargs) if kwargs else base
        self.render_mode = render_mode
        n = self.config.agent_slots
        self.possible_agents = [f"cv_{k}" for k in range(n)]
        self.agents: list[str] = []
        self._encoder = ObservationEncoder(
            self.config.scenario, self.config.max_vehicles, accel_scale=ACCEL_LIMIT
        )
        self._sim: CorridorSimulation | None = None
        self._rng: np.random.Generator | None = None
        self._spec: EpisodeSpec | None = None
        self._state = np.zeros(self._encoder.layout.state_size, dtype=np.float32)
        self._metrics: EpisodeMetrics | None = None
        self.last_episode_metrics: dict[str, Any] | None = None
        self._action_space = make_action_space(self.config.action_mode, self.config.scenario.lanes)
        self._hierarchical = self.config.action_mode == "hierarchical"
        self._discrete = self.config.action_mode in DISCRETE_MODES
        self._maneuvers = Maneuvers(normal_speed=self.config.reward_constants.normal_speed)
        self._last_obs = np.zeros((n, self._encoder.layout.size), dtype=np.float32)
        self._t = 0  # env steps taken in this episode
        self._sampling = self.config.scenario
        self._schedule_mtime: int | None = None
        self._strategy = np.zeros(n)
        self._corridor = np.zeros(n)
        size = self._encoder.layout.size
        self._obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        self.state_space = gymnasium.spaces.Box(
            -np.inf, np.inf, (self._encoder.layout.state_size,), dtype=np.float32
        )

    # --------------------------------------------------------------- spaces
    @functools.cache  # noqa: B019 - spaces are per-env constants
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._action_space

    @property
    def layout(self):
        """The :class:`~sb3_corridor.envs.observation.ObservationLayout` of observations."""
        return self._encoder.layout

    @property
    def simulation(self) -> CorridorSimulation | None:
        """The owned simulation (``None`` before the first reset)."""
        return self._sim

    @property
    def episode_spec(self) -> EpisodeSpec | None:
        """Initial conditions of the current episode."""
        return self._spec

    # --------------------------------------------------------------- API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict]:
        """Sample a new episode (``seed`` reseeds the episode generator) and insert it."""
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self._spec = sample_episode(self._episode_scenario(), self._rng)
        sumo_seed = int(self._rng.integers(0, 2**31 - 1))
        if self._sim is None:
            self._sim = CorridorSimulation(
                self.config.scenario, backend=self.config.backend, cv_mode=self.config.cv_mode
            )
        snap = self._sim.reset(self._spec, sumo_seed)
        self._metrics = EpisodeMetrics(
            self.config.scenario.road_length,
            self.config.scenario.emv_speed,
            self.config.reward_constants.normal_speed,
        )
        self._metrics.start(snap)
        self.last_episode_metrics = None
        self.agents = list(self.possible_agents)
        self._t = 0
        self._strategy[:] = 0.0
        self._corridor[:] = 0.0
        obs = self._observe(snap)
        return obs, {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply the slots' actions, advance SUMO by one step, return the PettingZoo 5-tuple."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        sim = self._sim
        rows = sim.cv_rows
        k = len(rows)
        if k and self._discrete:
            cmd = self._discrete_commands(actions, k)
            snap = sim.step(cmd[:, 0], cmd[:, 1])
        elif k:  # a missing action means "no command" (NaN is ignored downstream)
            width = self._action_space.shape[0]
            cmd = np.array(
                [actions.get(a, _NO_ACTION[:width]) for a in self.possible_agents[:k]],
                dtype=float,
            ).reshape(k, width)
            if self._hierarchical and self._t % self.config.planner_interval == 0:
                self._hold_plan(cmd[:, :2])
            snap = sim.step(cmd[:, -2], cmd[:, -1])
        else:
            snap = sim.step()
        self._t += 1
        cfg = self.config
        stats = step_statistics(snap, cfg.scenario, rows, cfg.reward_constants.corridor_length)
        terms = reward_terms(snap, cfg.scenario, cfg.reward_constants, stats)
        reward = team_reward(terms, cfg.reward_weights) - cfg.time_penalty
        self._metrics.update(snap, stats, has_cvs=k > 0)
        terminated = bool(snap.x[0] >= cfg.scenario.road_length or not snap.present[0])
        truncated = (not terminated) and snap.time >= cfg.scenario.time_limit - 1e-9
        active = self._active(snap)
        obs = self._observe(snap, active)
        agents = self.possible_agents
        rewards = {a: (reward if active[i] else 0.0) for i, a in enumerate(agents)}
        infos = {
            a: {"reward_terms": terms, "active": bool(active[i])} for i, a in enumerate(agents)
        }
        if self._hierarchical:
            for i, a in enumerate(agents):
                infos[a]["strategy"] = int(self._strategy[i])
                infos[a]["corridor"] = int(self._corridor[i])
        if terminated or truncated:
            self.last_episode_metrics = self._metrics.summary(snap.time)
            for a in agents:
                infos[a].update(self.last_episode_metrics)
            self.agents = []
        terms_d = dict.fromkeys(agents, terminated)
        truncs_d = dict.fromkeys(agents, truncated)
        return obs, rewards, terms_d, truncs_d, infos

    def state(self) -> np.ndarray:
        """Global state: padded node features ‖ raw quantities ‖ mask (see ``observation``)."""
        return self._state.copy()

    def render(self) -> None:
        """No renderer yet (plots come from saved runs)."""
        return None

    def close(self) -> None:
        """Stop SUMO; the env can be reset again afterwards (SUMO restarts)."""
        if self._sim is not None:
            self._sim.close()
            self._sim = None
        self.agents = []

    # --------------------------------------------------------------- helpers
    def _active(self, snap: Snapshot) -> np.ndarray:
        rows = self._sim.cv_rows
        active = np.zeros(len(self.possible_agents), dtype=bool)
        active[: len(rows)] = snap.present[rows]
        return active

    def _episode_scenario(self) -> ScenarioConfig:
        """The scenario to sample from: the config's, or the schedule file's ranges."""
        path = self.config.schedule_file
        if not path:
            return self.config.scenario
        try:
            mtime = os.stat(path).st_mtime_ns
        except FileNotFoundError:
            return self._sampling
        if mtime != self._schedule_mtime:
            with open(path) as fh:
                data = json.load(fh)
            ranges = {k: data[k] for k in ("vehicles", "cv_rate") if k in data}
            sampling = self.config.scenario.replace(**ranges)
            self.config.check_sampling(sampling)
            self._sampling, self._schedule_mtime = sampling, mtime
        return self._sampling

    @property
    def sampling_scenario(self) -> ScenarioConfig:
        """The scenario the current episode was sampled from (curriculum-aware)."""
        return self._sampling

    def _hold_plan(self, plan: np.ndarray) -> None:
        """Store the strategy / corridor lane chosen on a decision step (NaN keeps the old)."""
        k = plan.shape[0]
        top = (len(STRATEGIES) - 1, self.config.scenario.lanes - 1)
        for col, held in ((0, self._strategy), (1, self._corridor)):
            value = plan[:, col]
            ok = np.isfinite(value)
            held[:k][ok] = np.clip(np.rint(value[ok]), 0, top[col])

    def _discrete_commands(self, actions: dict[str, Any], k: int) -> np.ndarray:
        """[accel, lane] (k, 2) of discrete actions; a missing action sends no command."""
        idx = np.array(
            [np.asarray(actions.get(a, -1)).reshape(()) for a in self.possible_agents[:k]],
            dtype=int,
        )
        if self.config.action_mode == "yield":
            view = LocalView.decode(self._last_obs[:k], self.layout, self.config.scenario)
            cmd = self._maneuvers.commands(view, idx == 1, self.config.scenario).astype(float)
        else:
            cmd = discrete_commands(np.clip(idx, 0, self._action_space.n - 1))
        cmd[idx < 0] = np.nan
        return cmd

    def _observe(self, snap: Snapshot, active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        if active is None:
            active = self._active(snap)
        rows = self._sim.cv_rows
        decision = float(self._t % self.config.planner_interval == 0)
        obs, self._state = self._encoder.encode(
            snap, rows, active[: len(rows)], len(self.possible_agents),
            plan=(decision, self._strategy, self._corridor),
        )  # fmt: skip
        self._last_obs = obs
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}
