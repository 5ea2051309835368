"""The command line's argument types, and its options made from config fields.

An option that sets a field of a config dataclass (tomlconfig.param) is made by
:func:`config_option` from that field: its type and range, its choices, its default and its
one-line doc, so that no default or range is written a second time here.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Callable
from typing import Any

from agents.methods import SEED_MAX, RunSpec
from tomlconfig import TomlConfig

MOST_SEEDS = 1000   # a seed count is a request for that many runs: far past any study, a typo for a seed


def count(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer of at least ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    return parse


def seed_arg(text: str) -> int:
    """An argparse type: a seed in [0, 2^32 - 1]."""
    value = count(0)(text)
    if value > SEED_MAX:
        raise argparse.ArgumentTypeError(f"a seed must be in [0, {SEED_MAX}] (32 bits), got {value}")
    return value


def parse_seeds(text: str) -> list[int]:
    """An argparse type: ``10`` is a count (seeds 0..9, at most :data:`MOST_SEEDS` of them); ``0,3,7``
    (any comma) is a list of seeds, each in [0, 2^32 - 1] as for ``--seed`` (:func:`seed_arg`)."""
    if "," in text:
        seeds = [seed_arg(part.strip()) for part in text.split(",") if part.strip()]
        if not seeds:
            raise argparse.ArgumentTypeError(f"expected a count or a comma-separated list of seeds, got {text!r}")
        return sorted(set(seeds))
    try:
        number = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a count or a comma-separated list of seeds, got {text!r}"
                                         ) from None
    if not 1 <= number <= MOST_SEEDS:
        hint = f" (the one seed {number}: write {number},)" if MOST_SEEDS < number <= SEED_MAX else ""
        raise argparse.ArgumentTypeError(f"a seed count must be in [1, {MOST_SEEDS}], got {number}{hint}")
    return list(range(number))


def names(text: str) -> list[str]:
    """An argparse type: a comma-separated list, blanks dropped."""
    return [name.strip() for name in text.split(",") if name.strip()]


def config_field(config: type[TomlConfig], key: str) -> dataclasses.Field:
    """The dataclass field ``key`` of ``config``, with its param metadata."""
    for f in dataclasses.fields(config):
        if f.name == key:
            return f
    raise KeyError(f"{config.__name__} has no field {key!r}")


def field_type(config: type[TomlConfig], key: str) -> Callable[[str], Any] | None:
    """The argparse type of a field's values: for an integer field, :func:`count` of its lower bound (the
    upper bound of a seed is :func:`seed_arg`'s); None for a string, whose choices argparse checks."""
    kind = typing.get_type_hints(config)[key]
    low = config_field(config, key).metadata["low"]
    if kind is int and low is not None:
        return count(int(low))
    if kind is str:
        return None
    raise TypeError(f"{config.__name__}.{key}: no command-line type for a field of type {kind!r} "
                    f"with the lower bound {low!r}")


def config_option(parser: argparse.ArgumentParser, config: type[TomlConfig], key: str, *,
                  override: str | None = None, show_built_in: bool = True, help: str | None = None,
                  note: str = "", **kwargs: Any) -> argparse.Action:
    """Add ``--key-with-dashes``, the option that sets ``config``'s field ``key``.

    Its type and choices are the field's; its default is the field's, or with ``override`` None, to leave
    the value to what ``override`` names ("the config's"), the built-in default shown beside it unless
    ``show_built_in`` is False. Its help is ``help`` (else the field's doc), the allowed range where the
    field has an upper bound, the default, then ``note``. Other keywords go to ``add_argument``.
    """
    field = config_field(config, key)
    meta, default = field.metadata, field.default
    if "type" not in kwargs:
        kwargs["type"] = field_type(config, key)
    if meta["choices"] is not None:
        kwargs["choices"] = meta["choices"]
    text = help or meta["doc"]
    if meta["high"] is not None:
        text += f", {meta['low']} to {meta['high']}"
    if override is not None:
        kwargs["default"] = None
        text += f" (default: {override}" + (f"; built in {default})" if show_built_in else ")")
    elif not kwargs.get("required"):
        kwargs["default"] = default
        text += f" (default {default})"
    return parser.add_argument("--" + key.replace("_", "-"), help=text + note, **kwargs)


def seed_option(parser: argparse.ArgumentParser, help: str | None = None) -> argparse.Action:
    """``--seed``, every command's one declaration of it: a seed of 32 bits (:func:`seed_arg`) with the
    default of a run's (``RunSpec.seed``); ``help`` says what it seeds (default: a run's, "training seed")."""
    return config_option(parser, RunSpec, "seed", type=seed_arg, help=help)
