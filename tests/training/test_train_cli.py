"""The train CLI as a user runs it: a tiny real run, bad arguments, kill -9 and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

# the scenario left to the default (the congested benchmark); TINY trains on paper (fast)
ANY = ["--algo", "mappo", "--preset", "quick", "--eval-episodes", "2", "--no-progress", "-v", "1"]
TINY = [*ANY, "--scenario", "paper"]


def _train(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "sb3_corridor.train", *args],
        capture_output=True,
        text=True,
        timeout=600,
        **kw,
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--algo", "qmix", "--policy", "hier-gat"], "policy: qmix trains qmix, not 'hier-gat'"),
        (["--algo", "mappo", "--policy", "maac"], "policy: mappo trains hier-gat"),
        (["-params", "n_timesteps:5"], "'n_timesteps' is a run setting"),
        (["-params", "gae_lambda"], "hyperparams: expected KEY:VALUE"),
        (["-params", "gae_lamda:0", "--n-envs", "1"], "mappo has no hyperparameter 'gae_lamda'"),
        (["-params", "n_epochs:-1"], "hyperparams: n_epochs must be an int >= 1, got -1"),
        (["-params", "seed:3"], "'seed' is set by the run; use --seed"),
        (["--env-kwargs", "reward_constants:{a: 1}"], "reward_constants: unknown field(s) ['a']"),
        (["--env-kwargs", "emv_depart_pos:abc"], "emv_depart_pos must be a finite number"),
        (["--algo", "dqn"], "algo: unknown 'dqn'"),
        (["--preset", "huge"], "preset: 'congested-huge' is not a block"),  # the default
        (["--scenario", "paper", "--preset", "huge"], "preset: 'huge' is not a block"),
        (["-n", "-5"], "--n-timesteps: expected a finite number > 0"),
        (["--num-threads", "0"], "--num-threads must be > 0"),
        (["--env-kwargs", "lanes:0"], "lanes must be"),
        (["--policy", "transformer"], "invalid choice"),
        (["--resume", "/nonexistent/run"], "no checkpoint to resume"),
        (["--scenario", "jammed"], "invalid choice"),
        (["--device", "tpu"], "device must be auto, cpu, cuda or cuda:<index>, got 'tpu'"),
    ],
)
@pytest.mark.slow
def test_bad_arguments(args, needle, tmp_path):
    res = _train(*args, "-f", str(tmp_path))
    assert res.returncode == 2, res.stderr[-500:]
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert not list(tmp_path.glob("*/*_[0-9]*")), "a failed start left a run folder"


@pytest.mark.slow
def test_kill_and_resume(tmp_path):
    args = [
        *TINY,
        "--policy",
        "flat-gat",  # not the yml default: the resume must take it from config.yml
        "--num-threads",
        "1",
        "-n",
        "9000",
        "--save-freq",
        "1536",
        "--eval-freq",
        "100000",
        "-f",
        str(tmp_path),
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sb3_corridor.train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    run = tmp_path / "mappo" / "quick_1"
    state_file = run / "run_state.json"
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            if state_file.exists() and json.loads(state_file.read_text())["timesteps"] >= 3000:
                break
            assert proc.poll() is None, proc.stdout.read()[-2000:]
            time.sleep(0.5)
        else:
            pytest.fail("no checkpoint within 300 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the trainer and its env processes
        proc.wait()
    killed_at = json.loads(state_file.read_text())
    assert not (run / "final_model.zip").exists()
    # the newest checkpoint is corrupt (a disk filled up): the resume falls back to the
    # next older one and says so
    newest = run / "checkpoints" / killed_at["checkpoint"]
    newest.write_bytes(newest.read_bytes()[:1000])
    older = max(
        (p for p in (run / "checkpoints").glob("model_*_steps.zip") if p != newest),
        key=lambda p: int(p.name.split("_")[1]),
    )
    older_steps = int(older.name.split("_")[1])
    # a user resumes by folder alone; the run's algo, policy, budget... come from config.yml
    res = _train("--resume", str(run), "--no-progress")
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert f"skipped {newest} is not a saved SB3 model" in res.stderr
    assert f"resuming from {older.name}" in res.stderr
    assert f"at {older_steps} timesteps" in res.stdout
    assert "torch threads: 1" in res.stdout
    final = json.loads(state_file.read_text())
    assert final["timesteps"] >= 9000
    for name in (
        "final_model.zip",
        "best_model.zip",
        "config.yml",
        "monitor.csv",
        "evaluations.json",
        "curriculum.json",
    ):
        assert (run / name).exists(), name
    assert any(run.glob("*.monitor.csv"))  # the resumed part's monitor file
    assert any((run / "tb").iterdir())
    assert final["stage"] == 2 and final["episodes"] > killed_at["episodes"]
    # every evaluation carries the run's wall clock (time to quality)
    walls = [e["wall_s"] for e in json.loads((run / "evaluations.json").read_text())]
    assert walls and walls == sorted(walls) and walls[0] > 0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--policy", "hier-gat"], "keeps the settings in its config.yml; drop --policy"),
        (["--seed", "3", "--env-kwargs", "lanes:3"], "drop --seed, --env-kwargs"),
        (["--algo", "mappo"], "is a qmix run, not mappo"),
        ([], "has no checkpoint to resume from"),  # the config's settings, then no checkpoint
    ],
)
@pytest.mark.slow
def test_resume_keeps_the_saved_settings(args, needle, tmp_path):
    run = tmp_path / "qmix" / "quick_1"
    run.mkdir(parents=True)
    (run / "config.yml").write_text("algo: qmix\nseed: 1\npolicy: qmix\nn_timesteps: 1000\n")
    res = _train("--resume", str(run), *args)
    assert res.returncode == 2, res.stderr[-500:]
    assert needle in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_a_failed_resume_exits_and_leaves_no_simulation_behind(tmp_path):
    """The checkpoint is loaded after the simulation processes start: on failure they close."""
    run = tmp_path / "mappo" / "quick_1"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(
        "algo: mappo\npolicy: hier-gat\nn_timesteps: 1000\nn_envs: 2\ncurriculum: none\n"
    )
    (run / "run_state.json").write_text('{"timesteps": 10, "checkpoint": "model_10_steps.zip"}')
    res = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.train", "--resume", str(run), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=180,  # a hang (processes left open) fails here
    )
    assert res.returncode == 2, res.stderr[-1000:]
    assert "model_10_steps.zip is missing" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("algo", ["maac", "qmix", "trpo"])
def test_baselines_share_the_method_s_budget_and_curriculum(algo):
    from sb3_corridor.training.hyperparams import RUN_KEYS, load_hyperparams

    for scenario in ("paper", "congested"):
        for preset in (None, "quick", "paper"):
            ours = load_hyperparams(algo, preset, scenario=scenario)
            method = load_hyperparams("mappo", preset, scenario=scenario)
            for key in RUN_KEYS - {"policy", "num_threads"}:  # compute, not a condition
                assert ours.get(key) == method.get(key), (algo, scenario, preset, key)
    assert load_hyperparams(algo)["policy"] == {"maac": "maac", "qmix": "qmix"}.get(
        algo, "hier-gat"
    )


def test_congested_blocks_replace_the_paper_presets():
    from sb3_corridor.callbacks.curriculum import parse_stages
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.sim.config import ConfigError
    from sb3_corridor.training.hyperparams import load_hyperparams

    quick = load_hyperparams("mappo", "quick", scenario="congested")
    assert all("density" in stage for stage in quick["curriculum"])
    # congested-quick is the maneuver design (issue 27) at a shorter budget, its corridor
    # one committed platoon decision credited where it acts (issue 40, item 7)
    maneuver = load_hyperparams("mappo", "maneuver", scenario="congested")
    platoon = {"shared_corridor": True, "corridor_credit": "effect"}
    assert quick["policy_kwargs"] == {**maneuver["policy_kwargs"], **platoon}
    # and the CVs' speed credited per slot (findings, "Seeds that stop")
    assert quick["env_kwargs"] == {**maneuver["env_kwargs"], "corridor_commit": True,
                                   "cv_term_credit": "own"}  # fmt: skip
    assert float(quick["n_timesteps"]) < float(maneuver["n_timesteps"])
    scenario = EnvConfig.from_kwargs(scenario="congested", lanes=3).scenario
    stages = parse_stages(quick["curriculum"], scenario)
    # density is per km and lane: 200 m x 3 lanes = 0.6 lane-km
    assert stages[0].vehicles == (round(78 * 0.6), round(85 * 0.6))
    with pytest.raises(ConfigError, match="'vehicles' or 'density'"):
        parse_stages([{"start": 0.0, "cv_rate": 0.5}])
    with pytest.raises(ConfigError, match="not a block"):
        load_hyperparams("mappo", "tiny", scenario="congested")
    # a variant of the family trains on the family's blocks, then its own: a density
    # level has none; the variants turn the corridor head's context on
    assert load_hyperparams("mappo", "maneuver", scenario="congested-heavy") == maneuver
    incident = load_hyperparams("mappo", "maneuver", scenario="congested-incident")
    pk = incident.pop("policy_kwargs")
    assert pk == {**maneuver.pop("policy_kwargs"), "corridor_context": True}
    assert incident == maneuver
    for variant in ("congested-incident", "congested-heavy"):
        with pytest.raises(ConfigError, match="not a block"):
            load_hyperparams("mappo", "tiny", scenario=variant)
    # the variants' quick presets keep the team mean (findings, "The corridor draw as an
    # option"); a density level is congested's
    for variant in ("congested-incident", "congested-2emv", "congested-junction", "congested-mix"):
        assert load_hyperparams("mappo", "quick", scenario=variant)["env_kwargs"][
            "cv_term_credit"] == "team"  # fmt: skip
    assert load_hyperparams("mappo", "quick", scenario="congested-heavy")["env_kwargs"][
        "cv_term_credit"] == "own"  # fmt: skip
    # the incident's learns its side per case: the corridor a bandit, the platoon's
    # strategies drawn together (findings, "congested-incident: the side follows ...")
    inc = load_hyperparams("mappo", "quick", scenario="congested-incident")
    assert inc["option_objective"] == "value"
    bandit = {"corridor_context": True, "corridor_update": "option", "strategy_noise": "episode"}
    assert inc["policy_kwargs"] == {**quick["policy_kwargs"], **bandit}
    for variant in ("congested-2emv", "congested-junction", "congested-mix"):
        assert "option_objective" not in load_hyperparams("mappo", "quick", scenario=variant)


@pytest.mark.slow
def test_the_bare_command_trains_on_congested_with_device_auto(tmp_path):
    """No --scenario: the benchmark; --device auto takes the CPU on a machine without a
    GPU, and config.yml keeps what was asked for."""
    import yaml

    res = _train(*ANY, "-n", "1500", "--eval-freq", "1000", "--device", "auto",
                 "--save-freq", "1000", "-f", str(tmp_path))  # fmt: skip
    assert res.returncode == 0, res.stderr[-1500:]
    run = tmp_path / "mappo" / "congested-quick_1"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["scenario"] == "congested" and config["env"]["traffic"] == "jam"
    assert config["device"] == "auto"
    assert config["eval_env"]["cv_rate"] == [0.33, 1.0]
    assert (run / "best_model.zip").exists()
    assert "--scenario congested" in res.stdout


@pytest.mark.parametrize("algo, mode", [("qmix", "discrete"), ("maac", "committed-yield")])
def test_algorithms_with_their_own_networks_keep_their_action_mode(tmp_path, algo, mode):
    """congested-quick's MAPPO block names the maneuver mode; QMIX and MAAC share that
    block's env options (shared_with) but act in their own mode."""
    from sb3_corridor.training.settings import build_settings

    settings = build_settings(algo, "quick", "congested")
    assert settings.run["env_kwargs"]["action_mode"] == "maneuver"  # what they inherit
    assert settings.env.action_mode == mode
    assert not settings.env.corridor_commit  # the MAPPO block's: no corridor lane here


