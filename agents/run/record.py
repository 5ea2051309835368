"""What one run is: its :class:`RunRecord`, the text of its ``config.toml`` and that text read back.

A record holds everything a run's numbers follow from, given the machine: its spec (method, seed,
episodes, seat, and the opponent, by name and by the sha256 of its weights: :class:`agents.methods.RunSpec`),
its shared keys (:class:`agents.config.TrainConfig`, the precision among them; a team run's
:class:`agents.config.TeamTrainConfig`), its method's table and its arena (:class:`duel2d.physics.DuelConfig`);
and, read back from a run directory, where and how it trained: a :class:`Segment` per start or resume, from its
``provenance.toml`` (written by agents/run/provenance.py).

:meth:`RunRecord.to_toml` is the resolved config a run writes (its format: agents/run/rundir.py). A resume
compares it with the stored one, so its text is fixed: the shared keys, ``[run]``, the method's table, then
``[env]`` where the arena is not the default one (configs/duel2d.toml). :meth:`RunRecord.from_dict` reads
it back (:meth:`agents.run.rundir.RunDir.read_record`); a run of ``agents`` and ``league`` is known by it, so that no
caller reads the file's keys.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from agents.config import TrainConfig, shared_keys_of
from agents.methods import METHODS, EgoConfig, RunSpec
from duel2d.physics import DuelConfig
from tomlconfig import ConfigError, TomlConfig, toml_value

UNKNOWN = "unknown"   # what nobody recorded (a run published before provenance.toml existed)


@dataclass(frozen=True)
class Segment:
    """One start or resume of a run: a ``[[segment]]`` of its provenance.toml, keys in the file's order."""

    from_iteration: int           # the updates and episodes the run had behind it when this process took it up
    from_episode: int
    started: str = UNKNOWN        # when (ISO 8601, UTC)
    commit: str = UNKNOWN         # the code's commit, "+dirty" where a tracked Python file differed
    published_in: str | None = None   # a run backfilled from git: the commit that added its files, and its date
    published: str | None = None
    torch: str = UNKNOWN
    numpy: str = UNKNOWN
    cpu: str = UNKNOWN            # the CPU's model name, then what tells apart CPUs that share one
    cpu_family: str | None = None
    cpu_model: str | None = None
    cpu_flags: tuple[str, ...] | None = None
    bf16_path: str = UNKNOWN      # "native" or "fp32" (agents/stacked.py), "none" for an fp32 run
    cohort_size: int | str = UNKNOWN
    note: str | None = None

    @classmethod
    def from_dict(cls, values: dict[str, Any], origin: str) -> Segment:
        """A segment as TOML reads it; ConfigError for an unknown key or one missing or of the wrong type."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        wrong = [k for k, v in values.items() if k in known and not _is(v, str(known[k].type))]
        missing = [k for k in ("from_iteration", "from_episode") if k not in values]
        if unknown or wrong or missing:
            raise ConfigError(f"{origin}: not a provenance segment ("
                              + "; ".join([*(f"unknown key {k}" for k in unknown), *(f"{k}: wrong type" for k in wrong),
                                           *(f"no {k}" for k in missing)]) + ")")
        flags = values.get("cpu_flags")
        return cls(**{**values, **({} if flags is None else {"cpu_flags": tuple(flags)})})

    def to_toml(self) -> str:
        """The segment's keys, those it has, in order."""
        return "".join(f"{f.name} = {toml_value(list(v) if isinstance(v, tuple) else v)}\n" for f in fields(self)
                       if (v := getattr(self, f.name)) is not None)


def _is(value: Any, annotation: str) -> bool:
    """Whether a TOML value fits a Segment field's annotation (a string under ``from __future__``)."""
    kinds = {"int": int, "str": str, "None": type(None), "tuple[str, ...]": list}
    wanted = tuple(kinds[part.strip()] for part in annotation.split("|"))
    if isinstance(value, bool) or not isinstance(value, wanted):
        return False
    return not isinstance(value, list) or all(isinstance(v, str) for v in value)


@dataclass(frozen=True)
class RunRecord:
    """One run: its spec, shared keys, method table and arena (see the module docstring)."""

    spec: RunSpec
    train: TrainConfig
    method_config: TomlConfig | None   # the method's table of configs/ego.toml (None for a method without one)
    duel: DuelConfig
    provenance: tuple[Segment, ...] = ()   # read back from a run directory; none before the run first starts

    def __post_init__(self) -> None:
        wanted = METHODS[self.spec.method].config
        if (self.method_config is None) != (wanted is None) or (wanted and not isinstance(self.method_config, wanted)):
            raise ConfigError(f"method {self.spec.method!r} reads "
                              f"{'no table' if wanted is None else wanted.__name__}, not "
                              f"{type(self.method_config).__name__ if self.method_config else 'none'}")

    @property
    def method(self) -> str:
        return self.spec.method

    def with_spec(self, **changes: Any) -> RunRecord:
        """The record with its spec's ``changes`` (another seed, episodes, opponent sha256)."""
        return replace(self, spec=self.spec.replace(**changes))

    def to_toml(self) -> str:
        """The text of ``<out>/config.toml``."""
        parts = ["# Resolved config of one train-ego run (agents/run/record.py).", self.train.to_toml(), "[run]",
                 self.spec.to_toml()]
        if self.method_config is not None:
            parts += [f"[{METHODS[self.method].table}]", self.method_config.to_toml()]
        if self.duel != DuelConfig():
            parts += ["[env]", self.duel.to_toml()]
        return "\n".join(parts)

    @classmethod
    def from_dict(cls, values: dict[str, Any], origin: str = "config") -> RunRecord:
        """A resolved config read back; ConfigError (naming ``origin`` and the key) for one that is not a run's."""
        if not isinstance(values.get("run"), dict):
            raise ConfigError(f"{origin}: no [run] table (not the resolved config of a run)")
        try:
            spec = RunSpec.from_dict(values["run"])
            duel = DuelConfig.from_dict(values.get("env", {}))
        except ConfigError as err:
            raise ConfigError(f"{origin}: {err}") from None
        config = EgoConfig.from_dict(values, origin, shared_keys_of(values))
        return cls(spec, config.train, config.method_config(spec.method), duel)
