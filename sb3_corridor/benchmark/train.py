"""MAPPO training throughput and the projected time of the paper's curriculum.

Runs MAPPO with ``hyperparams/mappo.yml``'s ``default`` block (hierarchical GAT policy,
4 simulations in 4 processes, n_steps 128, batch 2304, 10 epochs: the paper preset's
hyperparameters) on the paper's middle curriculum stage (9-12 vehicles, 33-67 % CVs, 9
agent slots). One warm-up iteration (the simulations' start, the first reset, torch's
first calls) is run and not timed; then ``iterations`` rollout + update cycles are timed
and their wall time is split into

* ``env_s``: the simulations stepping (``VecEnv.step_async`` + ``step_wait``: with more
  simulation processes than cores, a woken worker can take the core already during
  ``step_async``),
* ``forward_s``: the rest of rollout collection (policy forward, buffer, SB3's loop),
* ``update_s``: ``MAPPO.train`` (the PPO epochs).

``agent_steps_per_s`` counts SB3 timesteps (one per agent slot per env step).
``paper_preset_h`` = the paper preset's 7.2e6 agent-steps / agent_steps_per_s;
``projected_paper_curriculum_h`` = 10,000 episodes x the measured mean episode length
(env steps) x 9 slots / agent_steps_per_s (the episode length depends on the policy, and
on the random draws: two revisions that sample differently differ in it).

Threads: the harness sizes itself as the train CLI does (``sb3_corridor.threads``: one
intra-op thread unless ``SB3_CORRIDOR_THREADS`` says otherwise); a revision older than
that module gets ``SB3_CORRIDOR_THREADS``'s count when it is a number, else torch's
default, so set it (e.g. ``SB3_CORRIDOR_THREADS=2``) to compare such a revision fairly.

``--compare REF`` measures the code of a git revision side by side with the current
code: each measurement runs in a fresh process (this file, with the revision's
``sb3_corridor`` first on ``sys.path``), the two alternate ``rounds`` times (ABBA...),
and the ratio new / old is taken on the summed times. This file only uses API that exists
in older revisions (``MAPPO``, ``EnvConfig``, ``make_vec_env``, ``load_hyperparams``), so
the harness is the same on both sides; each side reads its own ``hyperparams/mappo.yml``,
and a comparison whose two sides train different workloads (policy, n_envs, n_steps,
batch_size, n_epochs) is refused.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

PAPER_EPISODES = 10_000
PAPER_PRESET_STEPS = 7.2e6  # hyperparams/mappo.yml, --preset paper: n_timesteps
SLOTS = 9
WORKLOAD = ("n_steps", "batch_size", "n_epochs")  # recorded: both sides of --compare must match
_MARK = "BENCHMARK-TRAIN-JSON "


class _TimedVecEnv(VecEnvWrapper):
    """Accumulates the time the simulations take (``step_async`` + ``step_wait``) and
    counts env steps and finished episodes."""

    def __init__(self, venv, slots: int) -> None:
        super().__init__(venv)
        self.slots = slots
        self.clear()

    def clear(self) -> None:
        """Zero the counters (after the warm-up)."""
        self.env_s, self.steps, self.episodes = 0.0, 0, 0

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions) -> None:
        t = time.perf_counter()
        self.venv.step_async(actions)
        self.env_s += time.perf_counter() - t

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.env_s += time.perf_counter() - t
        self.steps += 1
        self.episodes += int(np.sum(out[2])) // self.slots
        return out


def measure(
    iterations: int = 3, warmup: int = 1, preset: str | None = None, scenario: str = "congested"
) -> dict[str, Any]:
    """Time ``iterations`` MAPPO iterations after ``warmup`` untimed ones (this process).

    :param preset: ``None``: the paper preset's hyperparameters on the middle curriculum
        stage (module docstring); else a ``--scenario SCENARIO --preset NAME`` run's
        (``maneuver``, ``quick``...) on its first curriculum stage's traffic
    :param scenario: with ``preset``, the ``congested`` scenario preset it trains on
        (``congested-mix``: 90 agent slots a simulation against ``congested``'s 34)
    """
    import sb3_corridor
    from sb3_corridor.algos import MAPPO
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.envs.vec import make_vec_env
    from sb3_corridor.policies import POLICY_ALIASES
    from sb3_corridor.training.hyperparams import load_hyperparams, split_params

    if preset is None:
        run_cfg, algo_kwargs = split_params(load_hyperparams("mappo"))
        config = EnvConfig.from_kwargs(
            **run_cfg.get("env_kwargs", {}),
            vehicles="9-12",
            cv_rate="0.33-0.67",
            n_agent_slots=SLOTS,
            action_mode="hierarchical",
        )
    else:
        run_cfg, algo_kwargs = split_params(load_hyperparams("mappo", preset, None, scenario))
        stage = {k: v for k, v in (run_cfg.get("curriculum") or [{}])[0].items() if k != "start"}
        env = {"scenario": scenario, **(run_cfg.get("env_kwargs") or {}), **stage}
        config = EnvConfig.from_kwargs(**env)
    if run_cfg["policy"] in POLICY_ALIASES:  # as training gives it (a mixture's size misreads)
        kwargs = {
            **(algo_kwargs.get("policy_kwargs") or {}),
            "observation_layout": config.layout.to_dict(),
        }
        algo_kwargs = {**algo_kwargs, "policy_kwargs": kwargs}
    n_envs = int(run_cfg.get("n_envs", 2))
    slots = config.agent_slots
    vec = _TimedVecEnv(make_vec_env(config, n_envs=n_envs, n_cpus=n_envs), slots)
    try:
        model = MAPPO(run_cfg["policy"], vec, seed=0, device="cpu", **algo_kwargs)
        update = {"s": 0.0}
        train = model.train

        def timed_train() -> None:
            t = time.perf_counter()
            train()
            update["s"] += time.perf_counter() - t

        model.train = timed_train
        per_iteration = model.n_steps * vec.num_envs
        share = _thread_share()  # from the first update on, as a training's callbacks
        if warmup:
            model.learn(total_timesteps=warmup * per_iteration, callback=share)
        vec.clear()
        update["s"] = 0.0
        start_steps = model.num_timesteps
        t0 = time.perf_counter()
        model.learn(
            total_timesteps=iterations * per_iteration,
            reset_num_timesteps=False,
            callback=share,
        )
        total = time.perf_counter() - t0
    finally:
        vec.close()
    timesteps = model.num_timesteps - start_steps
    rate = timesteps / total
    ep_len = vec.steps * n_envs / vec.episodes if vec.episodes else float("nan")
    projected = PAPER_EPISODES * ep_len * SLOTS / rate / 3600.0
    return {
        "agent_steps_per_s": round(rate, 1),
        "env_s": round(vec.env_s, 2),
        "forward_s": round(total - vec.env_s - update["s"], 2),
        "update_s": round(update["s"], 2),
        "total_s": round(total, 2),
        "timesteps": int(timesteps),
        "episodes": vec.episodes,
        "mean_episode_env_steps": round(ep_len, 1),
        "projected_paper_curriculum_h": round(projected, 2),
        "paper_preset_h": round(PAPER_PRESET_STEPS / rate / 3600.0, 2),
        "scenario": "paper (middle stage)" if preset is None else f"{scenario} --preset {preset}",
        "agent_slots": slots,
        "code": str(Path(sb3_corridor.__file__).resolve().parent),
        "workload": {
            "policy": str(run_cfg["policy"]),
            "n_envs": n_envs,
            **{k: algo_kwargs.get(k) for k in WORKLOAD},
        },
    }


def start_measurement(
    code_root: Path,
    iterations: int,
    env: dict[str, str] | None = None,
    preset: str | None = None,
) -> subprocess.Popen:
    """Start :func:`measure` in a fresh process whose ``sb3_corridor`` is ``code_root``'s
    (``env``: variables set for it; ``preset``: see :func:`measure`);
    :func:`measurement_result` reads its answer."""
    child = {**os.environ, **(env or {})}
    child["PYTHONPATH"] = os.pathsep.join([str(code_root), child.get("PYTHONPATH", "")]).rstrip(
        os.pathsep
    )
    # run_path, not `python FILE`: that would put this folder first on sys.path
    script = f"import runpy; runpy.run_path({str(Path(__file__))!r}, run_name='__main__')"
    return subprocess.Popen(
        [sys.executable, "-c", script, str(iterations), *([preset] if preset else [])],
        env=child,
        cwd=code_root,  # `python -c` puts the working directory first on sys.path
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _thread_share():
    """The training's :class:`~sb3_corridor.callbacks.ThreadShare` (``None`` in a
    revision without it: ``benchmark --compare`` measures old trees with this module)."""
    try:
        from sb3_corridor.callbacks.threads import ThreadShare
    except ImportError:
        return None
    return ThreadShare()


def measurement_result(proc: subprocess.Popen, code_root: Path) -> dict[str, Any]:
    """The result of a process of :func:`start_measurement` (waits for it)."""
    stdout, stderr = proc.communicate()
    lines = [ln for ln in stdout.splitlines() if ln.startswith(_MARK)]
    if proc.returncode or not lines:
        tail = (stderr or stdout).strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"benchmark train of {code_root} failed: {tail[0]}")
    result = json.loads(lines[-1][len(_MARK) :])
    expected = (code_root / "sb3_corridor").resolve()
    if Path(result["code"]) != expected:
        raise RuntimeError(f"measured {result['code']}, expected {expected}")
    return result


def _measure_in(code_root: Path, iterations: int) -> dict[str, Any]:
    """:func:`measure` in a fresh process whose ``sb3_corridor`` is ``code_root``'s."""
    return measurement_result(start_measurement(code_root, iterations), code_root)