def test_the_agent_slots_hold_the_cvs_of_the_upstream_queue(tmp_path):
    """congested-2emv's queue goes on upstream of the segment: its CVs need slots too."""
    from sb3_corridor.training.settings import build_settings

    env = build_settings("mappo", "quick", "congested-2emv").env
    assert env.agent_slots >= env.scenario.max_cvs
    assert env.scenario.upstream_vehicles_max > 0


@pytest.mark.parametrize(("scenario", "keys"), [
    ("congested-mix", ("t_emv", "collided", "variant")),
    ("congested-incident", ("t_emv", "collided")),
])  # fmt: skip
def test_a_mixture_s_monitor_names_each_episode_s_variant(tmp_path, monkeypatch, scenario, keys):
    """monitor.csv of a congested-mix run has a ``variant`` column (its learning read per
    variant); other runs' files keep their columns."""
    from sb3_corridor.training import run as run_module
    from sb3_corridor.training.settings import build_settings

    seen = {}
    monkeypatch.setattr(run_module, "make_vec_env", lambda config, **kw: "vec")
    monkeypatch.setattr(
        run_module, "VecMonitor", lambda vec, filename, info_keywords: seen.update(k=info_keywords)
    )
    run_module.TrainingRun(build_settings("mappo", "quick", scenario), tmp_path)._make_env()
    assert seen["k"] == keys


