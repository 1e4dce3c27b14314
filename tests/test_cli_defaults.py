"""What the tools do when a user names nothing: the benchmark scenario, held-out seeds,
every subcommand in --help (the seams issue 41 found)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO


def test_the_default_scenario_is_the_benchmark():
    assert DEFAULT_SCENARIO == "congested"


def test_train_defaults_to_the_benchmark_and_names_its_folder():
    from sb3_corridor.training import cli

    parser = cli.build_parser()
    bare = parser.parse_args(["--algo", "mappo"])
    assert cli.settings_from_args(bare).scenario == "congested"
    assert cli.run_name(bare) == "congested-default"
    quick = parser.parse_args(["--preset", "quick"])
    assert cli.run_name(quick) == "congested-quick"
    paper = parser.parse_args(["--algo", "mappo", "--scenario", "paper", "--preset", "quick"])
    assert cli.run_name(paper) == "quick"  # the paper runs keep their names
    assert cli.settings_from_args(paper).scenario == "paper"


def test_evaluate_defaults_to_the_benchmark_and_the_held_out_seeds():
    from sb3_corridor.evaluation import cli

    parser = cli.build_parser()
    args = parser.parse_args([])
    assert args.seed == 1
    assert cli.config_from_args(args).scenario.traffic == "jam"  # congested
    # a --config file names its own scenario (the paper's levels), a flag wins over it
    simple = cli.config_from_args(parser.parse_args(["--config", "simple"]))
    assert simple.scenario.traffic != "jam" and simple.scenario.vehicles == (6, 9)
    both = ["--config", "simple", "--scenario", "congested"]
    flag = cli.config_from_args(parser.parse_args(both))
    assert flag.scenario.traffic == "jam"


def test_tune_and_plot_default_to_the_benchmark():
    from sb3_corridor.plots.cli import build_parser as plot_parser
    from sb3_corridor.tuning.cli import build_parser as tune_parser

    assert tune_parser().parse_args([]).scenario == "congested"
    assert plot_parser().parse_args(["episode"]).scenario == "congested"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["benchmark", "--episodes", "3"], ("benchmark", ["--episodes", "3"])),
        (["--episodes", "3", "benchmark"], ("benchmark", ["--episodes", "3"])),
        (["--models", "x", "headroom", "-v"], ("headroom", ["--models", "x", "-v"])),
        (["--models", "grid", "penetration"], None),  # a folder named grid, then a table
        (["penetration", "--models", "logs"], None),
        (["--out", "r", "grid", "spec.yml"], ("grid", ["--out", "r", "spec.yml"])),
        ([], None),
    ],
)
def test_a_subtool_is_found_wherever_its_name_stands(argv, expected):
    from sb3_corridor.experiments.cli import split_subtool

    assert split_subtool(argv) == expected


def test_experiments_help_lists_every_subcommand(capsys):
    from sb3_corridor.experiments.cli import SUBTOOLS, main
    from sb3_corridor.experiments.tables import EXPERIMENTS

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    out = capsys.readouterr().out
    assert exit_.value.code == 0
    for name in (*EXPERIMENTS, "all", *SUBTOOLS):
        assert name in out, name


@pytest.mark.slow
def test_an_option_before_a_subtool_reaches_it(tmp_path):
    """``experiments --episodes 0 benchmark``: the benchmark's own check answers (it was a
    ``KeyError: 'benchmark'``)."""
    res = subprocess.run(
        [sys.executable, "-m", "sb3_corridor.experiments", "--episodes", "0", "benchmark"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr[-800:]
    assert "Traceback" not in res.stderr and "episodes" in res.stderr


@pytest.mark.slow
@pytest.mark.parametrize("module", ["sb3_corridor.plot", "sb3_corridor.plots"])
def test_both_plot_modules_run(module, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", module, "--help"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-800:]
    assert "episode" in res.stdout and "quality" in res.stdout
