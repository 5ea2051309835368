"""The league's batch partners: scripted partners and networks mixed over a batch of arenas (docs/model.md §3).

A partner is one batch policy (duel2d.match) for all of a run's arenas; arena i is played by one
member for the whole run, so that stateful scripted members keep their per-arena state:

- :class:`PartnerMix`: members over arenas by a fixed assignment;
- :func:`selfplay_partner`: C of a self-play iteration (league/curriculum.py), the latest frozen
  B, with a share of the arenas played by earlier partners (``selfplay_past_share``);
- :class:`LeagueMix`: B's partner in a hardening round (league/harden.py): pools of exploiters,
  B's earlier versions and the scripted partners, each pool given its share of the arenas and
  each member its weight's share of its pool's (:func:`apportion`), the networks of one layout
  playing as one :class:`ActorGroup`.

What a partner changes while it plays (its generators, its members' per-arena state) is what a
run's checkpoint keeps of it (agents/policystate.py); a resumed run builds it anew and sets that.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from agents.networks import Actor, ActorPolicy
from agents.stacked import StackedActor
from duel2d.match import reset_policy
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy

SCRIPTED_PARTNERS = ("stationary", "bouncing")   # the league's scripted partners: stage 1's and stage 2's


class PartnerMix:
    """A batch policy whose arena i is played by ``members[assignment[i % len(assignment)]]``.

    Each member sees a fixed set of arenas (the same rows every step), so stateful scripted
    partners keep their per-arena state.
    """

    def __init__(self, members: list, assignment: np.ndarray):
        self.members, self.assignment = members, np.asarray(assignment, dtype=np.intp)

    def _rows(self, n: int) -> list[tuple[Any, np.ndarray]]:
        member_of = self.assignment[np.arange(n) % len(self.assignment)]
        return [(self.members[m], member_of == m) for m in np.unique(member_of)]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        actions = np.empty((len(obs), 2), dtype=np.float32)
        for member, rows in self._rows(len(obs)):
            actions[rows] = member(obs[rows])
        return actions

    def reset(self, done: np.ndarray) -> None:
        for member, rows in self._rows(len(done)):
            reset_policy(member, done[rows])


def selfplay_partner(latest, earlier: list, past_share: float, num_arenas: int, seed: int,
                     duel_config: DuelConfig):
    """C of a self-play iteration: the latest frozen B, or (past_share > 0) a :class:`PartnerMix`.

    ``latest`` and ``earlier`` are actors; the pool of earlier partners is the still and the
    bouncing partner and ``earlier``. Arenas 0 .. n - m - 1 play the latest copy, the last
    m = round(past_share n) arenas one pool member each, drawn uniformly with ``seed``.
    """
    copy_of_latest = ActorPolicy(copy.deepcopy(latest), seed=seed)
    past = round(past_share * num_arenas)
    if past == 0:
        return copy_of_latest
    rng = np.random.default_rng(seed)

    def pool_member(d: int):  # 0: still, 1: bouncing, 2 + j: earlier[j]
        if d == 0:
            return make_policy("stationary")
        if d == 1:
            return make_policy("bouncing", int(rng.integers(2**31)), duel_config)
        return ActorPolicy(copy.deepcopy(earlier[d - 2]), seed=int(rng.integers(2**31)))

    draws = rng.integers(2 + len(earlier), size=past)
    members = [copy_of_latest] + [pool_member(d) for d in draws]
    return PartnerMix(members, np.r_[np.zeros(num_arenas - past, dtype=np.intp), np.arange(1, past + 1)])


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
    """B's partner in a hardening round: a :class:`PartnerMix` laid out for the arenas it
    first sees (16 in training, 50 in an evaluation), each pool getting its share of them and each member its
    weight's share of its pool's (:func:`apportion`), ties drawn with ``seed``. A member keeps its arenas; the
    actors of one layout play as one :class:`ActorGroup`."""

    def __init__(self, pools: list[Pool], seed: int, duel_config: DuelConfig):
        self.pools = pools
        self.seed, self.duel_config = seed, duel_config
        self.mix: PartnerMix | None = None

    def layout(self, n: int) -> PartnerMix:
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
        elif len(self.mix.assignment) != n:
            raise ValueError(f"a LeagueMix laid out for {len(self.mix.assignment)} arenas was given {n}")
        return self.mix

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._mix(len(obs))(obs)

    def reset(self, done: np.ndarray) -> None:
        self._mix(len(done)).reset(done)