def test_the_envs_action_mode_wins_over_the_presets_policy_mode(tmp_path):
    """--env-kwargs action_mode on a preset whose policy_kwargs name another mode: the
    policy follows the env; a control_log_std of the wrong length, or the manoeuvres'
    corridor credit, is one ConfigError."""
    from sb3_corridor.sim.config import ConfigError
    from sb3_corridor.training.hyperparams import merged_settings
    from sb3_corridor.training.settings import resolve_settings

    env = {"action_mode": "hierarchical-lateral"}
    run, algo_kwargs = merged_settings("mappo", "quick", None, "congested", env_kwargs=env)
    with pytest.raises(ConfigError, match="control_log_std has 2 values"):
        resolve_settings("mappo", run, algo_kwargs)
    algo_kwargs["policy_kwargs"]["control_log_std"] = None
    with pytest.raises(ConfigError, match="corridor_credit: effect needs action_mode maneuver"):
        resolve_settings("mappo", run, algo_kwargs)
    algo_kwargs["policy_kwargs"]["corridor_credit"] = "all"
    fitted = resolve_settings("mappo", run, algo_kwargs).algo_kwargs["policy_kwargs"]
    assert fitted["action_mode"] == "hierarchical-lateral"
    assert fitted["local_context"] is True  # the rest stays


