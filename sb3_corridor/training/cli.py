"""``python -m sb3_corridor.train``: train a corridor policy, zoo style, resumable.

Examples::

    python -m sb3_corridor.train --algo mappo --preset quick      # congested, ~13 min
    python -m sb3_corridor.train --algo mappo --scenario paper --preset quick
    python -m sb3_corridor.train --algo mappo --policy flat-gat -n 200000 --seed 1 \\
        --env-kwargs hv_sigma:0.3 --no-curriculum
    python -m sb3_corridor.train --algo mappo --preset quick --resume     # after a crash
    python -m sb3_corridor.train --from-run logs/mappo/congested-quick_1 --seed 1  # again
    python -m sb3_corridor.train --algo maac --preset quick               # baselines:
    python -m sb3_corridor.train --algo qmix --preset quick               #   same budget,
    python -m sb3_corridor.train --algo trpo --preset quick               #   curriculum
    python -m sb3_corridor.train --algo mappo --preset quick -params gae_lambda:0  # w/o GAE

The scenario is ``congested`` (the benchmark) unless ``--scenario`` names another
(``paper`` for the paper's tables). Outputs go to
``<log-folder>/<algo>/<scenario>-<preset>_<N>/`` (``<preset>_<N>`` on paper, as before):
``final_model.zip``,
``best_model.zip`` (periodic evaluation on fixed seeds, in its own process),
``checkpoints/``, ``run_state.json``, ``config.yml``, ``monitor.csv``, ``evaluations.json``
and tensorboard logs (``tb/``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_corridor.algos import ALGORITHM_NAMES
from sb3_corridor.cli_args import (
    add_allow_pickle,
    add_device,
    positive_number,
    seed,
    size_threads,
)
from sb3_corridor.sim.config import ConfigError

if TYPE_CHECKING:
    from sb3_corridor.training.settings import RunSettings


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (rl-zoo3 flag names where they exist)."""
    from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO, SCENARIOS
    from sb3_corridor.policies import POLICY_ALIASES

    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", help=f"algorithm: {', '.join(ALGORITHM_NAMES)} (default mappo)")
    p.add_argument(
        "--policy",
        choices=[*POLICY_ALIASES, "maac", "qmix"],
        help="policy (default: from yml); maac / qmix are those algorithms' own networks",
    )
    p.add_argument("-n", "--n-timesteps", type=positive_number, help="budget in agent-steps")
    p.add_argument("--seed", type=seed, help="random seed (default 0)")
    p.add_argument("-f", "--log-folder", default="logs", help="log folder (default logs)")
    p.add_argument("--n-envs", type=int, help="simulations, one process each")
    p.add_argument(
        "-conf", "--conf-file", help="hyperparameter YAML (default hyperparams/<algo>.yml)"
    )
    p.add_argument("--preset", help="hyperparameter block to apply over 'default' (quick, paper)")
    p.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        help=f"named scenario preset (default {DEFAULT_SCENARIO}, the benchmark; paper: the "
        "paper's scenario, for its tables); other than paper, the yml's '<scenario>' and "
        "'<scenario>-<preset>' blocks apply (e.g. congested-quick)",
    )
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="env options, e.g. hv_sigma:0.3 reward_weights:[5,2,1,0.5,0.2]",
    )
    p.add_argument(
        "-params",
        "--hyperparams",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="override algorithm hyperparameters, e.g. gae_lambda:0 n_epochs:5",
    )
    p.add_argument("--eval-freq", type=int, help="timesteps between evaluations")
    p.add_argument("--eval-episodes", type=int, help="episodes per evaluation")
    p.add_argument("--save-freq", type=int, help="timesteps between checkpoints")
    p.add_argument(
        "--num-threads",
        type=int,
        help="torch threads of the trainer process (default: the yml's num_threads, else "
        "SB3_CORRIDOR_THREADS, else 1: more only pays on cores nothing else uses; "
        "docs/performance.md, 'Shared cores')",
    )
    add_device(p)
    p.add_argument(
        "--pretrain",
        metavar="RULE",
        help="warm start: clone a rule (e.g. heuristic) into the actor and fit the critic "
        "to its returns before RL; a YAML mapping sets its options, e.g. "
        "'{rule: heuristic, epochs: 20}' (training.pretrain.PretrainSettings)",
    )
    p.add_argument(
        "--no-curriculum",
        action="store_true",
        help="sample uniformly over all curriculum stages (ablation)",
    )
    p.add_argument(
        "--from-run",
        metavar="RUN",
        help="a new run with the settings of a saved run (its folder or config.yml), "
        "resolved again from that file alone; only --seed and -n may change them",
    )
    p.add_argument(
        "--resume",
        nargs="?",
        const="latest",
        metavar="RUN_DIR",
        help="continue a killed run with the settings in its config.yml (default: the "
        "latest run of this algo/preset); only -n may change, to extend the budget",
    )
    add_allow_pickle(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("-v", "--verbose", type=int, default=1, help="verbosity (default 1)")
    return p


def _positive(parser: argparse.ArgumentParser, name: str, value: Any) -> None:
    if value is not None and value <= 0:
        parser.error(f"--{name} must be > 0, got {value}")


# flags that shape a run; a resumed run keeps what its config.yml says (-n may extend it)
RUN_FLAGS = {
    "policy": "--policy",
    "seed": "--seed",
    "n_envs": "--n-envs",
    "conf_file": "--conf-file",
    "env_kwargs": "--env-kwargs",
    "hyperparams": "-params",
    "eval_freq": "--eval-freq",
    "eval_episodes": "--eval-episodes",
    "save_freq": "--save-freq",
    "num_threads": "--num-threads",
    "device": "--device",
    "no_curriculum": "--no-curriculum",
    "pretrain": "--pretrain",
}
NOT_GIVEN = (None, [], False)  # argparse defaults of RUN_FLAGS


def check_resume_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit when a resume is given flags that would change the run it continues."""
    given = [flag for name, flag in RUN_FLAGS.items() if getattr(args, name) not in NOT_GIVEN]
    if given:
        parser.error(
            f"resume: a resumed run keeps the settings in its config.yml; drop {', '.join(given)} "
            "(or start a new run)"
        )


def settings_from_run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> RunSettings:
    """The settings of ``--from-run``: the saved run's ``config.yml``, ``--seed`` and ``-n``
    over it (any other flag that shapes a run is refused)."""
    from sb3_corridor.training.settings import RunSettings

    given = [flag for name, flag in RUN_FLAGS.items()
             if name != "seed" and getattr(args, name) not in NOT_GIVEN]  # fmt: skip
    given += [f"--{name}" for name in ("algo", "preset", "scenario", "resume")
              if getattr(args, name) is not None]  # fmt: skip
    if given:
        parser.error(
            f"from-run: the run's settings come from its config.yml; drop {', '.join(given)} "
            "(--seed and -n may change)"
        )
    return RunSettings.from_config(args.from_run, args.n_timesteps).with_seed(args.seed)


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """The settings of a new run: yml preset, then the flags (``training.settings``)."""
    from sb3_corridor.envs.options import parse_env_kwargs
    from sb3_corridor.training.settings import build_settings

    keys = ("policy", "n_timesteps", "n_envs", "save_freq", "num_threads", "device")
    overrides = {key: getattr(args, key) for key in keys}
    if args.pretrain is not None:
        overrides["pretrain"] = parse_env_kwargs([f"pretrain:{args.pretrain}"], "pretrain")[
            "pretrain"
        ]
    return build_settings(
        args.algo,
        args.preset,
        scenario_of(args),
        conf_file=args.conf_file,
        seed=0 if args.seed is None else args.seed,
        algo_overrides=parse_env_kwargs(args.hyperparams, "hyperparams"),
        run_overrides=overrides,
        eval_overrides={"freq": args.eval_freq, "episodes": args.eval_episodes},
        env_kwargs=parse_env_kwargs(args.env_kwargs),
        uniform_curriculum=args.no_curriculum,
    )


def scenario_of(args: argparse.Namespace) -> str:
    """The scenario a new run trains on: ``--scenario``, else the benchmark."""
    from sb3_corridor.envs.scenarios import DEFAULT_SCENARIO

    return args.scenario or DEFAULT_SCENARIO


def run_name(args: argparse.Namespace) -> str:
    """The run folder's name before ``_<N>``: ``<scenario>-<preset>`` (``<preset>`` on
    paper, as the paper's runs have always been named), ``default`` for no preset."""
    name = args.preset or "default"
    scenario = scenario_of(args)
    return name if scenario == "paper" else f"{scenario}-{name}"


def writable_folder(parser: argparse.ArgumentParser, folder: Path) -> None:
    """Create ``folder`` (a new run's parent) or stop with one line saying why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        parser.error(f"log-folder: cannot create {str(folder)!r}: {err.strerror or err}")
    if not os.access(folder, os.W_OK | os.X_OK):
        parser.error(f"log-folder: {str(folder)!r} is not writable")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    size_threads(parser, args.num_threads if args.num_threads else None)
    from sb3_corridor.training.run import TrainingRun, run_folder  # imports torch: after sizing

    if args.from_run is not None:
        return train_from_run(parser, args)
    explicit_algo, args.algo = args.algo, args.algo or "mappo"
    if args.algo not in ALGORITHM_NAMES:
        parser.error(f"algo: unknown {args.algo!r}; choose from {', '.join(ALGORITHM_NAMES)}")
    for name in ("n_envs", "eval_freq", "eval_episodes", "save_freq", "num_threads"):
        _positive(parser, name.replace("_", "-"), getattr(args, name))
    try:
        # --scenario picks the run `--resume` continues (its latest of that name); the run
        # itself keeps its config.yml's scenario
        run_dir, resuming = run_folder(args.log_folder, args.algo, run_name(args), args.resume)
        if not resuming:
            writable_folder(parser, run_dir.parent)
        if resuming and (run_dir / "config.yml").exists():
            check_resume_flags(parser, args)
            training = TrainingRun.resume(
                run_dir,
                args.n_timesteps,
                verbose=args.verbose,
                algo=explicit_algo,
                allow_pickle=args.allow_pickle,
            )
            saved = training.settings.scenario
            if args.scenario is not None and args.scenario != saved:
                parser.error(
                    f"resume: {run_dir} trains on {saved!r}, not --scenario {args.scenario}"
                )
        else:
            training = TrainingRun(
                settings_from_args(args), run_dir, resume=resuming, verbose=args.verbose,
                allow_pickle=args.allow_pickle,
            )  # fmt: skip
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    return train_and_report(parser, args, training, run_dir)


def train_from_run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """``--from-run``: a new run numbered beside the saved one, with its settings."""
    from sb3_corridor.run_config import config_path
    from sb3_corridor.training.run import TrainingRun, run_folder

    try:
        settings = settings_from_run(parser, args)
        path = config_path(args.from_run)  # a run folder's file: named as the run, else its own
        name = path.parent.name.rsplit("_", 1)[0] if path.name == "config.yml" else path.stem
        run_dir, _ = run_folder(args.log_folder, settings.algo, name, None)
        writable_folder(parser, run_dir.parent)
        training = TrainingRun(
            settings, run_dir, verbose=args.verbose, allow_pickle=args.allow_pickle
        )
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    return train_and_report(parser, args, training, run_dir)


def train_and_report(
    parser: argparse.ArgumentParser, args: argparse.Namespace, training: Any, run_dir: Path
) -> int:
    """Train, then say where the models are and how to evaluate them."""
    from sb3_corridor.envs.vec import WorkerFailure

    try:
        training.train(progress_bar=not args.no_progress)
    except ConfigError as err:
        parser.error(str(err))
    except WorkerFailure as err:
        parser.exit(1, f"{parser.prog}: {err} ({run_dir})\n")
    best = run_dir / "best_model.zip"
    scenario = training.settings.scenario
    where = "--vehicles 9-12" if scenario == "paper" else f"--scenario {scenario}"
    print(
        f"\nrun folder: {run_dir}\nbest model: {best}\nevaluate it with:\n"
        f"  python -m sb3_corridor.evaluate --policy {best} nocontrol throttle heuristic empty "
        f"{where} --cv-rate 0.67"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
