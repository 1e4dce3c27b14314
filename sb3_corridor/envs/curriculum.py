"""Curriculum stages (paper Sec. III-E): what a stage is, and the envs a run with them needs.

A stage is a range of traffic (``vehicles``) and CV penetration (``cv_rate``) that the
env samples episodes from, starting at a share of the training budget (so short runs scale
them). A stage may give ``density`` (veh/km/lane, the ``congested`` scenarios) instead of
``vehicles``; it is turned into the vehicle range of the run's road when the stages are
parsed (``parse_stages(..., scenario)``). ``--no-curriculum`` is one stage covering the
whole range (the ablation). ``callbacks.curriculum.CurriculumCallback`` moves a training
through them; :func:`training_envs` gives the envs it trains and validates in.

The paper's three stages, by share of the training budget (10,000 episodes there):

====  ==============  ===========  ============
stage  budget share   vehicles     CV rate
====  ==============  ===========  ============
1     0 - 30 %        6 - 9        0.67 - 1.0
2     30 - 70 %       9 - 12       0.33 - 0.67
3     70 - 100 %      12 - 18      0.0 - 0.33
====  ==============  ===========  ============
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.scenarios import BASE_SCENARIO, PAPER_LEVELS
from sb3_corridor.sim.config import ConfigError, ScenarioConfig, parse_range


@dataclass(frozen=True)
class Stage:
    """One curriculum stage: it starts at ``start`` (fraction of the budget)."""

    start: float
    vehicles: tuple[int, int]
    cv_rate: tuple[float, float]

    @classmethod
    def from_dict(cls, data: dict[str, Any], scenario: ScenarioConfig | None = None) -> Stage:
        """A stage from YAML; ``density`` needs the run's ``scenario`` (road and lanes)."""
        try:
            start = float(data["start"])
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"curriculum stage needs a numeric 'start', got {data!r}") from None
        if not 0.0 <= start < 1.0:
            raise ConfigError(f"curriculum stage start must be in [0, 1), got {start}")
        if ("vehicles" in data) == ("density" in data):
            raise ConfigError(f"curriculum stage needs 'vehicles' or 'density', got {data!r}")
        if "cv_rate" not in data:
            raise ConfigError(f"curriculum stage needs 'cv_rate', got {data!r}")
        if "density" in data:
            base = scenario or ScenarioConfig()
            vehicles = base.replace(density=data["density"]).vehicles
        else:
            vehicles = parse_range(data["vehicles"], "vehicles", int)
        return cls(start, vehicles, parse_range(data["cv_rate"], "cv_rate", float))


PAPER_STAGES = tuple(
    Stage(start, *PAPER_LEVELS[level])
    for start, level in ((0.0, "light"), (0.3, "medium"), (0.7, "heavy"))
)


def uniform_stage(stages: tuple[Stage, ...]) -> tuple[Stage, ...]:
    """The no-curriculum ablation: one stage spanning every stage's ranges."""
    return (
        Stage(
            0.0,
            (min(s.vehicles[0] for s in stages), max(s.vehicles[1] for s in stages)),
            (min(s.cv_rate[0] for s in stages), max(s.cv_rate[1] for s in stages)),
        ),
    )


def parse_stages(
    raw: list[dict[str, Any]] | None, scenario: ScenarioConfig | None = None
) -> tuple[Stage, ...]:
    """Stages from YAML (a list of {start, vehicles or density, cv_rate}); ``None``: the
    paper's."""
    if not raw:
        return PAPER_STAGES
    if not all(isinstance(d, dict) for d in raw):
        raise ConfigError(f"curriculum: expected a list of stage mappings, got {raw!r}")
    stages = tuple(sorted((Stage.from_dict(d, scenario) for d in raw), key=lambda s: s.start))
    if stages[0].start != 0.0:
        raise ConfigError("the first curriculum stage must start at 0")
    return stages


def resolve_curriculum(spec: Any, scenario: ScenarioConfig | None = None) -> tuple[Stage, ...]:
    """Stages from the yml ``curriculum`` value (``paper``, ``none``, list, {uniform: ...});
    ``scenario`` turns stage densities into vehicle ranges."""
    if isinstance(spec, dict) and "uniform" in spec:
        inner = spec["uniform"]
        return uniform_stage(resolve_curriculum(inner if inner != "none" else "paper", scenario))
    if spec in (None, "paper"):
        return parse_stages(None)
    if spec == "none":
        return ()
    if isinstance(spec, list):
        return parse_stages(spec, scenario)
    raise ConfigError(f"curriculum must be 'paper', 'none' or a list of stages, got {spec!r}")


def training_envs(
    env_kwargs: dict[str, Any],
    scenario: str,
    curriculum: Any,
    action_mode: str,
    own_mode: bool,
    eval_kwargs: dict[str, Any],
) -> tuple[EnvConfig, tuple[Stage, ...], EnvConfig]:
    """(training env, curriculum stages, validation env) of a run, checked.

    :param env_kwargs: the run's env options, over ``scenario``'s preset
    :param curriculum: the yml ``curriculum`` value (:func:`resolve_curriculum`)
    :param action_mode: the mode the policy acts in; the env's unless ``env_kwargs`` names
        one and ``own_mode`` is false
    :param own_mode: the policy acts in ``action_mode`` only (a network of its own: a mode
        in ``env_kwargs`` then comes from a block it shares, not from it, and so does a
        ``corridor_commit``, which its modes have no corridor lane for)
    :param eval_kwargs: the validation env's options over the training env's

    With a curriculum, the first stage samples until the schedule file exists, and the
    agent slots hold every stage's largest episode (a mixture's variants too: the second
    EMV's upstream queue adds CVs); each stage is checked against the env's shapes.
    """
    env_kwargs = dict(env_kwargs)
    if scenario != BASE_SCENARIO:  # the preset first, the run's env options over it
        env_kwargs = {"scenario": scenario, **env_kwargs}
    base = EnvConfig.from_kwargs(**env_kwargs).scenario
    stages = resolve_curriculum(curriculum, base)
    if own_mode:  # and without a corridor lane to hold: not the shared block's commitment
        env_kwargs["action_mode"] = action_mode
        env_kwargs.pop("corridor_commit", None)
    env_kwargs.setdefault("action_mode", action_mode)
    if stages:
        env_kwargs.setdefault("vehicles", list(stages[0].vehicles))
        env_kwargs.setdefault("cv_rate", list(stages[0].cv_rate))
        bases = [base, *EnvConfig.from_kwargs(**env_kwargs).variants.values()]
        stage_cvs = (b.replace(vehicles=s.vehicles, cv_rate=s.cv_rate).max_cvs
                     for s in stages for b in bases)  # fmt: skip
        env_kwargs.setdefault("n_agent_slots", max(stage_cvs))
    env = EnvConfig.from_kwargs(**env_kwargs)
    for stage in stages:
        for scen in (env.scenario, *env.variants.values()):
            env.check_sampling(scen.replace(vehicles=stage.vehicles, cv_rate=stage.cv_rate))
    return env, stages, env.replace(schedule_file=None, n_agent_slots=None, **eval_kwargs)
