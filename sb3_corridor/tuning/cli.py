"""``python -m sb3_corridor.tune``: Optuna study over reward weights and hyperparameters.

Examples::

    python -m sb3_corridor.tune --algo mappo --preset quick --n-trials 20 --n-jobs 2 \\
        -n 100000 --eval-freq 25000 --eval-episodes 10
    python -m sb3_corridor.tune --algo mappo --preset quick --n-trials 20     # continue
    python -m sb3_corridor.tune --algo mappo --preset quick --n-trials 0 \\
        --export hyperparams/mappo.yml                                         # best -> yml
    # many machines, one study: the same --study-name and an RDB URL on every machine
    python -m sb3_corridor.tune --algo mappo --storage postgresql://user@host/optuna \\
        --study-name corridor --n-trials 100 --n-jobs 2

    # the report: trials, best vs preset, importances, the held-out check (cells cached)
    python -m sb3_corridor.tune --algo mappo --scenario congested --preset quick \\
        --n-trials 0 --report reports/tuning.md

A study lives in ``<log-folder>/tune/<algo>/<study-name>/`` (``journal.log`` = the
embedded storage, one folder per trial run). Rerunning the same command continues it:
finished trials are kept and only the missing ones run. A new study's first trial is the
preset itself (its baseline under the same protocol; ``--no-baseline`` leaves it out), and
every trial is scored on the same validation episodes. ``--export`` writes the best
trial into the given YAML as a ``tuned`` block, used with ``--preset tuned``;
``--report`` writes ``tuning/report.py``'s report (adopt the best trial only if it says so).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sb3_corridor.algos import ALGORITHM_NAMES
from sb3_corridor.cli_args import add_device, positive_number, seed, size_threads
from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO, SCENARIOS
from sb3_corridor.sim.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.tune",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", default="mappo", choices=ALGORITHM_NAMES)
    p.add_argument("--preset", help="hyperparameter block the trials start from")
    p.add_argument(
        "-conf", "--conf-file", help="hyperparameter YAML (default hyperparams/<algo>.yml)"
    )
    p.add_argument("--n-trials", type=int, default=20, help="finished trials wanted (default 20)")
    p.add_argument("--n-jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument(
        "-n", "--n-timesteps", type=positive_number, default=1e5, help="budget per trial"
    )
    p.add_argument("--eval-freq", type=float, default=25_000, help="timesteps between evaluations")
    p.add_argument(
        "--time-budget",
        type=positive_number,
        metavar="MIN",
        help="wall-clock minutes per trial: it stops at its first evaluation after them",
    )
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--n-envs", type=int, help="simulations per trial (default: from yml)")
    p.add_argument("--env-kwargs", nargs="+", default=[], metavar="KEY:VALUE")
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        choices=tuple(SCENARIOS),
        help=f"named scenario preset trials train on (default {DEFAULT_SCENARIO}, the "
        "benchmark; paper: the paper's scenario)",
    )
    add_device(p)
    p.add_argument("--study-name", help="default: <algo>_<preset>")
    p.add_argument("--storage", help="RDB URL (postgresql://..., sqlite:///...) or journal file")
    p.add_argument("--sampler", choices=("tpe", "random"), default="tpe")
    p.add_argument("--pruner", choices=("median", "halving", "none"), default="median")
    p.add_argument(
        "--pruner-warmup",
        type=int,
        metavar="K",
        help="median pruner: prune no trial before its K-th evaluation (default: a third "
        "of the evaluations -n allows, rl-zoo's choice; 0 prunes at the first)",
    )
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("-f", "--log-folder", default="logs")
    p.add_argument("--export", metavar="YML", help="write the best trial as a 'tuned' block")
    p.add_argument(
        "--report",
        metavar="MD",
        help="write the study's report (Markdown + JSON beside it), with the held-out check",
    )
    p.add_argument(
        "--heldout-episodes",
        type=int,
        default=100,
        help="episodes per CV rate of the report's held-out check (default 100)",
    )
    p.add_argument(
        "--heldout-seed",
        type=seed,
        default=1,
        help="root of the held-out seed list (default 1, the benchmark's)",
    )
    p.add_argument(
        "--no-baseline",
        action="store_true",
        help="do not enqueue the preset itself as a new study's first trial",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def pruner_warmup(evaluations: int | None, settings: Any) -> int:
    """The median pruner's warm-up in agent-steps (the unit trials report in): the
    first ``evaluations`` periodic evaluations prune nothing; ``None``: a third of the
    evaluations the budget allows (rl-zoo's ``n_evaluations // 3``). Pruning from the
    first evaluation on (50k agent-steps, about a minute on ``congested``) stopped most
    trials of the first ``congested`` study there, on 10 noisy episodes, where the preset
    itself would have been stopped (``reports/findings.md``, "The Optuna study")."""
    if evaluations is None:
        evaluations = settings.n_timesteps // settings.eval_freq // 3
    if evaluations < 0:
        raise ConfigError(f"--pruner-warmup must be >= 0, got {evaluations}")
    return evaluations * settings.eval_freq


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    size_threads(parser)
    try:
        import optuna  # noqa: F401
    except ImportError:
        parser.error("tune needs optuna: pip install 'sb3_corridor[tune]'")
    from sb3_corridor.envs.options import parse_env_kwargs
    from sb3_corridor.training.hyperparams import load_hyperparams, preset_block
    from sb3_corridor.tuning.export import best_block, export_block
    from sb3_corridor.tuning.objective import TuneSettings, baseline_trial, trial_run
    from sb3_corridor.tuning.report import PRESET_ATTR, SETTINGS_ATTR, settings_line
    from sb3_corridor.tuning.study import (
        StorageError,
        config_errors,
        finished,
        open_study,
        run_workers,
    )

    for name in ("n_trials", "n_jobs", "n_timesteps", "eval_freq", "eval_episodes",
                 "heldout_episodes"):  # fmt: skip
        value = getattr(args, name)
        if value < (0 if name == "n_trials" else 1):
            low = 0 if name == "n_trials" else 1
            parser.error(f"--{name.replace('_', '-')} must be >= {low}")
    default_name = f"{args.algo}_{args.preset or 'default'}"
    if args.scenario != "paper":
        default_name = f"{args.algo}_{args.scenario}_{args.preset or 'default'}"
    name = args.study_name or default_name
    study_dir = str(Path(args.log_folder) / "tune" / args.algo / name)
    try:
        report_path = writable_report(args.report) if args.report else None
        # fail early on a bad preset
        load_hyperparams(args.algo, args.preset, args.conf_file, args.scenario)
        settings = TuneSettings(
            algo=args.algo,
            study_dir=study_dir,
            n_timesteps=int(args.n_timesteps),
            eval_freq=int(args.eval_freq),
            eval_episodes=args.eval_episodes,
            preset=args.preset,
            conf_file=args.conf_file,
            scenario=args.scenario,
            n_envs=args.n_envs,
            device=args.device,
            env_kwargs=parse_env_kwargs(args.env_kwargs),
            seed=args.seed,
            time_budget=None if args.time_budget is None else 60.0 * args.time_budget,
        )
        trial_run(settings, 0)  # the fixed settings, before any worker or SUMO starts
        warmup = pruner_warmup(args.pruner_warmup, settings)
        study_args = (name, args.storage, study_dir, args.sampler, args.pruner, args.seed, warmup)
        study = open_study(*study_args)  # the storage answers
        start = len(study.get_trials(deepcopy=False))
    except (ConfigError, StorageError) as err:
        parser.error(str(err))
    if start == 0 and args.n_trials and not args.no_baseline:
        params, outside = baseline_trial(settings)
        if outside:
            print(f"the preset is not in the search space ({', '.join(outside)}): no "
                  "baseline trial")  # fmt: skip
        else:  # trial 0: the preset itself, scored like every other trial
            study.enqueue_trial(params, user_attrs={PRESET_ATTR: True})
    if args.n_trials:
        study.set_user_attr(SETTINGS_ATTR, settings_line(settings, args, warmup))
        study = run_workers(settings, study_args, args.n_trials, args.n_jobs, not args.no_progress)
    else:
        study = open_study(*study_args)
    print(f"study {name!r}: {finished(study)} finished trials ({study_dir})")
    errors = config_errors(study, since=start)
    if errors:  # a sampled value the env or the algorithm refuses: fix the search space
        print(f"error: {len(errors)} trial(s) failed on their configuration: {errors[-1]}",
              file=sys.stderr)  # fmt: skip
        return 1
    if args.n_trials and finished(study) < args.n_trials:
        print(f"error: {finished(study)} of {args.n_trials} trials finished; the others "
              "failed (see the warnings above)", file=sys.stderr)  # fmt: skip
        return 1
    try:
        best = study.best_trial
    except ValueError:  # nothing finished: there is no answer to report or export
        print(
            f"error: study {name!r} has no completed trial ({study_dir}); --n-trials 0 only "
            "reports or exports a study's best trial: run some with --n-trials N",
            file=sys.stderr,
        )
        return 1
    print(f"best trial #{best.number}: score {best.value:.3f}")
    for key, value in best.params.items():
        print(f"  {key}: {value}")
    if args.export:
        try:
            block = best_block(
                args.algo, study, preset_block(args.algo, args.preset, args.conf_file)
            )
        except ValueError as err:
            parser.error(str(err))
        comment = f"best trial #{best.number} of study {name!r} (score {best.value:.3f})"
        print(f"wrote the 'tuned' block of {export_block(args.export, block, comment)}")
    if args.report:
        from sb3_corridor.tuning.report import build, write

        data = build(study, settings, args, sys.argv[1:] if argv is None else argv, report_path)
        md, js = write(data, report_path)
        check = data["heldout"]
        print(f"report: {md} ({js}); {check if isinstance(check, str) else check['verdict']}")
    return 0


def writable_report(path: str) -> Path:
    """``--report``'s path, its folder created (a one-line ``ConfigError`` if it cannot be)."""
    out = Path(path)
    if out.suffix != ".md":
        raise ConfigError(f"--report: expected a .md file, got {path!r}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--report: cannot create {str(out.parent)!r}: {err.strerror}") from None
    return out


if __name__ == "__main__":
    sys.exit(main())
