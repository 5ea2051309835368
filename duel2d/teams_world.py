"""The world of the team duels (docs/model.md §5): n agents against n in every arena, on duel2d.world's formulas.

:class:`TeamWorld` is a :class:`duel2d.world.World` with ``team_size`` agents per seat, so the motion
(§1.1-1.3: ``World._accelerate``, ``_move``, ``_turn``), the aim and firing rule (:func:`duel2d.world.aim`,
``World.sight_between``), the shaping (:func:`duel2d.world.shaping_reward`) and the encoding e
(:func:`duel2d.world.encoding`) are the duel's, applied to every agent and every pair of opponents of
every arena at once. This module adds only §5's rules: who is in play, the nearest target, hits and
eliminations (an eliminated agent's body leaves the pymunk space), team outcomes, the per-agent
terminal and elimination rewards, and the team observation of :mod:`duel2d.teams_layout`.

Arrays are indexed [arena, agent], agent k = a_k for k < n and b_{k - n} otherwise; pair arrays
``(num_arenas, n, n)`` [arena, i, j] pair a_i with b_j; an agent's arrays over its opponents
``(num_arenas, 2n, n)`` [arena, agent, j] index the opposing team's members.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt

from duel2d.backend import NUMPY, ArraySight, Pair, Vectors
from duel2d.layout import OWN
from duel2d.physics import DuelConfig
from duel2d.teams_layout import ENTRY_ALIVE, ENTRY_DIM, TeamLayout
from duel2d.world import World, aim, encoding, shaping_reward


class TeamView(NamedTuple):
    """Each agent's view after the motion, ``(num_arenas, 2n)``: toward its nearest opponent in play (§5.4)
    and whom it fires at (§5.2). Meaningful for the agents in play."""

    cos_self: np.ndarray   # cos theta of the agent toward its nearest opponent
    cos_opp: np.ndarray    # cos theta of that opponent toward the agent
    distance: np.ndarray   # their distance
    fires: np.ndarray      # the agent can fire at some opponent
    target: np.ndarray     # the nearest opponent it can fire at, an index within its team; -1 where it does not fire


class TeamStep(NamedTuple):
    """One step of every arena (docs/model.md §5.3-5.4): per agent ``(num_arenas, 2n)``, per arena ``(num_arenas,)``.

    An agent out of play at the step's start (``active`` false) gets 0 rewards and no flag set."""

    reward: np.ndarray      # shaping + terminal
    shaping: np.ndarray     # §1.5 toward the nearest opponent in play
    terminal: np.ndarray    # the team's +-win_reward or 0 where the episode terminates, else -win_reward on a hit
    active: np.ndarray      # in play at the step's start
    hit: np.ndarray         # eliminated at this step
    terminated: np.ndarray  # left play by termination: hit, or in play when the episode terminated
    truncated: np.ndarray   # in play when max_cycles truncated the episode (a hit agent is terminated too)
    ended: np.ndarray       # the episode ended (terminated or truncated), per arena
    result: np.ndarray      # team a's signed result (+1 won, -1 lost, 0 a draw), read where the episode ended
    view: TeamView


