"""Beyond the paper: hardening rounds after stage 3 (docs/model.md §3, "Beyond the paper: hardening rounds"):
their config, ``[hardening]`` and ``[hardening.exploiter]`` of ``configs/league.toml``.

A fresh PPO learner beats the stage-3 opponent almost every time, so B is kept honest the way
AlphaStar's league keeps its main agents honest: by exploiters. Round k (1 .. ``rounds``):

1. ``exploiters`` fresh PPO learners (the paper preset's hyperparameters, ``[hardening.exploiter]``),
   one cohort, train ``exploiter_episodes`` episodes each in seat ``a`` against B_{k-1}, frozen;
   their final win rates (mean of the last 10 evaluation points, docs/model.md §4) say how
   exploitable B_{k-1} is. When their mean is at or below ``stop_exploiter_win_rate``, B_{k-1}
   is final and the rounds stop.
2. B trains on from where it stands (round 1: the actor of the starting opponent file, a fresh
   critic and fresh Adam moments; later rounds: the whole learner state of the previous round)
   in seat ``b`` for ``b_episodes`` episodes against a mixture (league.partners.LeagueMix) of every
   round's exploiters so far, weighted as ``weighting`` says (:func:`exploiter_weights`), its own
   earlier versions B_0 .. B_{k-1} and the scripted partners: B_k.

With ``measure_final``, a last set of exploiters trains against the final B, so that its
exploitability is measured too. league/harden_train.py runs the rounds and names the files of a
hardening directory; league/harden_table.py writes its ``rounds.csv`` and ``rounds.png``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.config import TrainConfig
from tomlconfig import ConfigError, TomlConfig, param

# The paper preset's precision (study.grid.PRESETS["paper"]; the league may not import the study,
# tests/test_league_harden.py checks that the two agree).
EXPLOITER_PRECISION = "bf16"
HARDENING_DIR = "hardening"  # the hardening rounds' directory inside a league directory


@dataclass(frozen=True)
class HardeningConfig(TomlConfig):
    """The ``[hardening]`` table of ``configs/league.toml`` (without its ``[hardening.exploiter]`` table)."""

    rounds: int = param(0, "hardening rounds after stage 3 (B trained once each); 0 = none, docs/model.md §3",
                        low=0)
    exploiters: int = param(4, "E: exploiters per round, fresh PPO learners trained as one cohort", low=1)
    exploiter_episodes: int = param(3000, "N: training episodes of each exploiter", low=1)
    b_episodes: int = param(4000, "M: training episodes of B per round", low=1)
    exploiter_share: float = param(0.75, "share of B's arenas played by the exploiters of every round so far",
                                   low=0.0, high=1.0)
    past_share: float = param(0.125, "share played by B's earlier versions B_0 .. B_{k-1}", low=0.0, high=1.0)
    scripted_share: float = param(0.125, "share played by the still and bouncing partners", low=0.0, high=1.0)
    weighting: str = param("uniform", "arenas of the exploiter pool: uniform, or pfsp (weight x^p, x an "
                           "exploiter's final win rate against the B it trained against)",
                           choices=("uniform", "pfsp"))
    pfsp_exponent: float = param(2.0, "p of pfsp's weight x^p", low=0.0, low_open=True)
    stop_exploiter_win_rate: float = param(0.0, "stop when the exploiters' mean final win rate against B is at "
                                           "or below this (0: when they never win; negative: never)",
                                           low=-1.0, high=1.0)
    measure_final: bool = param(True, "train one more set of exploiters against the final B, to measure it")
    eval_episodes: int = param(200, "episodes of each fixed-seed evaluation of B for rounds.csv", low=1)

    def check(self) -> None:
        total = self.exploiter_share + self.past_share + self.scripted_share
        if not math.isclose(total, 1.0, abs_tol=1e-9):
            raise ConfigError(f"exploiter_share, past_share, scripted_share: they sum to {total:g}; "
                              f"they must sum to 1")


def read_hardening(table: dict[str, Any]) -> tuple[HardeningConfig, TrainConfig]:
    """``[hardening]`` and its ``[hardening.exploiter]`` table (TrainConfig keys, precision bf16 unless set)."""
    values = dict(table)
    exploiter = values.pop("exploiter", {})
    if not isinstance(exploiter, dict):
        raise ConfigError("[hardening] exploiter: expected the table [hardening.exploiter]")
    try:
        hardening = HardeningConfig.from_dict(values)
    except ConfigError as err:
        raise ConfigError(f"[hardening] {err}") from None
    try:
        return hardening, TrainConfig.from_dict({"precision": EXPLOITER_PRECISION, **exploiter})
    except ConfigError as err:
        raise ConfigError(f"[hardening.exploiter] {err}") from None


def default_exploiter() -> TrainConfig:
    return TrainConfig(precision=EXPLOITER_PRECISION)


def exploiter_weights(win_rates, weighting: str, exponent: float) -> np.ndarray:
    """Weights of the exploiter pool; pfsp's x^p falls back to uniform when every exploiter scored 0."""
    win_rates = np.asarray(win_rates, dtype=float)
    if weighting == "pfsp":
        weights = win_rates ** exponent
        if weights.sum() > 0:
            return weights
    return np.ones(len(win_rates))
