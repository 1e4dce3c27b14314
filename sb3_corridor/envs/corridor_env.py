"""``CorridorParallelEnv``: the corridor scenario as a PettingZoo ``ParallelEnv``.

Agents are fixed *slots* ``cv_0 .. cv_{K-1}`` (K = ``EnvConfig.agent_slots``) because the
number of CVs varies between episodes and SuperSuit's vector conversion needs a fixed
agent set. Slot k holds the episode's k-th CV; a slot without a CV, or whose CV has left
the network, is *inactive*: zero observation, zero reward, actions ignored (see
``envs.observation`` for the ``active`` flag). All slots stay in ``agents`` until the
episode ends, and every active slot receives the shared team reward plus its own
``path_shaping`` term (``envs.reward``; weight 0 by default; with ``cv_term_credit: own``
the CV-mean terms are its own CV's). With ``exited_slots:
team`` a slot whose CV has left keeps the team reward to the episode's end, and the
global fields of its observation (``EnvConfig.exited_slots``).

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
from dataclasses import replace
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from sb3_corridor.envs.actions import (
    ACCEL_LIMIT,
    STRATEGIES,
    YIELD_REACTION_DISTANCE,
    ActionType,
    action_type,
)
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.maneuvers import LocalView, Maneuvers, RescueLanePolicy, in_yield_range
from sb3_corridor.envs.metrics import EpisodeMetrics
from sb3_corridor.envs.observation import (
    COMMITTED_DECISION,
    EXITED_EGO,
    FOLLOWER_FEATURES,
    ObservationEncoder,
    junction_features,
)
from sb3_corridor.envs.reward import (
    own_cv_terms,
    path_potential,
    reward_terms,
    step_statistics,
    team_reward,
)
from sb3_corridor.envs.v2x import V2XChannel
from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.scenario import (
    EpisodeSpec,
    draw_incident,
    draw_junction,
    draw_second_emv,
    place_incident,
    sample_drivers,
    sample_episode,
)
from sb3_corridor.sim.simulation import CorridorSimulation, Snapshot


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
        # a mixture: each episode runs one variant's config (``_use_variant``); the spaces
        # are the mixture's, the same for every variant (``EnvConfig.mixture``)
        self._mixture = {n: self.config.variant_config(n) for n in self.config.mixture}
        self._variant: str | None = None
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
        self.action_type: ActionType = action_type(self.config.action_mode)
        self._action_space = self.action_type.space(self.config.scenario.lanes)
        self.no_action = self.action_type.missing(self.config.scenario.lanes)
        self._v2x: V2XChannel | None = None
        self._v2x_next: V2XChannel | None = None  # the second EMV's, until it leads
        self._maneuvers = Maneuvers(normal_speed=self.config.reward_constants.normal_speed)
        self._rule = RescueLanePolicy()  # the residual action modes add to its commands
        self._last_obs = np.zeros((n, self._encoder.layout.size), dtype=np.float32)
        self._t = 0  # env steps taken in this episode
        self._sampling = self.config.scenario
        self._schedule_mtime: int | None = None
        self._strategy = np.zeros(n)
        self._corridor = np.zeros(n)
        self._acting = np.zeros(n, dtype=bool)  # slots active before the coming step
        self._exited = np.zeros(n, dtype=bool)  # slots whose CV has left the network
        self._committed = np.zeros(n, dtype=bool)  # committed-yield: yields held
        self._corridor_held = np.zeros(n, dtype=bool)  # corridor_commit: lane drawn
        self._potential = np.zeros(n)  # path_shaping's Phi per slot, of the last snapshot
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

    @property
    def variant(self) -> str | None:
        """The mixture's variant of the current episode (``None`` without a mixture)."""
        return self._variant

    # --------------------------------------------------------------- API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict]:
        """Sample a new episode (``seed`` reseeds the episode generator) and insert it."""
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        if self._mixture:  # drawn first: the rest of the episode is drawn for the variant
            names = list(self._mixture)
            self._use_variant(names[int(self._rng.integers(len(names)))])
        sampling = self._episode_scenario()
        emv2 = draw_second_emv(sampling, self._rng)  # these two: no draw without them
        incident = draw_incident(sampling, self._rng)
        junction = draw_junction(sampling, self._rng)
        spec = sample_episode(sampling, self._rng)
        sumo_seed = int(self._rng.integers(0, 2**31 - 1))
        # draws added after the paper's (drivers, V2X) come from generators of their own,
        # seeded by the episode, so the paper scenario's episodes stay what they were
        self._spec = sample_drivers(spec, np.random.default_rng([sumo_seed, 1]))
        self._spec = place_incident(self._spec, sampling, incident)
        self._shown_incident_lane = self._spec.incident_lane
        if incident is not None and self.config.variant_fields == "shuffled":
            # another draw of the lane, from a generator of its own: the episode unchanged
            other = draw_incident(sampling, np.random.default_rng([sumo_seed, 2]))
            self._shown_incident_lane = other[0]
        if emv2 is not None:
            self._spec = replace(self._spec, emv2_lane=emv2[0], emv2_behind=emv2[1])
        if junction is not None:
            self._spec = replace(self._spec, emv_turn=junction[0], red_remaining=junction[1])
        if self._sim is None:
            self._sim = CorridorSimulation(
                self.config.scenario, backend=self.config.backend, cv_mode=self.config.cv_mode
            )
        snap = self._sim.reset(self._spec, sumo_seed)
        self._metrics = EpisodeMetrics(
            self.config.scenario.road_length,
            self.config.scenario.emv_speed,
            self.config.reward_constants.normal_speed,
            n_emvs=self.config.scenario.emv_count,
        )
        self._metrics.start(snap, self._sim.emv_rows)
        self._v2x_next = None
        if self.config.scenario.v2x:
            n_cvs = len(self._sim.cv_rows)
            self._v2x = V2XChannel(
                self.config.scenario, n_cvs, np.random.default_rng([sumo_seed, 2])
            )
            if self.config.scenario.second_emv:  # the second EMV's broadcasts
                self._v2x_next = V2XChannel(
                    self.config.scenario, n_cvs, np.random.default_rng([sumo_seed, 4])
                )
        self.last_episode_metrics = None
        self.agents = list(self.possible_agents)
        self._t = 0
        self._strategy[:] = 0.0
        self._corridor[:] = 0.0
        self._committed[:] = False
        self._corridor_held[:] = False
        self._acting = self._active(snap)
        self._exited[:] = False
        self._potential[:] = 0.0
        self._potential[: len(self._sim.cv_rows)] = path_potential(
            snap, self.config.scenario, self._sim.cv_rows
        )
        obs = self._observe(snap, self._acting)
        return obs, {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply the slots' actions, advance SUMO by one step, return the PettingZoo 5-tuple."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        sim = self._sim
        rows = sim.cv_rows
        k = len(rows)
        if k:  # a missing action means "no command" (NaN is ignored downstream)
            cmd = self.action_type.commands(self, actions, k)
            snap = sim.step(cmd.accel, cmd.lane, lat_cmd=cmd.lat)
        else:
            snap = sim.step()
        self._t += 1
        cfg = self.config
        stats = step_statistics(snap, cfg.scenario, rows, cfg.reward_constants.corridor_length)
        terms = reward_terms(snap, cfg.scenario, cfg.reward_constants, stats)
        reward = team_reward(terms, cfg.reward_weights) - cfg.time_penalty
        emv_rows = sim.emv_rows
        self._metrics.update(snap, stats, has_cvs=k > 0, rows=emv_rows)
        if sim.swapped_now and self._v2x is not None:
            # the EMV at row 0 is now the second one: what each CV had received of it
            self._v2x, self._v2x_next = self._v2x_next, None
        road = cfg.scenario.road_length
        terminated = all(snap.x[r] >= road or not snap.present[r] for r in emv_rows)
        truncated = (not terminated) and snap.time >= cfg.scenario.time_limit - 1e-9
        active = self._active(snap)
        self._exited |= self._acting & ~active
        obs = self._observe(snap, active)
        agents = self.possible_agents
        acted, self._acting = self._acting, active
        shaping = self._path_shaping(snap, rows, terminated)  # truncated: bootstrapped
        w = cfg.reward_weights.path_shaping
        # an exited slot's reward: nothing ("stop"), or the team reward to the end ("team")
        after = reward if cfg.exited_slots == "team" else 0.0
        paid = reward + w * shaping + self._own_credit(snap, rows, terms)
        rewards = {
            a: float(paid[i]) if acted[i] else (after if self._exited[i] else 0.0)
            for i, a in enumerate(agents)
        }
        infos = {
            a: {"reward_terms": {**terms, "path_shaping": float(shaping[i])},
                "active": bool(active[i])}
            for i, a in enumerate(agents)
        }  # fmt: skip
        if self.action_type.hierarchical:
            for i, a in enumerate(agents):
                infos[a]["strategy"] = int(self._strategy[i])
                infos[a]["corridor"] = int(self._corridor[i])
        if terminated or truncated:
            self.last_episode_metrics = self._metrics.summary(snap.time)
            for a in agents:
                infos[a].update(self.last_episode_metrics)
                if self._mixture:  # which variant the episode was (training's monitor.csv)
                    infos[a]["variant"] = self._variant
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
    def _path_shaping(self, snap: Snapshot, rows: np.ndarray, done: bool) -> np.ndarray:
        """Raw ``path_shaping`` per slot, gamma Phi(s') - Phi(s) (``envs.reward``); the
        potential of a terminal state is 0, so each slot's sum telescopes (at the time
        limit Phi(s_T) stays: the learner bootstraps V(s_T), which carries it on)."""
        phi = np.zeros(len(self.possible_agents))
        if len(rows) and not done:
            phi[: len(rows)] = path_potential(snap, self.config.scenario, rows)
        gamma = self.config.reward_constants.shaping_gamma
        out, self._potential = gamma * phi - self._potential, phi
        return out

    def _own_credit(self, snap: Snapshot, rows: np.ndarray, terms: dict[str, float]) -> np.ndarray:
        """Per slot, what ``cv_term_credit: own`` adds to the team reward: each CV-mean
        term's weight times (the slot's own CV's value - the team mean); 0 for slots whose
        CV is not present (they keep the mean) and with ``team``."""
        out = np.zeros(len(self.possible_agents))
        if self.config.cv_term_credit == "team" or not len(rows):
            return out
        present = snap.present[rows]
        weights = self.config.reward_weights
        for name, own in own_cv_terms(snap, rows, self.config.reward_constants).items():
            diff = np.where(present, own - terms[name], 0.0)
            out[: len(rows)] += getattr(weights, name) * diff
        return out

    def held_plan(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(strategy, corridor lane) held for the episode's first ``k`` slots."""
        return self._strategy[:k].copy(), self._corridor[:k].copy()

    def own_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(lane, speed [m/s]) of the episode's ``k`` CVs now: what each knows of itself."""
        snap, rows = self._sim.snapshot, self._sim.cv_rows[:k]
        return snap.lane[rows].astype(float), snap.speed[rows].astype(float)

    def _active(self, snap: Snapshot) -> np.ndarray:
        rows = self._sim.cv_rows
        active = np.zeros(len(self.possible_agents), dtype=bool)
        active[: len(rows)] = snap.present[rows]
        return active

    def _use_variant(self, name: str) -> None:
        """Run the mixture's variant ``name`` from this episode on: its config, its
        encoder (the same layout) and a new simulation (the variants' roads differ)."""
        if name == self._variant:
            return
        if self._sim is not None:  # one simulation per process (libsumo): restart it
            self._sim.close()
            self._sim = None
        self.config = self._mixture[name]
        self._encoder = ObservationEncoder(
            self.config.scenario, self.config.max_vehicles, accel_scale=ACCEL_LIMIT
        )
        self._sampling, self._schedule_mtime = self.config.scenario, None
        self._variant = name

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

    @property
    def decision_step(self) -> bool:
        """Whether the coming step is a hierarchical planner decision step."""
        return self._t % self.config.planner_interval == 0

    @property
    def platoon_corridor(self) -> int | None:
        """The corridor lane most CVs hold committed (``corridor_commit``): the side the
        platoon chose this episode; ``None`` before any commits, or without the option."""
        held = self._corridor[self._corridor_held]
        if not self.config.corridor_commit or not held.size:
            return None
        return int(np.bincount(held.astype(int)).argmax())

    def hold_plan(self, plan: np.ndarray) -> None:
        """Store the strategy / corridor lane chosen on a decision step (NaN keeps the old)."""
        k = plan.shape[0]
        top = (len(STRATEGIES) - 1, self.config.scenario.lanes - 1)
        for col, held in ((0, self._strategy), (1, self._corridor)):
            value = plan[:, col]
            ok = np.isfinite(value)
            if col == 1 and self.config.corridor_commit:  # a held lane stays
                ok &= ~self._corridor_held[:k]
                knows = ok & self._knows_emv(k)  # drawn knowing the EMV: held from now on
                if self.config.corridor_commit == "platoon" and knows.any():
                    # the first knowing slot's draw is every slot's, now and later
                    held[:] = np.clip(np.rint(value[np.flatnonzero(knows)[0]]), 0, top[col])
                    self._corridor_held[:] = True
                    continue
                if self.config.corridor_commit != "platoon":
                    self._corridor_held[:k] |= knows
            held[:k][ok] = np.clip(np.rint(value[ok]), 0, top[col])

    def _knows_emv(self, k: int) -> np.ndarray:
        """Whether each of the first ``k`` slots knew the EMV in the observation it acted
        on (its V2X messages; always without V2X)."""
        lay = self.layout
        if not lay.v2x:
            return np.ones(k, dtype=bool)
        return self._last_obs[:k, lay.v2x_age][:, 0] < 1.0

    def commit_yields(self, yielding: np.ndarray) -> np.ndarray:
        """``committed-yield``: the slots asked this step (``decision``) that answer yield
        commit to it; returns who yields now (held or new), shape (k,)."""
        k = len(yielding)
        asked = self._last_obs[:k, self.layout.decision][:, 0] > 0.5
        self._committed[:k] |= asked & yielding
        return self._committed[:k].copy()

    def yield_commands(self, yielding: np.ndarray) -> np.ndarray:
        """[accel, lane] (k, 2) of the yield / keep-going maneuvers of the episode's CVs."""
        k = len(yielding)
        view = LocalView.decode(self._last_obs[:k], self.layout, self.config.scenario)
        return self._maneuvers.commands(view, yielding, self.config.scenario)

    def rule_commands(self, k: int) -> np.ndarray:
        """[accel, lane, lateral] (k, 3) of the rule rescue lane for the episode's CVs, from
        the observations they acted on (the residual action modes add to these)."""
        return self._rule.act(self._last_obs[:k], self.layout, self.config.scenario)

    def _ask_yield_decisions(self, obs: np.ndarray) -> None:
        """``committed-yield``: release yields that no longer matter, then mark in ``obs``
        (the episode's CV slots, in place) who decides (``decision``) and who holds a
        yield (``strategy``), from what each CV knows (its own, V2X-delayed, view)."""
        k, lay = len(obs), self.layout
        view = LocalView.decode(obs, lay, self.config.scenario)
        matters = in_yield_range(view, self.config.scenario, YIELD_REACTION_DISTANCE)
        matters &= view.emv_known
        self._committed[:k] &= matters
        obs[:, lay.decision] = (matters & ~self._committed[:k])[:, None]
        obs[:, lay.strategy] = self._committed[:k, None]

    def _observe_follower(self, obs: np.ndarray, snap: Snapshot, rows: np.ndarray) -> None:
        """The ``follower`` field of the CV slots: the second EMV while the first leads,
        as each CV received it over V2X (the truth without V2X); all 0 once it leads."""
        cfg, sim, n = self.config.scenario, self._sim, len(rows)
        on = obs[:n, 0] > 0.5
        out = np.zeros((n, FOLLOWER_FEATURES), dtype=np.float32)
        if len(sim.emv_rows) > 1 and sim.emv_rows[1] != 0:
            e = sim.emv_rows[1]
            if self._v2x_next is not None:
                self._v2x_next.update(snap, rows, emv_row=e)
                known = self._v2x_next.known & on
                ex, _, ev, _, el = self._v2x_next.state.T
            else:
                known = on & snap.present[e]
                ex, ev, el = snap.x[e], snap.speed[e], snap.lane[e]
            out[:, 0] = known
            out[:, 1] = np.where(known, (ex - snap.x[rows]) / cfg.road_length, 0.0)
            out[:, 2] = np.where(known, (ev - snap.speed[rows]) / cfg.speed_limit, 0.0)
            out[:, 3] = np.where(known, el - snap.lane[rows], 0.0)
        obs[:n, self.layout.follower_info] = out

    def _observe(self, snap: Snapshot, active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        if active is None:
            active = self._active(snap)
        rows = self._sim.cv_rows
        decision = float(self._t % self.config.planner_interval == 0)
        if self.config.corridor_commit:  # per slot: the corridor's lane chosen or held
            decision = decision * np.where(self._corridor_held, COMMITTED_DECISION, 1.0)
        obs, self._state = self._encoder.encode(
            snap, rows, active[: len(rows)], len(self.possible_agents),
            plan=(decision, self._strategy, self._corridor),
        )  # fmt: skip
        if self._v2x is not None and len(rows):
            cfg = self.config.scenario
            self._v2x.update(snap, rows)
            scale = (cfg.road_length, cfg.lane_width, cfg.speed_limit, ACCEL_LIMIT, cfg.lanes)
            self._v2x.apply(obs, self.layout, snap, rows, scale)
        if self.layout.follower and len(rows):
            self._observe_follower(obs, snap, rows)
        # a mixture's fields of a variant the episode lacks stay zeros
        if self.layout.incident and len(rows) and self.config.scenario.incident_vehicles:
            cfg = self.config.scenario
            spec = self._spec
            lane = self._shown_incident_lane  # the episode's, unless variant_fields: shuffled
            where = (lane / cfg.lanes, spec.incident_front[0] / cfg.road_length)
            obs[:, self.layout.incident_info] = np.outer(obs[:, 0], where)
        if self.layout.junction and len(rows) and self.config.scenario.junction:
            where = junction_features(self._spec.emv_turn, snap)
            info = np.outer(obs[:, 0], where)
            if self.layout.v2x:  # the turn comes with the EMV's messages: none yet, unknown
                info[:, :3] *= obs[:, self.layout.v2x_age] < 1.0
            obs[:, self.layout.junction_info] = info
        if self.action_type.committed and len(rows):
            self._ask_yield_decisions(obs[: len(rows)])
        if self.config.exited_slots == "team" and self._exited.any():
            # what the critic values an exited slot from: the global state, no ego
            obs[self._exited, self.layout.ego_index] = EXITED_EGO
            obs[self._exited, self.layout.shared] = self._state
        self._last_obs = obs
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}