class TeamWorld(World):
    """``num_arenas`` arenas of ``team_size`` against ``team_size`` in one pymunk space.

    ``positions``, ``velocities`` and ``headings`` are world-frame arrays ``(num_arenas, 2n, 2)``,
    ``alive`` ``(num_arenas, 2n)`` marks the agents in play and ``shown`` those whose state the
    observations show (in play, or hit at the last step: the step that hits an agent still shows
    where it was hit, §5.5).
    """

    alive: Any  # (num_arenas, 2n) bool arrays (Any: numpy's stubs lose the dtype of their reshapes' reductions)
    shown: Any

    def __init__(self, config: DuelConfig, num_arenas: int, team_size: int):
        self.layout = TeamLayout(team_size)
        self.team_size = team_size
        super().__init__(config, num_arenas)
        n, agents = team_size, 2 * team_size
        self.team_signs = self.frame_signs[:, 0]  # +1 for team a, -1 for team b
        self._discs = [next(iter(body.shapes)) for body in self.contacts.bodies]
        # Index tables: [agent k, its j-th opponent] -> that opponent's agent index, and -> the flat index of
        # their pair (a_i, b_j) in an (n, n) pair array; ``_side`` adds n * n for team b, whose side of a pair
        # is the second of two pair arrays laid end to end (pair arrays of a_i's quantity, then of b_j's).
        k, j = np.arange(agents)[:, None], np.arange(n)
        self._opponents = np.where(k < n, n + j, j)
        self._pair = np.where(k < n, k * n + j, j * n + k - n)
        self._side = np.where(np.arange(agents) < n, 0, n * n)
        mates = [[m for m in range(agents) if m // n == k // n and m != k] for k in range(agents)]
        self._mates = np.tile(np.array(mates, dtype=np.intp).reshape(agents, n - 1), (num_arenas, 1, 1))
        self._arena_index, self._agent_index = np.arange(num_arenas)[:, None], np.arange(agents)
        self._bodies_changed = False

    def _init_state(self) -> None:
        super()._init_state()
        self.alive = np.ones((self.num_arenas, 2 * self.team_size), dtype=bool)
        self.shown = self.alive.copy()

    def _encoded_frames(self) -> npt.NDArray[np.float32]:
        """Each agent's observation with e filled in (§1.6 in its team's frame) and 0 elsewhere."""
        n, e = self.team_size, self.layout.encoding
        frames = np.zeros((self.num_arenas, 2 * n, self.layout.obs_dim), dtype=np.float32)
        frames[:, :n, e] = encoding(self.config, 1.0)
        frames[:, n:, e] = encoding(self.config, -1.0)
        return frames

    # --- bodies in and out of the space ---------------------------------------------------

    def _move(self) -> None:
        if self._bodies_changed:  # pymunk's batch records list only the bodies in the space
            self._index_bodies()
            self._bodies_changed = False
        super()._move()

    def _leave(self, hit: np.ndarray) -> None:
        """§5.3: the agents ``hit`` leave play and their bodies the space (so their state stays as it was:
        pymunk no longer moves them and their actions are 0)."""
        self.alive &= ~hit
        for k in np.flatnonzero(hit).tolist():
            self.space.remove(self.contacts.bodies[k], self._discs[k])
            self._bodies_changed = True

    def start(self, arena: int, positions: Vectors, velocities: Vectors | None = None,
              headings: Sequence[Sequence[float] | None] | None = None) -> None:
        """Begin an episode in ``arena`` with every agent in play: world-frame positions in index order,
        velocities (at rest unless given) and headings (toward the centre where not given, §1.3)."""
        agents = 2 * self.team_size
        super().start(arena, positions, [(0.0, 0.0)] * agents if velocities is None else velocities,
                      [None] * agents if headings is None else headings)
        self.alive[arena] = self.shown[arena] = True
        for k in range(arena * agents, (arena + 1) * agents):
            body = self.contacts.bodies[k]
            if body.space is None:
                self.space.add(body, self._discs[k])
                self._bodies_changed = True

    # --- a step ------------------------------------------------------------------------------

    def step(self, actions: Vectors) -> TeamStep:  # type: ignore[override]  # a TeamStep, per agent, not a Step
        """One step of every arena with own-frame actions ``(num_arenas, 2n, 2)``, finite (the front-ends check
        them); the actions of agents out of play are ignored."""
        cfg, n = self.config, self.team_size
        active = self.alive.copy()
        self._accelerate(np.where(active[..., None], actions, 0.0))
        self._move()
        self._turn()
        self.steps += 1

        view = self.view(self.sight())
        shaping = np.where(active, shaping_reward(view.cos_self, view.cos_opp, view.distance, cfg, np.exp), 0.0)
        arena, shooter = np.nonzero(view.fires)
        hit = np.zeros_like(active)
        hit[arena, self._opponents[shooter, view.target[arena, shooter]]] = True
        self._leave(hit)
        self.shown = active.copy()  # step.active is the caller's; start() writes shown in place

        in_play = self.alive.reshape(-1, 2, n).any(axis=2)  # (arenas, team)
        ended = ~in_play.all(axis=1)
        result = in_play[:, 0].astype(np.int8) - in_play[:, 1].astype(np.int8)
        timed_out = ~ended & (self.steps >= cfg.max_cycles)
        outcome = cfg.win_reward * (result[:, None] * self.team_signs)
        terminal = np.where(active, np.where(ended[:, None], outcome, np.where(hit, -cfg.win_reward, 0.0)), 0.0)
        terminated = active & (hit | ended[:, None])
        truncated = active & timed_out[:, None]
        return TeamStep(shaping + terminal, shaping, terminal, active, hit, terminated, truncated, ended | timed_out,
                        result, view)

    def _pairs(self) -> tuple[Pair, Pair, Pair, Pair]:
        """:func:`duel2d.world.aim`'s positions and headings for every pair (a_i, b_j), broadcast to (arenas, n, n)."""
        n, p, h = self.team_size, self.positions, self.headings
        return ((p[:, :n, None, 0], p[:, :n, None, 1]), (p[:, None, n:, 0], p[:, None, n:, 1]),
                (h[:, :n, None, 0], h[:, :n, None, 1]), (h[:, None, n:, 0], h[:, None, n:, 1]))

    def sight(self) -> ArraySight:
        """§5.2 for every pair (a_i, b_j) in play, arrays (arenas, n, n): (cos theta of a_i toward b_j, of b_j
        toward a_i, their distance, line of sight (True where not asked), a_i can fire at b_j, b_j at a_i)."""
        n = self.team_size
        able = self.alive[:, :n, None] & self.alive[:, None, n:]
        return cast("ArraySight", self.sight_between(*self._pairs(), able))  # a World's: arrays

    def _sides(self, of_a: np.ndarray, of_b: np.ndarray) -> np.ndarray:
        """Two pair arrays, of a_i's quantity toward b_j (``of_a``) and of b_j's toward a_i (``of_b``), end to
        end: (arenas, 2 n n), indexed by ``_pair + _side``."""
        return np.concatenate([of_a.reshape(self.num_arenas, -1), of_b.reshape(self.num_arenas, -1)], axis=1)

    def _distances(self, distance: npt.NDArray[np.floating]) -> npt.NDArray[np.floating]:
        """(arenas, 2n, n): each agent's distance to each opponent, from the pair array; inf to those out of play."""
        ranked = distance.reshape(self.num_arenas, -1)[:, self._pair]
        return np.where(self.alive[:, self._opponents], ranked, np.inf)

    def view(self, sight: ArraySight) -> TeamView:
        """§5.2 and §5.4 from :meth:`sight`: each agent toward its nearest opponent in play, and its target,
        the nearest opponent it can fire at (ties to the lower index)."""
        cos_a, cos_b, distance, _, can_a, can_b = sight
        distances = self._distances(distance)
        nearest = self._pair[self._agent_index, np.argmin(distances, axis=2)]  # (arenas, 2n) pair indices
        can = self._sides(can_a, can_b)[:, self._pair + self._side[:, None]]
        fires = np.any(can, axis=2)
        target = np.where(fires, np.argmin(np.where(can, distances, np.inf), axis=2), -1)
        cosines, arena, other_side = self._sides(cos_a, cos_b), self._arena_index, self.team_size ** 2 - self._side
        return TeamView(cosines[arena, nearest + self._side], cosines[arena, nearest + other_side],
                        distance.reshape(self.num_arenas, -1)[arena, nearest], fires, target)

    # --- what the agents see ---------------------------------------------------------------

    def entries(self) -> np.ndarray:
        """§5.5's entry of every agent in the world frame, (arenas, 2n, ENTRY_DIM): position / 10, velocity /
        v_max, heading and the alive flag; 0 where the agent is not shown."""
        entries = np.concatenate([self.positions * 0.1, self.velocities * (1.0 / self.config.v_max), self.headings,
                                  self.alive[..., None]], axis=2)
        entries[~self.shown] = 0.0
        return entries

    def observations(self) -> np.ndarray:
        """§5.5: every agent's own-frame observation, ``(num_arenas, 2n, obs_dim)``: own state, the teammates'
        entries in index order, the opponents' (in play nearest first, then the others in index order), e."""
        arenas, agents = self.num_arenas, 2 * self.team_size
        entries = self.entries()
        distance = cast("npt.NDArray[np.floating]", aim(*self._pairs(), NUMPY)[2])  # a World's: an array
        ranked = np.argsort(self._distances(distance), axis=2, kind="stable")
        others = np.concatenate([self._mates, self._opponents[self._agent_index[:, None], ranked]], axis=2)
        seen = entries[self._arena_index[..., None], others]  # (arenas, 2n, 2n - 1, ENTRY_DIM)
        signs = self.team_signs[:, None]  # a team b agent sees every vector negated
        seen[..., :ENTRY_ALIVE] *= signs[..., None]
        obs = self._frames.copy()
        obs[..., OWN] = entries[..., :ENTRY_ALIVE] * signs
        obs[..., self.layout.others] = seen.reshape(arenas, agents, (agents - 1) * ENTRY_DIM)
        return obs

    def states(self) -> np.ndarray:
        """§5.6: each arena's world-frame state, ``(num_arenas, state_dim)``: every agent's entry, then e."""
        state = np.empty((self.num_arenas, self.layout.state_dim), dtype=np.float32)
        state[:, :self.layout.state_encoding.start] = self.entries().reshape(self.num_arenas, -1)
        state[:, self.layout.state_encoding] = self._frames[:, 0, self.layout.encoding]  # a_0's frame is the world's
        return state