def _export(ref: str, repo: Path, into: Path) -> str:
    """Write revision ``ref``'s ``sb3_corridor`` under ``into``; returns its short hash."""

    def git(*args: str, **kw: Any) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(repo), *args], check=False, **kw)

    try:
        tracked = git("ls-files", "sb3_corridor/__init__.py", capture_output=True)
        if tracked.returncode or not tracked.stdout.strip():
            raise ValueError(
                f"--compare needs sb3_corridor imported from a git checkout (an editable "
                f"install); this one is imported from {repo / 'sb3_corridor'}"
            )
        rev = git("rev-parse", "--short", "--verify", f"{ref}^{{commit}}", capture_output=True)
        if rev.returncode:
            raise ValueError(f"--compare: {ref!r} is not a revision of the git checkout at {repo}")
        archive = git("archive", "--format=tar", ref, "sb3_corridor", capture_output=True)
        if archive.returncode:
            raise ValueError(f"--compare: revision {ref!r} has no sb3_corridor package")
        subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        raise ValueError(f"--compare: could not export {ref!r} with git and tar: {exc}") from None
    return rev.stdout.decode().strip()


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of summed times over ``runs`` (rates from the sums)."""
    keys = ("env_s", "forward_s", "update_s", "total_s", "timesteps", "episodes")
    sums = {k: sum(r[k] for r in runs) for k in keys}
    out: dict[str, Any] = {k: round(v, 2) for k, v in sums.items()}
    out["agent_steps_per_s"] = round(sums["timesteps"] / sums["total_s"], 1)
    ended = [r for r in runs if r["episodes"]]  # a round without an ended episode: no length
    ep_len = (
        sum(r["mean_episode_env_steps"] * r["episodes"] for r in ended) / out["episodes"]
        if ended
        else float("nan")
    )
    out["mean_episode_env_steps"] = round(ep_len, 1)
    out["projected_paper_curriculum_h"] = round(
        PAPER_EPISODES * ep_len * SLOTS / out["agent_steps_per_s"] / 3600.0, 2
    )
    out["paper_preset_h"] = round(PAPER_PRESET_STEPS / out["agent_steps_per_s"] / 3600.0, 2)
    out["rounds"] = [r["agent_steps_per_s"] for r in runs]
    return out


def _head(repo: Path) -> str | None:
    """The checkout's short commit (``+`` when its tracked files differ), ``None`` outside git."""

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)

    head = git("rev-parse", "--short", "HEAD")
    if head.returncode != 0:
        return None
    dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return head.stdout.strip() + ("+" if dirty else "")


