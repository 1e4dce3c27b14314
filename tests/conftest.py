"""Shared fixtures: small, fast scenarios on real SUMO; the fast tier's guard.

Tests that start SUMO, a subprocess or a worker process are marked ``slow``; the fast
tier (``pytest -m "not slow"``) runs the rest. The autouse guard below keeps that
honest: a test without the mark that starts any of them fails with a message saying so.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import warnings

from sb3_corridor import threads

# before anything imports torch: its tensors here are tiny, so one thread each (the suite
# runs beside trainings on 2 cores), also for the tools' main() it calls and the processes
# it starts; a user's SB3_CORRIDOR_THREADS wins ("off": the libraries' defaults)
os.environ.setdefault(threads.ENV_VAR, "1")
threads.configure(tool=True)  # counted among the live tools: a training beside takes 1 thread

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sb3_corridor.envs import CorridorParallelEnv, EnvConfig  # noqa: E402
from sb3_corridor.sim.simulation import CollisionWarning, Snapshot  # noqa: E402

_GUARD = {"allowed": True}


def _guarded(original):
    def call(*args, **kwargs):
        command = args[1] if len(args) > 1 else kwargs.get("args")
        harmless = isinstance(command, list | tuple) and command[:1] == ["uname"]
        if not (_GUARD["allowed"] or harmless):  # platform.processor() (SB3's save) runs uname
            raise RuntimeError(
                "this test starts SUMO, a subprocess or a worker process: "
                "mark it @pytest.mark.slow (the fast tier runs without them)"
            )
        return original(*args, **kwargs)

    return call


def pytest_configure(config):
    """Install the guard: SUMO, subprocesses and worker processes need ``slow``."""
    # matplotlib builds its font cache on first use by running `fc-list`; on a fresh
    # machine that would trip the guard inside the first plotting test, so build it here
    import matplotlib.font_manager  # noqa: F401

    from sb3_corridor.sim import backend, simulation

    for module in (backend, simulation):
        module.start_sumo = _guarded(module.start_sumo)
    subprocess.Popen.__init__ = _guarded(subprocess.Popen.__init__)
    base = multiprocessing.process.BaseProcess
    base.start = _guarded(base.start)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    # set before the item's fixtures (module-scoped ones included) are set up
    _GUARD["allowed"] = item.get_closest_marker("slow") is not None


@pytest.fixture
def small_config() -> EnvConfig:
    """6-9 background vehicles, mixed traffic, short time limit."""
    return EnvConfig.from_kwargs(vehicles="6-9", cv_rate="0.5-1.0", time_limit=80.0)


@pytest.fixture
def make_env():
    """Factory that closes every env it built (libsumo: one simulation per process)."""
    envs: list[CorridorParallelEnv] = []

    def _make(*args, **kwargs) -> CorridorParallelEnv:
        env = CorridorParallelEnv(*args, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def rollout(env: CorridorParallelEnv, seed: int, policy=None, record=None) -> dict:
    """Play one episode; ``policy(env, obs) -> actions``; ``record(env)`` after each step."""
    obs, _ = env.reset(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        while env.agents:
            actions = policy(env, obs) if policy else {}
            obs, *_ = env.step(actions)
            if record:
                record(env)
    return env.last_episode_metrics


class TraciRecorder:
    """A stand-in for the TraCI vehicle domain that records commands."""

    def __init__(self):
        self.calls = []
        self.vehicle = self

    def __getattr__(self, name):
        return lambda *a: self.calls.append((name, *a))


def make_snapshot(
    x,
    lane,
    speed=None,
    length=None,
    is_cv=None,
    accel=None,
    lane_width=3.5,
    present=None,
    lat=None,
    width=None,
) -> Snapshot:
    """A synthetic snapshot (row 0 = EMV) for pure tests without SUMO."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    lane = np.asarray(lane, dtype=int)
    is_emv = np.zeros(n, dtype=bool)
    is_emv[0] = True
    return Snapshot(
        time=0.0,
        x=x,
        y=(lane + 0.5) * lane_width + (0.0 if lat is None else np.asarray(lat, dtype=float)),
        speed=np.asarray(speed if speed is not None else np.full(n, 5.0), dtype=float),
        accel=np.asarray(accel if accel is not None else np.zeros(n), dtype=float),
        lane=lane,
        lat=np.zeros(n) if lat is None else np.asarray(lat, dtype=float),
        length=np.asarray(length if length is not None else np.full(n, 4.5), dtype=float),
        width=np.full(n, 1.8) if width is None else np.asarray(width, dtype=float),
        free_speed=np.full(n, 13.89),
        max_speed=np.full(n, 13.89),
        present=np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool),
        is_cv=np.asarray(is_cv if is_cv is not None else [False] + [True] * (n - 1)),
        is_emv=is_emv,
    )


def rescue_lane_laterals(scenario, informed: bool, field: str, values) -> np.ndarray:
    """Lateral commands of the rescue-lane rule for one CV per lane of a 3-lane
    ``scenario`` (the EMV 40 m behind them, V2X fresh), with the observation's variant
    field ``field`` (an ``ObservationLayout`` slice, e.g. ``"incident_info"``) set to
    ``values`` in every slot."""
    from sb3_corridor.envs.maneuvers import RescueLanePolicy
    from sb3_corridor.envs.observation import ObservationEncoder

    enc = ObservationEncoder(scenario, 6)
    snap = make_snapshot([0.0, 40.0, 40.0, 40.0], [0, 0, 1, 2])
    obs, _ = enc.encode(snap, np.arange(1, 4), np.ones(3, dtype=bool), 3)
    obs[:, enc.layout.v2x_age] = 0.05
    obs[:, getattr(enc.layout, field)] = values
    return RescueLanePolicy(informed=informed).act(obs, enc.layout, scenario)[:, 2]
