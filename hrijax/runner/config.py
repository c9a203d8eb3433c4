"""Typed, validated experiment configs loaded from TOML (``configs/<name>.toml``).

Each experiment declares a frozen dataclass of its settings with the thesis' values
as defaults. A TOML file may override any field at top level and hold a ``[quick]``
table with the overrides that make a fast run; ``--set key=value`` overrides last.
An unknown key, a value of the wrong type or one that the config's ``validate``
rejects is a :class:`ConfigError` (a ``ValueError``) naming the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path

__all__ = ["ConfigError", "apply_overrides", "config_to_dict", "load_config", "parse_set"]


class ConfigError(ValueError):
    """A bad experiment config: unknown key, wrong type or rejected value (the command
    line reports it without a traceback; any other error inside a run is a bug)."""


def _coerce(name: str, value, annotation):
    origin = typing.get_origin(annotation)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"config key {name!r} must be a list, got {value!r}")
        (inner, *_rest) = typing.get_args(annotation)
        return tuple(_coerce(f"{name}[{i}]", v, inner) for i, v in enumerate(value))
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config key {name!r} must be a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key {name!r} must be an integer, got {value!r}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key {name!r} must be true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key {name!r} must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config annotation {annotation!r} for {name!r}")


def apply_overrides(config, overrides: dict, *, source: str = "overrides"):
    """A copy of dataclass ``config`` with ``overrides`` validated and applied."""
    hints = typing.get_type_hints(type(config))
    fields = {f.name for f in dataclasses.fields(config)}
    values = {}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(
                f"unknown config key {key!r} in {source}; valid keys: {sorted(fields)}"
            )
        values[key] = _coerce(key, value, hints[key])
    new = dataclasses.replace(config, **values)
    validate = getattr(new, "validate", None)
    if validate is not None:
        try:
            validate()
        except ConfigError:
            raise
        except ValueError as err:
            raise ConfigError(f"{source}: {err}") from err
    return new


def parse_set(items) -> dict:
    """``["k=v", ...]`` (TOML values; bare words are strings) -> dict."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out


def load_config(cls, path: Path | None, *, quick: bool = False, overrides=None):
    """Defaults of ``cls`` <- TOML file <- its ``[quick]`` table <- ``overrides``."""
    config = cls()
    if path is not None and Path(path).exists():
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as err:
                raise ConfigError(f"{path} is not valid TOML: {err}") from err
        quick_table = data.pop("quick", {})
        config = apply_overrides(config, data, source=str(path))
        if quick:
            config = apply_overrides(config, quick_table, source=f"{path} [quick]")
    if overrides:
        config = apply_overrides(config, overrides, source="--set")
    return config


def config_to_dict(config) -> dict:
    return {
        k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()
    }
