"""Beyond the paper: hardening rounds after stage 3 (docs/model.md §3, "Beyond the paper: hardening rounds"):
their config and B's partner.

A fresh PPO learner beats the stage-3 opponent almost every time, so B is kept honest the way
AlphaStar's league keeps its main agents honest: by exploiters. Round k (1 .. ``rounds``):

1. ``exploiters`` fresh PPO learners (the paper preset's hyperparameters, ``[hardening.exploiter]``),
   one cohort, train ``exploiter_episodes`` episodes each in seat ``a`` against B_{k-1}, frozen;
   their final win rates (mean of the last 10 evaluation points, docs/model.md §4) say how
   exploitable B_{k-1} is. When their mean is at or below ``stop_exploiter_win_rate``, B_{k-1}
   is final and the rounds stop.
2. B trains on from where it stands (round 1: the actor of the starting opponent file, a fresh
   critic and fresh Adam moments; later rounds: the whole learner state of the previous round)
   in seat ``b`` for ``b_episodes`` episodes against a :class:`LeagueMix` of every round's
   exploiters so far, its own earlier versions B_0 .. B_{k-1} and the scripted partners: B_k.

With ``measure_final``, a last set of exploiters trains against the final B, so that its
exploitability is measured too. league/harden_train.py runs the rounds and names the files of a
hardening directory; league/harden_table.py writes its ``rounds.csv`` and ``rounds.png``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from agents.config import TrainConfig
from agents.networks import Actor
from agents.stacked import StackedActor
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from tomlconfig import ConfigError, TomlConfig, param

if TYPE_CHECKING:
    from league.curriculum import PartnerMix

# The paper preset's precision (study.grid.PRESETS["paper"]; the league may not import the study,
# tests/test_league_harden.py checks that the two agree).
EXPLOITER_PRECISION = "bf16"
SCRIPTED_PARTNERS = ("stationary", "bouncing")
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


# --- B's partner -------------------------------------------------------------------------

def apportion(weights, n: int, rng: np.random.Generator) -> np.ndarray:
    """Counts summing to ``n`` in proportion to ``weights`` (largest remainders; ties drawn with ``rng``)."""
    weights = np.asarray(weights, dtype=float)
    counts = np.zeros(len(weights), dtype=np.intp)
    if n == 0 or not len(weights) or weights.sum() <= 0:
        return counts
    quotas = n * weights / weights.sum()
    counts[:] = np.floor(quotas)
    order = np.lexsort((rng.random(len(weights)), counts - quotas))  # largest remainder first
    counts[order[:n - counts.sum()]] += 1
    return counts


def exploiter_weights(win_rates, weighting: str, exponent: float) -> np.ndarray:
    """Weights of the exploiter pool; pfsp's x^p falls back to uniform when every exploiter scored 0."""
    win_rates = np.asarray(win_rates, dtype=float)
    if weighting == "pfsp":
        weights = win_rates ** exponent
        if weights.sum() > 0:
            return weights
    return np.ones(len(win_rates))


@dataclass(frozen=True)
class Pool:
    """One group of B's partners: its share of the arenas, its members (actors or scripted names), their weights."""

    share: float
    members: list
    weights: np.ndarray


class ActorGroup:
    """Actors of one layout as one batch policy: row i is played by ``actors[row_member[i]]``, all of them
    in one stacked forward (agents.stacked), each sampling with a generator of its own seed.

    One forward instead of one per member: B's partner has up to 17 networks in 16 arenas, and
    acting for them one by one took several times as long as B's own update.
    """

    def __init__(self, actors: list[Actor], seeds: list[int], row_member: np.ndarray):
        self.net = StackedActor.from_actors(actors)
        self.rows = [np.flatnonzero(np.asarray(row_member) == j) for j in range(len(actors))]
        self.width = max(len(rows) for rows in self.rows)
        self.generators = [torch.Generator().manual_seed(seed) for seed in seeds]

    def __getstate__(self) -> dict:
        # torch generators do not pickle; their states do (checkpoints pickle B's partner).
        return {**self.__dict__, "generators": [g.get_state() for g in self.generators]}

    def __setstate__(self, state: dict) -> None:
        generators = [torch.Generator() for _ in state["generators"]]
        for generator, saved in zip(generators, state.pop("generators")):
            generator.set_state(saved)
        self.__dict__.update(state, generators=generators)

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        blocks = x.new_zeros((len(self.rows), self.width, x.shape[-1]))
        for j, rows in enumerate(self.rows):
            blocks[j, :len(rows)] = x[rows]
        mean, log_std = self.net(blocks)
        actions = np.empty((len(x), mean.shape[-1]), dtype=np.float32)
        for j, (rows, generator) in enumerate(zip(self.rows, self.generators)):
            noise = torch.randn((len(rows), mean.shape[-1]), generator=generator)  # Actor.sample's draw
            actions[rows] = (mean[j, :len(rows)] + log_std[j, :len(rows)].exp() * noise).numpy()
        return actions


class LeagueMix:
    """B's partner in a hardening round: a :class:`league.curriculum.PartnerMix` laid out for the arenas it
    first sees (16 in training, 50 in an evaluation), each pool getting its share of them and each member its
    weight's share of its pool's (:func:`apportion`), ties drawn with ``seed``. A member keeps its arenas; the
    actors of one layout play as one :class:`ActorGroup`."""

    def __init__(self, pools: list[Pool], seed: int, duel_config: DuelConfig | None = None):
        self.pools: list[Pool] | None = pools
        self.seed, self.duel_config = seed, duel_config
        self.mix: PartnerMix | None = None

    def layout(self, n: int) -> PartnerMix:
        # Not at the top: league.curriculum imports this module for its config.
        from league.curriculum import PartnerMix

        assert self.pools is not None, "a LeagueMix is laid out once, for the arenas it first sees"
        rng = np.random.default_rng(self.seed)
        members: list[Any] = []
        assignment: list[int] = []
        groups: dict[tuple, tuple[int, list, list, list]] = {}  # layout -> (member index, actors, seeds, rows)
        for pool, arenas in zip(self.pools, apportion([p.share for p in self.pools], n, rng)):
            for member, count in zip(pool.members, apportion(pool.weights, arenas, rng)):
                if not count:
                    continue
                seed = int(rng.integers(2**31))
                if isinstance(member, str):
                    assignment += [len(members)] * int(count)
                    members.append(make_policy(member, seed, self.duel_config))
                    continue
                key = tuple(sorted(member.layout().items()))
                if key not in groups:
                    groups[key] = (len(members), [], [], [])
                    members.append(None)
                index, actors, seeds, rows = groups[key]
                assignment += [index] * int(count)
                rows += [len(actors)] * int(count)  # the group's rows come in arena order
                actors.append(member)
                seeds.append(seed)
        for index, actors, seeds, rows in groups.values():
            members[index] = ActorGroup(actors, seeds, np.array(rows))
        return PartnerMix(members, np.array(assignment, dtype=np.intp))

    def _mix(self, n: int) -> PartnerMix:
        if self.mix is None:
            self.mix = self.layout(n)
            self.pools = None  # the mix holds its own copies; checkpoints pickle this partner
        elif len(self.mix.assignment) != n:
            raise ValueError(f"a LeagueMix laid out for {len(self.mix.assignment)} arenas was given {n}")
        return self.mix

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._mix(len(obs))(obs)

    def reset(self, done: np.ndarray) -> None:
        self._mix(len(done)).reset(done)