def run(
    iterations: int = 3,
    compare: str | None = None,
    rounds: int = 2,
    preset: str | None = None,
    scenario: str = "congested",
) -> dict[str, Any]:
    """Measure the current code (``preset``, ``scenario``: see :func:`measure`); with
    ``compare`` also revision ``compare``, alternating (the paper preset only)."""
    if compare is None:
        return measure(iterations, preset=preset, scenario=scenario)
    here = Path(__file__).resolve().parents[2]  # the tree holding this sb3_corridor
    with tempfile.TemporaryDirectory(prefix="sb3c-bench-") as tmp:
        rev = _export(compare, here, Path(tmp))
        old, new = [], []
        for k in range(rounds):  # ABBA...: a drift of the machine's speed cancels out
            sides = [(old, Path(tmp)), (new, here)]
            for runs, root in sides if k % 2 == 0 else sides[::-1]:
                runs.append(_measure_in(root, iterations))
    workloads = {json.dumps(r["workload"], sort_keys=True) for r in old + new if "workload" in r}
    if len(workloads) > 1:
        raise RuntimeError(
            f"--compare: the two revisions train different workloads ({' vs '.join(workloads)}); "
            "their speeds are not comparable"
        )
    current, reference = _summary(new), _summary(old)
    return {
        "agent_steps_per_s": current["agent_steps_per_s"],
        "revision": _head(here),
        "current": current,
        "reference": {"revision": rev, **reference},
        "ratio": round(current["agent_steps_per_s"] / reference["agent_steps_per_s"], 2),
        "iterations_per_round": iterations,
    }


