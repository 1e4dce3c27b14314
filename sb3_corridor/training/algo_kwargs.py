"""Algorithm hyperparameters checked before anything starts: known names, sane values.

SB3 accepts ``n_epochs=-1`` (and trains nothing) and reports a misspelt name only when
the model is built, after the simulations started. This module checks the merged
keyword arguments of ``train`` and ``tune`` against the algorithm class's constructor
(following ``**kwargs`` up the class hierarchy, as SB3 passes them on) and the values
of the common hyperparameters against their ranges, in one line naming the field.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

from sb3_corridor.sim.config import ConfigError


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int(v: Any) -> bool:
    return _number(v) and float(v).is_integer()


# YAML 1.1 (PyYAML) reads 1e-3 as text; a schedule cannot come from YAML anyway
_NUMBER_HINT = "a number {} (write 1.0e-3, not 1e-3: YAML reads the latter as text)"

_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "n_steps": (lambda v: _int(v) and v >= 1, "an int >= 1"),
    "batch_size": (lambda v: _int(v) and v >= 1, "an int >= 1"),
    "n_epochs": (lambda v: _int(v) and v >= 1, "an int >= 1"),
    "buffer_size": (lambda v: _int(v) and v >= 1, "an int >= 1"),
    "learning_starts": (lambda v: _int(v) and v >= 0, "an int >= 0"),
    "gradient_steps": (lambda v: _int(v) and (v >= 1 or v == -1), "an int >= 1 (or -1)"),
    "target_update_interval": (lambda v: _int(v) and v >= 1, "an int >= 1"),
    "train_freq": (lambda v: not _number(v) or (_int(v) and v >= 1), "an int >= 1"),
    "learning_rate": (lambda v: _number(v) and v > 0, _NUMBER_HINT.format("> 0")),
    "critic_learning_rate": (lambda v: v is None or (_number(v) and v > 0), "a number > 0"),
    "gamma": (lambda v: _number(v) and 0 < v <= 1, "a number in (0, 1]"),
    "gae_lambda": (lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "clip_range": (lambda v: _number(v) and v > 0, _NUMBER_HINT.format("> 0")),
    "clip_range_vf": (lambda v: v is None or (_number(v) and v > 0), "null or a number > 0"),
    "ent_coef": (lambda v: _number(v) and v >= 0, "a number >= 0"),
    "vf_coef": (lambda v: _number(v) and v >= 0, "a number >= 0"),
    "max_grad_norm": (lambda v: _number(v) and v > 0, "a number > 0"),
    "target_kl": (lambda v: v is None or (_number(v) and v > 0), "null or a number > 0"),
    "huber_delta": (lambda v: _number(v) and v > 0, "a number > 0"),
    "exploration_fraction": (lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "exploration_initial_eps": (lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "exploration_final_eps": (lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "policy_kwargs": (lambda v: v is None or isinstance(v, dict), "a mapping"),
    "option_gamma": (lambda v: v is None or (_number(v) and 0 < v <= 1), "null or in (0, 1]"),
    "option_clip_range": (lambda v: _number(v) and v > 0, "a number > 0"),
    "option_ent_coef": (lambda v: _number(v) and v >= 0, "a number >= 0"),
    "option_vf_coef": (lambda v: _number(v) and v >= 0, "a number >= 0"),
    "option_buffer_size": (lambda v: _int(v) and v >= 2, "an int >= 2"),
    "option_min": (lambda v: _int(v) and v >= 2, "an int >= 2 (and <= option_buffer_size)"),
    "option_objective": (lambda v: v in ("clip", "value"), "clip or value"),
    "option_temperature": (lambda v: _number(v) and v > 0, "a number > 0"),
}


def constructor_arguments(cls: type) -> set[str]:
    """Keyword arguments ``cls(...)`` accepts, through ``**kwargs`` passed to its bases."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters
        names |= {
            n
            for n, p in params.items()
            if p.kind is p.KEYWORD_ONLY or p.kind is p.POSITIONAL_OR_KEYWORD
        }
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            break
    return names - {"self", "policy", "env"}


# constructor arguments the run sets itself (flags, or fixed by the algorithm class)
RESERVED = {
    "_init_setup_model": None,
    "device": "--device",
    "seed": "--seed",
    "tensorboard_log": "-f",
    "verbose": "-v",
    "supported_action_spaces": None,
    "support_multi_env": None,
    "sde_support": None,
    "monitor_wrapper": None,
}


def check_algo_kwargs(algo: str, kwargs: dict[str, Any]) -> None:
    """Raise ``ConfigError`` (one line) for an unknown name or a value out of range."""
    import sb3_corridor.algos as algos

    for key in sorted(set(kwargs) & set(RESERVED)):
        flag = RESERVED[key]
        raise ConfigError(
            f"hyperparams: {key!r} is set by the run"
            + (f"; use {flag}" if flag else ", not a hyperparameter")
        )
    cls = getattr(algos, algos.ALGORITHM_CLASSES[algo][1])
    known = constructor_arguments(cls) - set(RESERVED)
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise ConfigError(
            f"hyperparams: {algo} has no hyperparameter {', '.join(map(repr, unknown))}; "
            f"known: {', '.join(sorted(known))}"
        )
    for key, value in kwargs.items():
        rule = _RULES.get(key)
        if rule is not None and not rule[0](value):
            raise ConfigError(f"hyperparams: {key} must be {rule[1]}, got {value!r}")
    if {"option_min", "option_buffer_size"} & set(kwargs):  # MAPPO's corridor options
        defaults = inspect.signature(cls.__init__).parameters
        least = kwargs.get("option_min", defaults["option_min"].default)
        size = kwargs.get("option_buffer_size", defaults["option_buffer_size"].default)
        if least > size:
            raise ConfigError(
                f"hyperparams: option_min ({least}) must be <= option_buffer_size ({size})"
            )