def test_eval_seed_fixes_the_validation_episodes_across_training_seeds(tmp_path):
    """A study's trials train with their own seeds and are scored on the same episodes
    (``eval.seed``); time-to-quality reads the same list back from config.yml."""
    import yaml

    from sb3_corridor.evaluation.stats import episode_seeds
    from sb3_corridor.experiments.quality import eval_cell
    from sb3_corridor.sim.config import ConfigError
    from sb3_corridor.training.hyperparams import merged_settings
    from sb3_corridor.training.settings import EVAL_SEED_ROOT, resolve_settings

    run, algo_kwargs = merged_settings("mappo", "quick", None, "paper", eval_overrides={"seed": 7})
    seeds = {s: resolve_settings("mappo", run, algo_kwargs, seed=s).evaluation.seeds
             for s in (0, 3)}  # fmt: skip
    assert list(seeds[0]) == list(seeds[3]) == episode_seeds(EVAL_SEED_ROOT + 7, len(seeds[0]))
    run.pop("eval")
    assert (
        resolve_settings("mappo", run, algo_kwargs, seed=3).evaluation.seeds[0]
        == (episode_seeds(EVAL_SEED_ROOT + 3, 1)[0])
    )  # without it: the run's own seed's
    with pytest.raises(ConfigError, match=r"eval\.seed must be an integer >= 0"):
        resolve_settings("mappo", {**run, "eval": {"seed": -1}}, algo_kwargs)
    saved = {"algo": "mappo", "seed": 3, **run, "eval": {"seed": 7, "episodes": 4},
             "algo_kwargs": algo_kwargs}  # fmt: skip
    (tmp_path / "config.yml").write_text(yaml.safe_dump(saved))
    assert eval_cell(tmp_path)[1] == episode_seeds(EVAL_SEED_ROOT + 7, 4)
