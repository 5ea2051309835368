"""Typed, validated configs read from TOML (docs/model.md, preamble).

The one module below every package (duel2d, agents, league, study all import it; it imports
none of them), so that the env package holds only the env.

Every config of the project is a frozen dataclass whose fields mirror one TOML
file key for key. A field declares its allowed values with :func:`param`; a
file or override that names an unknown key, gives a value of the wrong type or
one outside its range is refused with a :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Self


class ConfigError(ValueError):
    """A config key is unknown, of the wrong type or out of range."""


def param(default: Any, doc: str, *, low: float | None = None, high: float | None = None,
          low_open: bool = False, choices: tuple | None = None) -> Any:
    """A config field: its default, a one-line meaning and its allowed range.

    ``low``/``high`` bound a number (or every number inside a tuple value);
    ``low_open`` makes the lower bound strict; ``choices`` lists allowed strings.
    """
    meta = {"doc": doc, "low": low, "high": high, "low_open": low_open, "choices": choices}
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    low, high = meta["low"], meta["high"]
    left = "(" if meta["low_open"] else "["
    lo = "-inf" if low is None else repr(low)
    hi = "inf" if high is None else repr(high)
    return f"in {left}{lo}, {hi}]"


def _coerce(key: str, value: Any, kind: Any, meta: Mapping[str, Any]) -> Any:
    """Check ``value`` against the annotation ``kind`` and the field's range."""
    origin = typing.get_origin(kind)
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected a list of {len(args)} items, got {len(value)}")
        return tuple(_coerce(f"{key}[{i}]", v, a, meta) for i, (v, a) in enumerate(zip(value, args)))
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        if meta["choices"] is not None and value not in meta["choices"]:
            raise ConfigError(f"{key}: {value!r} is not allowed; expected {_range_text(meta)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    else:
        raise TypeError(f"{key}: unsupported config type {kind!r}")
    low, high = meta["low"], meta["high"]
    too_low = low is not None and (value <= low if meta["low_open"] else value < low)
    too_high = high is not None and value > high
    if too_low or too_high:
        raise ConfigError(f"{key}: {value!r} is out of range; expected {_range_text(meta)}")
    return value


@dataclasses.dataclass(frozen=True)
class TomlConfig:
    """Base of every config: validation on construction, TOML in and out."""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = _coerce(f.name, getattr(self, f.name), hints[f.name], f.metadata)
            object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Cross-field rules; subclasses raise :class:`ConfigError` here."""

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Self:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown key(s) {', '.join(unknown)} for {cls.__name__}; "
                              f"known keys: {', '.join(sorted(known))}")
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> Self:
        """Read ``path`` (every key optional, defaults fill the rest), then apply overrides."""
        path = Path(path)
        values = read_toml(path)
        try:
            return cls.from_dict({**values, **overrides})
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None

    def replace(self, **overrides: Any) -> Self:
        """A copy with some keys changed, validated like a file."""
        return type(self).from_dict({**self.to_dict(), **overrides})

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def to_toml(self) -> str:
        """The config as TOML text that :meth:`from_toml` reads back to an equal config."""
        lines = []
        for f in dataclasses.fields(self):
            meta = f.metadata
            bounded = any(meta.get(key) is not None for key in ("choices", "low", "high"))
            allowed = f" ({_range_text(meta)})" if bounded else ""
            lines.append(f"# {f.metadata.get('doc', '')}{allowed}")
            lines.append(f"{f.name} = {toml_value(getattr(self, f.name))}")
        return "\n".join(lines) + "\n"


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file's contents; a missing, unreadable or malformed file is a :class:`ConfigError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"config file is a directory: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None


def toml_value(value: Any) -> str:
    """One value as TOML: bools, numbers, strings, and tuples or lists of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")
