"""``configs/league.toml``, the opponent league's config: ``[curriculum]`` (:class:`CurriculumConfig`,
docs/model.md §3), ``[ppo]`` (agents.config.TrainConfig, B's learner), ``[hardening]``
(league.harden.HardeningConfig) and ``[hardening.exploiter]`` (the exploiters' TrainConfig), read as
one :class:`LeagueConfig`. The curriculum (league/curriculum.py) and the hardening rounds
(league/harden_train.py) both take it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from agents.config import TrainConfig
from league.harden import HardeningConfig, default_exploiter, read_hardening
from tomlconfig import ConfigError, TomlConfig, param, read_toml


@dataclass(frozen=True)
class CurriculumConfig(TomlConfig):
    """The ``[curriculum]`` table of ``configs/league.toml`` (docs/model.md §3)."""

    # docs/model.md §3's budgets are 3,000 and 3,000; configs/league.toml says why these are not.
    stage1_episodes: int = param(1000, "stage 1: episodes against the still partner", low=1)
    stage2_episodes: int = param(15000, "stage 2: episodes against the bouncing partner", low=1)
    iterations: int = param(15, "stage 3: self-play iterations, one snapshot each", low=1)
    selfplay_episodes: int = param(1000, "stage 3: episodes per self-play iteration", low=1)
    selfplay_past_share: float = param(0.0, "stage 3: share of arenas whose partner is an earlier one "
                                       "(scripted or an earlier B) instead of the latest copy; 0 = docs/model.md §3",
                                       low=0.0, high=1.0)


@dataclass(frozen=True)
class LeagueConfig:
    """A whole ``configs/league.toml``: ``[curriculum]``, ``[ppo]`` (agents.config.TrainConfig, B's learner),
    ``[hardening]`` (league.harden.HardeningConfig) and ``[hardening.exploiter]`` (the exploiters' TrainConfig)."""

    curriculum: CurriculumConfig
    train: TrainConfig
    hardening: HardeningConfig = field(default_factory=HardeningConfig)
    exploiter: TrainConfig = field(default_factory=default_exploiter)

    @classmethod
    def from_toml(cls, path: str | Path | None) -> LeagueConfig:
        if path is None:
            return cls(CurriculumConfig(), TrainConfig())
        values = read_toml(path)
        unknown = sorted(set(values) - {"curriculum", "ppo", "hardening"})
        if unknown:
            raise ConfigError(f"{path}: unknown key(s) or table(s) {', '.join(unknown)}; "
                              f"expected the tables [curriculum], [ppo] and [hardening]")
        try:
            return cls(CurriculumConfig.from_dict(values.get("curriculum", {})),
                       TrainConfig.from_dict(values.get("ppo", {})), *read_hardening(values.get("hardening", {})))
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None
