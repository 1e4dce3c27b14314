"""The YAML spec of an experiment grid (``python -m sb3_corridor.experiments grid SPEC.yml``).

A grid is methods x scenarios x training seeds x budgets, each trained once, then every
trained model and the baselines evaluated on the same episodes at each CV rate::

    name: ablation                  # report stem: <reports>/<name>-<scenario>.md
    out: logs/grids/ablation        # runs/, cells/, logs/ and reports/ go here
    seeds: [0, 1, 2]                # training seeds
    budgets: [4.0e+5]               # agent-steps (n_timesteps) of every run
    scenarios: [congested]          # preset names, or {name, scenario, env_kwargs}
    train: {eval: {freq: 100000}}   # run settings over every method's preset (optional)
    methods:
      hier-gat: {algo: mappo, policy: hier-gat, preset: quick}
      qmix: {algo: qmix, preset: quick, hyperparams: {learning_rate: 5.0e-4}}
    evaluation:
      cv_rates: [0.33, 0.67, 1.0]
      episodes: 100
      seed: 1
      baselines: [empty, nocontrol, throttle, heuristic]

The spec is read with ``yaml.safe_load`` (nothing in it can run code) and validated here,
field by field: a bad value is one :class:`ConfigError` line that names the field
(``methods.qmix.algo: unknown 'dqn'; choose from ...``). The training settings of every
run are resolved and checked in :mod:`sb3_corridor.grid.plan`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import yaml

from sb3_corridor.sim.config import ConfigError

# settings a method (or the spec's ``train`` block) may set over its preset: the run
# settings of hyperparams/<algo>.yml (training.hyperparams.RUN_KEYS) other than the ones
# the grid itself varies (scenario, policy, budget) or merges separately (env_kwargs)
RUN_OVERRIDES = ("n_envs", "curriculum", "eval", "save_freq", "num_threads", "pretrain")
METHOD_FIELDS = (
    "algo", "policy", "preset", "hyperparams", "env_kwargs", "budgets", "label", "train_on"
)  # fmt: skip
TOP_FIELDS = (
    "name",
    "out",
    "reports",
    "seeds",
    "budgets",
    "scenarios",
    "train",
    "methods",
    "evaluation",
)
EVAL_FIELDS = ("cv_rates", "episodes", "seed", "baselines", "model", "env_kwargs")
DEFAULT_BASELINES = ("empty", "nocontrol", "throttle", "heuristic")
# the rows "delay removed" is measured against: every report needs them
REQUIRED_BASELINES = ("empty", "nocontrol")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")  # a folder-name-safe identifier
SPECS_DIR = Path(str(files("sb3_corridor") / "experiments" / "specs"))  # shipped specs


@dataclass(frozen=True)
class MethodSpec:
    """One method (a row of the reports): an algorithm, a policy and a preset.

    :param key: the spec's name of it (row key, part of its run folders' names)
    :param algo: ``mappo``, ``maac``, ``qmix`` or ``trpo``
    :param policy: policy name (``None``: the preset's)
    :param preset: the hyperparameter block (``quick`` -> ``congested-quick`` on
        ``congested``; ``None``: the scenario's blocks only)
    :param hyperparams: algorithm keyword arguments over the preset's
    :param env_kwargs: env options over the preset's and the scenario's
    :param run: run settings over the preset's (``RUN_OVERRIDES``), ``train`` block first
    :param budgets: agent-steps of each of its runs
    :param label: row label in the reports
    :param train_on: a scenario preset to train on instead of each of the grid's
        scenarios (e.g. ``congested-mix``): its runs are trained once and evaluated in
        every scenario's columns, beside the methods trained on each
    """

    key: str
    algo: str
    policy: str | None
    preset: str | None
    hyperparams: dict[str, Any]
    env_kwargs: dict[str, Any]
    run: dict[str, Any]
    budgets: tuple[float, ...]
    label: str
    train_on: ScenarioSpec | None = None


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario the methods are trained and evaluated on.

    :param key: its name in folders and reports
    :param scenario: the named preset (``envs.scenarios``) whose yml blocks apply
    :param env_kwargs: env options over the preset, in training and evaluation
    """

    key: str
    scenario: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EvaluationSpec:
    """The evaluation cells: every row at every CV rate, on one seed list.

    :param cv_rates: CV penetration of each column
    :param episodes: episodes per cell
    :param seed: root of the evaluation seed list (``evaluation.stats.episode_seeds``)
    :param baselines: non-learning rows (``empty`` and ``nocontrol`` always included)
    :param model: which model of a run is evaluated: ``best`` (periodic evaluation's
        pick) or ``final``
    :param env_kwargs: env options of the evaluation over the scenario's
    """

    cv_rates: tuple[float, ...] = (0.33, 0.67, 1.0)
    episodes: int = 100
    seed: int = 1
    baselines: tuple[str, ...] = DEFAULT_BASELINES
    model: str = "best"
    env_kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class GridSpec:
    """A whole grid, validated (:func:`load_spec`).

    :param name: report stem
    :param out: folder of runs, cells, logs and (by default) reports
    :param reports: folder of the reports
    :param seeds: training seeds
    :param scenarios: scenarios, in report order
    :param methods: methods, in report order
    :param evaluation: the evaluation cells
    :param source: the file it was read from
    """

    name: str
    out: Path
    reports: Path
    seeds: tuple[int, ...]
    scenarios: tuple[ScenarioSpec, ...]
    methods: tuple[MethodSpec, ...]
    evaluation: EvaluationSpec
    source: str = ""


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return value


def _unknown(data: dict[str, Any], known: tuple[str, ...], where: str) -> None:
    extra = [str(k) for k in data if k not in known]
    if extra:
        raise ConfigError(
            f"{where}: unknown field(s) {', '.join(sorted(extra))}; known: {', '.join(known)}"
        )


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigError(
            f"{where}: expected a name of letters, digits, '.', '_' or '-', got {value!r}"
        )
    return value


def _list(value: Any, where: str) -> list[Any]:
    if isinstance(value, (list, tuple)) and value:
        return list(value)
    if value is None or isinstance(value, (list, tuple)):
        raise ConfigError(f"{where}: expected a non-empty list")
    return [value]  # a single value stands for a list of one


def _budget(value: Any, where: str) -> float:
    try:  # YAML 1.1 reads 4e5 as text: accept it as the number it spells
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number of agent-steps, got {value!r}") from None
    if isinstance(value, bool) or not (math.isfinite(number) and number >= 1):
        raise ConfigError(f"{where}: expected a finite number >= 1, got {value!r}")
    return number


def _int(value: Any, where: str, low: int, high: int | None = None) -> int:
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value >= high):
        bound = f">= {low}" if high is None else f"in [{low}, {high})"
        raise ConfigError(f"{where}: expected an integer {bound}, got {value!r}")
    return value


def _budgets(value: Any, where: str) -> tuple[float, ...]:
    items = _list(value, where)
    out = tuple(_budget(v, f"{where}[{i}]") for i, v in enumerate(items))
    if len(set(out)) != len(out):
        raise ConfigError(f"{where}: a budget is listed twice")
    return out


def _scenario(value: Any, where: str) -> ScenarioSpec:
    from sb3_corridor.envs.scenarios import SCENARIOS

    if isinstance(value, str):
        value = {"scenario": value}
    data = _mapping(value, where)
    _unknown(data, ("name", "scenario", "env_kwargs"), where)
    preset = data.get("scenario")
    if preset not in SCENARIOS:
        raise ConfigError(
            f"{where}.scenario: unknown {preset!r}; choose from {', '.join(SCENARIOS)}"
        )
    key = _name(data.get("name", preset), f"{where}.name")
    return ScenarioSpec(key, preset, dict(_mapping(data.get("env_kwargs"), f"{where}.env_kwargs")))


def _method(
    key: str, value: Any, train: dict[str, Any], budgets: tuple[float, ...] | None
) -> MethodSpec:
    from sb3_corridor.algos import ALGORITHM_NAMES

    where = f"methods.{key}"
    _name(key, where)
    data = _mapping(value, where)
    _unknown(data, (*METHOD_FIELDS, *RUN_OVERRIDES), where)
    algo = data.get("algo")
    if algo not in ALGORITHM_NAMES:
        raise ConfigError(
            f"{where}.algo: unknown {algo!r}; choose from {', '.join(ALGORITHM_NAMES)}"
        )
    for name in ("policy", "preset", "label"):
        if data.get(name) is not None and not isinstance(data[name], str):
            raise ConfigError(f"{where}.{name}: expected a name, got {data[name]!r}")
    if "budgets" in data:
        budgets = _budgets(data["budgets"], f"{where}.budgets")
    if budgets is None:
        raise ConfigError(f"{where}.budgets: no budget (set 'budgets' here or at the top)")
    run = {**train, **{k: data[k] for k in RUN_OVERRIDES if k in data}}
    train_on = data.get("train_on")
    if train_on is not None:
        train_on = _scenario(train_on, f"{where}.train_on")
    return MethodSpec(
        key=key,
        algo=algo,
        policy=data.get("policy"),
        preset=data.get("preset"),
        hyperparams=dict(_mapping(data.get("hyperparams"), f"{where}.hyperparams")),
        env_kwargs=dict(_mapping(data.get("env_kwargs"), f"{where}.env_kwargs")),
        run=run,
        budgets=budgets,
        label=data.get("label") or key,
        train_on=train_on,
    )


def _evaluation(value: Any) -> EvaluationSpec:
    from sb3_corridor.baselines import BASELINES, is_baseline
    from sb3_corridor.cli_args import MAX_SEED

    data = _mapping(value, "evaluation")
    _unknown(data, EVAL_FIELDS, "evaluation")
    default = EvaluationSpec()
    rates = []
    for i, rate in enumerate(
        _list(data.get("cv_rates", list(default.cv_rates)), "evaluation.cv_rates")
    ):
        ok = isinstance(rate, (int, float)) and not isinstance(rate, bool) and 0 <= rate <= 1
        if not ok:
            raise ConfigError(f"evaluation.cv_rates[{i}]: expected a share in [0, 1], got {rate!r}")
        rates.append(float(rate))
    if len(set(rates)) != len(rates):
        raise ConfigError("evaluation.cv_rates: a rate is listed twice")
    baselines = _list(data.get("baselines", list(default.baselines)), "evaluation.baselines")
    for i, name in enumerate(baselines):
        if not (isinstance(name, str) and is_baseline(name)):
            raise ConfigError(
                f"evaluation.baselines[{i}]: unknown {name!r}; choose from {', '.join(BASELINES)}"
            )
    model = data.get("model", default.model)
    if model not in ("best", "final"):
        raise ConfigError(f"evaluation.model: expected 'best' or 'final', got {model!r}")
    return EvaluationSpec(
        cv_rates=tuple(rates),
        episodes=_int(data.get("episodes", default.episodes), "evaluation.episodes", 1),
        seed=_int(data.get("seed", default.seed), "evaluation.seed", 0, MAX_SEED),
        # empty and nocontrol first: delay removed is measured against them
        baselines=tuple(dict.fromkeys([*REQUIRED_BASELINES, *baselines])),
        model=model,
        env_kwargs=dict(_mapping(data.get("env_kwargs"), "evaluation.env_kwargs")),
    )


def parse_spec(data: Any, source: str = "", out: str | Path | None = None) -> GridSpec:
    """A validated :class:`GridSpec` from the spec's parsed YAML (``out``: a folder that
    replaces the spec's)."""
    from sb3_corridor.cli_args import MAX_SEED

    if not isinstance(data, dict):
        raise ConfigError(f"spec: expected a mapping of {', '.join(TOP_FIELDS)}, got {data!r}")
    _unknown(data, TOP_FIELDS, "spec")
    name = _name(data.get("name", Path(source).stem or "grid"), "name")
    if out is None:
        if not isinstance(data.get("out", f"logs/grids/{name}"), str):
            raise ConfigError(f"out: expected a folder, got {data['out']!r}")
        out = data.get("out", f"logs/grids/{name}")
    out = Path(out)
    reports = data.get("reports", str(out / "reports"))
    if not isinstance(reports, str):
        raise ConfigError(f"reports: expected a folder, got {reports!r}")
    seeds = tuple(
        _int(s, f"seeds[{i}]", 0, MAX_SEED)
        for i, s in enumerate(_list(data.get("seeds", [0]), "seeds"))
    )
    if len(set(seeds)) != len(seeds):
        raise ConfigError("seeds: a seed is listed twice")
    budgets = _budgets(data["budgets"], "budgets") if "budgets" in data else None
    train = _mapping(data.get("train"), "train")
    _unknown(train, RUN_OVERRIDES, "train")
    scenarios = tuple(
        _scenario(s, f"scenarios[{i}]")
        for i, s in enumerate(_list(data.get("scenarios", ["paper"]), "scenarios"))
    )
    if len({s.key for s in scenarios}) != len(scenarios):
        raise ConfigError("scenarios: two scenarios have the same name (give one a 'name')")
    methods_data = _mapping(data.get("methods"), "methods")
    if not methods_data:
        raise ConfigError("methods: expected a mapping of method name -> {algo, policy, preset}")
    methods = tuple(_method(str(k), v, train, budgets) for k, v in methods_data.items())
    evaluation = _evaluation(data.get("evaluation"))
    clash = {m.key for m in methods} & set(evaluation.baselines)
    if clash:
        raise ConfigError(f"methods.{sorted(clash)[0]}: the name of a baseline row; rename it")
    return GridSpec(name, out, Path(reports), seeds, scenarios, methods, evaluation, source)


def spec_file(name_or_path: str | Path) -> Path:
    """A spec by path, or a shipped one by name (``ablation`` or ``ablation.yml``: the
    files of ``SPECS_DIR``, there in a wheel install too)."""
    path = Path(name_or_path)
    if path.exists() or path.parent != Path("."):
        return path
    shipped = SPECS_DIR / (path.name if path.suffix else f"{path.name}.yml")
    return shipped if shipped.exists() else path


def load_spec(path: str | Path, out: str | Path | None = None) -> GridSpec:
    """Read and validate a spec file (or a shipped spec's name, :func:`spec_file`) with
    ``yaml.safe_load``; errors are one-line :class:`ConfigError`\\ s naming the field."""
    path = spec_file(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"spec: cannot read {path}: {err.strerror or err}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        first = " ".join(str(err).split())
        raise ConfigError(f"spec: {path} is not valid YAML: {first}") from None
    return parse_spec(data, str(path), out)
