"""The registry of ego learners (docs/model.md §2), the whole ego config file, and one run's spec.

Each method is one entry of :data:`METHODS`: its learner class (built as
``Learner(hp, cfg, axis, duel_config)`` for a cohort of runs, agents/learner.py), the dataclass of its own table of
``configs/ego.toml`` (None for a method with no constants of its own), the table's name,
and a one-line description. Adding a method is one new file and one line here.

``configs/ego.toml`` holds the shared keys (:class:`agents.config.TrainConfig`) and one
table per method config; a file that names an unknown key or table, or a value of the
wrong type or out of range, is refused with a :class:`ConfigError` that names it. The
resolved config a run writes (``<out>/config.toml``, agents/run/record.py) holds the shared keys, a
``[run]`` table (:class:`RunSpec`) and the table of its own method.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.bsrs import BSRS, BSRSConfig
from agents.config import TrainConfig
from agents.learner import Learner, LearnerState
from agents.pbrs import PBRS, PBRSConfig
from agents.ppo import PPO
from agents.rnd import RND, RNDConfig
from agents.runaxis import RunAxis
from agents.vbrs import VBRS, VBRSConfig, VBRSFixed
from duel2d.physics import DuelConfig
from tomlconfig import ConfigError, TomlConfig, param, read_toml

SEED_MAX = 2**32 - 1  # seeds are 32-bit: every generator seeded from one takes it whole


@dataclass(frozen=True)
class Method:
    learner: type[Learner[Any]]
    config: type[TomlConfig] | None    # the dataclass of its table in configs/ego.toml
    table: str | None                  # that table's name (vbrs-fixed reads [vbrs])
    description: str


METHODS: dict[str, Method] = {
    "ppo": Method(PPO, None, None, "PPO on the preset reward (the baseline)"),
    "pbrs": Method(PBRS, PBRSConfig, "pbrs", "potential-based shaping with a hand-made potential"),
    "rnd": Method(RND, RNDConfig, "rnd", "random network distillation as an exploration bonus"),
    "vbrs": Method(VBRS, VBRSConfig, "vbrs", "value-based reward shaping, dynamic beta (the paper's method)"),
    "vbrs-fixed": Method(VBRSFixed, VBRSConfig, "vbrs", "value-based reward shaping, beta = beta_max throughout"),
    "bsrs": Method(BSRS, BSRSConfig, "bsrs", "bootstrapped shaping with the agent's own critic as potential"),
}
TABLES: dict[str, type[TomlConfig]] = {m.table: m.config for m in METHODS.values()
                                       if m.table is not None and m.config is not None}


def make_learner(method: str, hp: TrainConfig, cfg: TomlConfig | None, axis: RunAxis,
                 duel_config: DuelConfig) -> Learner[Any]:
    """A fresh learner of the cohort of runs ``axis``; run r's networks are initialised as a run seeded
    ``axis.seeds[r]`` alone initialises them."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: choose from {', '.join(METHODS)}")
    return METHODS[method].learner(hp, cfg, axis, duel_config)


def fresh_learner_state(method: str, hp: TrainConfig, cfg: TomlConfig | None, seed: int,
                        duel_config: DuelConfig) -> LearnerState:
    """The learner state that a fresh run of ``method`` seeded ``seed`` starts from (a warm start's base)."""
    return make_learner(method, hp, cfg, RunAxis([seed]), duel_config).run_state(0)


class TrainError(ValueError):
    """A run that cannot go as asked (a bad opponent, a resume that does not match); exit code 2."""


@dataclass(frozen=True)
class RunSpec(TomlConfig):
    """What one ``train-ego`` run trains: the ``[run]`` table of ``<out>/config.toml``."""

    method: str = param("vbrs", "learner", choices=tuple(METHODS))
    opponent: str = param("stationary", "frozen opponent in seat b: a scripted name or an opponent file")
    seed: int = param(0, "training seed", low=0, high=SEED_MAX)
    episodes: int = param(20_000, "training episodes", low=1)
    seat: str = param("a", "the learner's seat; the opponent takes the other (the league trains B in b)",
                      choices=("a", "b"))
    opponent_sha256: str = param("", "the opponent's identity: sha256 of its weights ('' for a scripted one)")


@dataclass(frozen=True)
class EgoConfig:
    """A whole ego config file: the shared keys and every method table."""

    train: TrainConfig
    methods: dict[str, TomlConfig]

    @classmethod
    def from_dict(cls, values: dict[str, Any], origin: str = "config",
                  shared_keys: type[TrainConfig] = TrainConfig) -> EgoConfig:
        """``shared_keys`` reads the keys outside the tables: TrainConfig, or a subclass with more of them (a team
        run's, agents.config.TeamTrainConfig)."""
        shared = {k: v for k, v in values.items() if not isinstance(v, dict)}
        # A run's resolved config.toml also holds [run] and maybe [env]; as --config they are ignored.
        tables = {k: v for k, v in values.items() if isinstance(v, dict) and k not in ("run", "env")}
        unknown = sorted(set(tables) - set(TABLES))
        if unknown:
            raise ConfigError(f"{origin}: unknown table(s) {', '.join('[' + t + ']' for t in unknown)}; "
                              f"known tables: {', '.join('[' + t + ']' for t in TABLES)}")
        try:
            train = shared_keys.from_dict(shared)
        except ConfigError as err:
            raise ConfigError(f"{origin}: {err}") from None
        methods = {}
        for name, klass in TABLES.items():
            try:
                methods[name] = klass.from_dict(tables.get(name, {}))
            except ConfigError as err:
                raise ConfigError(f"{origin}: [{name}] {err}") from None
        return cls(train, methods)

    @classmethod
    def from_toml(cls, path: str | Path | None, shared_keys: type[TrainConfig] = TrainConfig) -> EgoConfig:
        """Read ``path`` (every key optional); ``None`` gives the defaults (those of configs/ego.toml)."""
        if path is None:
            return cls.from_dict({}, "defaults", shared_keys)
        return cls.from_dict(read_toml(Path(path)), str(path), shared_keys)

    def method_config(self, method: str) -> TomlConfig | None:
        table = METHODS[method].table
        return None if table is None else self.methods[table]

