"""Bad seeds and budgets are one argparse error line in every CLI, before anything starts."""

from __future__ import annotations

import pytest

from sb3_corridor import diagnose, tune
from sb3_corridor.evaluation import cli as evaluate
from sb3_corridor.experiments import benchmark
from sb3_corridor.experiments import cli as experiments
from sb3_corridor.plots import cli as plot
from sb3_corridor.training import cli as train

CASES = [
    (train.main, ["--seed", "-1"], "argument --seed"),
    (train.main, ["-n", "inf"], "argument -n/--n-timesteps"),
    (train.main, ["-n", "nan"], "argument -n/--n-timesteps"),
    (train.main, ["--seed", "abc"], "argument --seed"),
    (tune.main, ["--seed", "-1"], "argument --seed"),
    (tune.main, ["-n", "inf"], "argument -n/--n-timesteps"),
    (evaluate.main, ["--seed", "-5"], "argument --seed"),
    (experiments.main, ["penetration", "--seed", "-5"], "argument --seed"),
    (benchmark.main, ["--seed", "99999999999"], "argument --seed"),
    (plot.main, ["episode", "--seed", "-1"], "argument --seed"),
    (diagnose.main, ["traffic", "--seed", "-1"], "argument --seed"),
]


@pytest.mark.parametrize(("main", "argv", "field"), CASES)
def test_a_bad_seed_or_budget_is_one_line(main, argv, field, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and field in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1
