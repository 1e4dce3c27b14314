"""Env options from the command line and YAML presets (shared by the CLIs)."""

from __future__ import annotations

from typing import Any

from sb3_corridor.sim.config import ConfigError


def load_preset(path: str) -> dict[str, Any]:
    """Flat env options from a YAML preset file, or a shipped one by name (``simple``,
    ``zoo_configs/simple.yml``: ``resources.ZOO_CONFIGS_DIR``)."""
    import yaml

    from sb3_corridor.resources import zoo_config

    path = str(zoo_config(path))
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except OSError as err:
        raise ConfigError(f"config: cannot read {path!r}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"config: {path!r} is not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config: {path!r} must hold a mapping of env options")
    return data


def parse_env_kwargs(items: list[str], flag: str = "env-kwargs") -> dict[str, Any]:
    """``["lanes:3", "bluelight:true"]`` -> ``{"lanes": 3, "bluelight": True}``."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ConfigError(f"{flag}: expected KEY:VALUE, got {item!r}")
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError as err:
            reason = str(getattr(err, "problem", None) or "not valid YAML")
            raise ConfigError(f"{flag}: {key}: {value!r} is not a YAML value ({reason})") from None
    return out
