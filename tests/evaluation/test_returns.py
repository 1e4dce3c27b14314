"""``diagnose returns``: the baselines' returns under a run's training reward."""

from __future__ import annotations

import json

import pytest
import yaml

from sb3_corridor import diagnose
from sb3_corridor.envs.config import EnvConfig


@pytest.mark.slow
def test_returns_rank_the_policies_under_the_run_s_reward(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    env = EnvConfig.from_kwargs(vehicles="6-8", time_limit=60.0, time_penalty=9.0).to_dict()
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "mappo", "env": env}))
    out = tmp_path / "r.json"
    code = diagnose.main(["returns", str(run), "--vehicles", "8", "--cv-rate", "1.0",
                          "--episodes", "2", "--no-progress", "--json", str(out)])  # fmt: skip
    assert code == 0
    rows = {r["policy"]: r for r in json.loads(out.read_text())}
    assert set(rows) == {"nocontrol", "throttle", "heuristic"}  # no model in the folder
    for r in rows.values():
        # the return is the weighted terms minus the time penalty, summed over the episode
        steps = r["term_sum"]["emv_progress"] / r["term_step"]["emv_progress"]
        assert r["return"] < 0 and steps > 0
    # with a time penalty a quicker EMV earns more
    by_time = sorted(rows.values(), key=lambda r: r["t_emv"])
    assert by_time[0]["return"] >= by_time[-1]["return"]
    assert "| heuristic |" in capsys.readouterr().out


def test_a_run_without_config_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit):
        diagnose.main(["returns", str(tmp_path)])
    assert "config.yml does not exist" in capsys.readouterr().err


def test_without_flags_the_run_s_own_traffic_is_kept(tmp_path, monkeypatch):
    """A congested run's density and CV rate stay its own unless --vehicles / --cv-rate
    are given (they were replaced by the yield-signal defaults, 9-12 vehicles)."""
    from sb3_corridor.evaluation import returns

    run = tmp_path / "run"
    run.mkdir()
    env = EnvConfig.from_kwargs(scenario="congested", cv_rate=0.33).to_dict()
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "mappo", "env": env}))
    seen = []
    monkeypatch.setattr(returns, "episode_returns", lambda p, config, *a: seen.append(config) or [])
    monkeypatch.setattr(returns, "format_rows", lambda rows: "")
    assert diagnose.main(["returns", str(run), "--episodes", "1", "--no-progress"]) == 0
    assert diagnose.main(["returns", str(run), "--episodes", "1", "--vehicles", "8"]) == 0
    own, given = (c.scenario for c in seen)
    assert own.density == EnvConfig.from_kwargs(scenario="congested").scenario.density
    assert own.cv_rate == (0.33, 0.33) == given.cv_rate and given.vehicles == (8, 8)


@pytest.mark.parametrize("scenario, informed", [("congested", False), ("congested-incident", True)])
def test_a_variant_run_s_returns_include_the_informed_rule(
    tmp_path, monkeypatch, scenario, informed
):
    """The rule that knows the variant is the one to rank against on a variant (or the
    mixture); on a plain scenario it is the rule itself and is left out."""
    from sb3_corridor.evaluation import returns

    run = tmp_path / "run"
    run.mkdir()
    env = EnvConfig.from_kwargs(scenario=scenario).to_dict()
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "mappo", "env": env}))
    seen = []
    monkeypatch.setattr(returns, "episode_returns", lambda p, *a: seen.append(p) or [])
    monkeypatch.setattr(returns, "format_rows", lambda rows: "")
    assert diagnose.main(["returns", str(run), "--episodes", "1", "--no-progress"]) == 0
    assert ("informed" in seen[0]) == informed