def format_rows(result: dict[str, Any]) -> str:
    """Plain-text summary of :func:`run`'s result."""
    if "current" not in result:
        return "\n".join(f"{k:>30}: {v}" for k, v in result.items())
    cur, ref = result["current"], result["reference"]
    keys = [k for k in cur if k != "rounds"]
    out = [f"{'':>30}  {'ref ' + ref['revision']:>12}  {'current':>12}"]
    out += [f"{k:>30}: {ref[k]!s:>12}  {cur[k]!s:>12}" for k in keys]
    out.append(f"{'rounds (agent-steps/s)':>30}: {ref['rounds']!s:>12}  {cur['rounds']!s:>12}")
    out.append(f"{'ratio current / ref':>30}: {result['ratio']}")
    return "\n".join(out)


def markdown(result: dict[str, Any], command: str) -> str:
    """The README / docs speed table of a ``--compare`` result."""
    cur, ref = result["current"], result["reference"]
    rows = [
        ("agent-steps/s", "agent_steps_per_s"),
        ("env (simulations) [s]", "env_s"),
        ("policy forward + SB3 loop [s]", "forward_s"),
        ("update (PPO epochs) [s]", "update_s"),
        ("paper preset, 7.2e6 agent-steps [h]", "paper_preset_h"),
        ("projected paper curriculum (measured episode length) [h]",
         "projected_paper_curriculum_h"),
    ]  # fmt: skip
    after = f"after ({result['revision']})" if result.get("revision") else "after"
    out = [
        f"| `benchmark train` | before ({ref['revision']}) | {after} | after / before |",
        "|---|---|---|---|",
    ]
    for label, key in rows:
        ratio = cur[key] / ref[key] if ref[key] else float("nan")
        out.append(f"| {label} | {ref[key]} | {cur[key]} | {ratio:.2f} |")
    n_rounds, its = len(cur["rounds"]), result["iterations_per_round"]
    per_iteration = cur["timesteps"] // max(n_rounds * its, 1)
    out += [
        "",
        f"({its} iterations of {per_iteration} agent-steps per round, {n_rounds} alternating "
        f"rounds per side, times summed; `{command}`)",
    ]
    return "\n".join(out)


def write_table(path: str, table: str, marker: str = "benchmark-train") -> None:
    """Write ``table`` to ``path``, or, when ``path`` holds the marker pair
    ``<!-- marker -->`` ... ``<!-- /marker -->``, replace what lies between them."""
    open_mark, close_mark = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    file = Path(path)
    text = file.read_text() if file.exists() else ""
    start, end = text.find(open_mark), text.find(close_mark)
    if start < 0 or end < start:
        file.write_text(table + "\n")
        return
    head, tail = text[: start + len(open_mark)], text[end:]
    file.write_text(f"{head}\n{table}\n{tail}")


if __name__ == "__main__":  # the worker of --compare: one measurement, as JSON
    try:  # sized as the train CLI sizes itself
        from sb3_corridor.threads import configure
    except ImportError:  # an older revision: torch's default, or the count asked for
        count = os.environ.get("SB3_CORRIDOR_THREADS", "")
        if count.isdigit():
            import torch

            torch.set_num_threads(int(count))
    else:
        try:
            configure(tool=True)  # a training: counted by the others, as the tools are
        except TypeError:  # a revision before the shared default
            configure()
    preset_arg = {"preset": sys.argv[2]} if len(sys.argv) > 2 else {}  # not in old revisions
    print(_MARK + json.dumps(measure(int(sys.argv[1]), **preset_arg)), flush=True)
