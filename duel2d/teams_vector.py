"""TeamVectorEnv: many teams_v0 arenas stepped at once with batched numpy arrays.

The arenas are those of one :class:`duel2d.teams_world.TeamWorld`, so one ``Space.step`` moves every
agent of every arena and the rules of docs/model.md §5 are computed for all of them in one go; this
class adds seeding, auto-reset and the infos, as :class:`duel2d.DuelVectorEnv` does for duels.

Arena ``i`` of ``TeamVectorEnv(m, n, seed=s)`` plays the episodes of a ``teams_v0.parallel_env(n)``
reset once with ``seed=s + i`` and then reset without a seed after every episode (``seed`` may list
one seed per arena instead): the same spawns, observations and rewards.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.utils import seeding

from duel2d.backend import BoolArray
from duel2d.layout import ACT_DIM
from duel2d.physics import DuelConfig
from duel2d.teams_world import TeamWorld
from duel2d.vector import arena_seeds, checked_num_envs
from duel2d.world import draw_spawns


class TeamStepInfos(TypedDict):
    """``TeamVectorEnv.step``'s infos (the class docstring says what each holds)."""

    active: BoolArray
    eliminated: BoolArray
    reward_terminal: npt.NDArray[np.float64]
    reward_shaping: npt.NDArray[np.float64]
    episode_end: BoolArray
    final_observation: npt.NDArray[np.float32]
    outcome: npt.NDArray[np.int8]
    episode_length: npt.NDArray[np.int64]


class TeamVectorEnv:
    """``num_envs`` arenas of ``team_size`` against ``team_size``; arrays are indexed ``[arena, agent]``,
    agent k being a_k for k < n and b_{k - n} otherwise (teams_v0's ``possible_agents`` order).

    ``reset()`` returns observations ``(num_envs, 2n, obs_dim)`` (each agent in its own frame, laid out
    as :class:`duel2d.TeamLayout` says) and ``step(actions)`` takes own-frame actions ``(num_envs, 2n,
    ACT_DIM)`` (those of agents out of play are ignored, and may be anything) and returns
    ``(observations, rewards (num_envs, 2n), terminated (num_envs, 2n), truncated (num_envs, 2n), infos)``.
    An agent's ``terminated`` or ``truncated`` is set on the step where it leaves play (hit, or the
    episode ends); on the later steps of its arena's episode its reward is 0, its flags are unset and its
    observation row is all 0 (SuperSuit's "black death"). A finished arena is reset at once: its rows are
    then the first of the next episode.

    ``infos`` holds arrays for every arena: ``active`` (num_envs, 2n), the agents in play at the step's
    start (the rows whose reward and flags count); ``eliminated``, ``reward_terminal`` and
    ``reward_shaping`` (num_envs, 2n); ``episode_end`` (num_envs,) and, meaningful on its rows,
    ``final_observation`` (num_envs, 2n, obs_dim: what the step reached, before the reset), ``outcome``
    (num_envs, 2n: the team's signed result, +1 win, -1 loss, 0 draw, from each agent's view) and
    ``episode_length`` (num_envs,). ``world`` is the :class:`duel2d.teams_world.TeamWorld` of the arenas.
    :meth:`arena_state` saves a range of arenas and :meth:`set_arena_state` restores them exactly (a run's
    checkpoint, agents/teams.py), as :class:`duel2d.DuelVectorEnv`'s do.
    """

    def __init__(self, num_envs: int, team_size: int = 2, config: DuelConfig | None = None,
                 seed: int | Sequence[int] | None = None):
        self.num_envs = checked_num_envs(num_envs)
        arena_seeds(seed, self.num_envs)  # a bad seed is refused here, not at the first reset
        self.config = config = config if config is not None else DuelConfig()
        self.world = TeamWorld(config, self.num_envs, team_size)
        self.team_size = team_size
        self.single_observation_space = spaces.Box(*self.world.layout.observation_bounds(config), dtype=np.float32)
        self.single_action_space = spaces.Box(-config.a_max, config.a_max, (ACT_DIM,), np.float32)
        self._rngs: list[np.random.Generator] = []
        self._seed = seed

    def _start(self, arena: int) -> None:
        self.world.start(arena, draw_spawns(self._rngs[arena], self.config, self.team_size))

    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[npt.NDArray[np.float32], dict[str, object]]:
        """Start a new episode in every arena; ``seed`` (or the constructor's) seeds arena i with
        seed + i, or with seed[i] where it lists one seed per arena."""
        if seed is not None or not self._rngs:
            self._rngs = [seeding.np_random(s)[0] for s in arena_seeds(seed if seed is not None else self._seed,
                                                                        self.num_envs)]
        for i in range(self.num_envs):
            self._start(i)
        return self.world.observations(), {}

    def arena_state(self, arenas: slice) -> dict[str, Any]:
        """The state of arenas ``arenas``: their agents' positions, velocities, headings and who is in play and
        shown, step counts and spawn RNGs, enough for :meth:`set_arena_state` to go on exactly (as
        :meth:`duel2d.DuelVectorEnv.arena_state`: pymunk keeps nothing across steps but which bodies it holds)."""
        if not self._rngs:
            raise ValueError("arena_state() called before reset()")
        world = self.world
        state = {key: getattr(world, key)[arenas].copy() for key in _ARENA_ARRAYS}
        return {**state, "rngs": [rng.bit_generator.state for rng in self._rngs[arenas]]}

    def set_arena_state(self, arenas: slice, state: dict[str, Any]) -> None:
        """Put arenas ``arenas`` back where :meth:`arena_state` found them (after a reset of this env); an
        eliminated agent's body leaves the space again."""
        if not self._rngs:
            raise ValueError("set_arena_state() called before reset()")
        indices = range(*arenas.indices(self.num_envs))
        if len(state["rngs"]) != len(indices):
            raise ValueError(f"the state holds {len(state['rngs'])} arenas, the slice {len(indices)}")
        world = self.world
        for i in indices:  # every body of these arenas back in the space, then out again for those not in play
            world.start(i, world.positions[i])
        for key in _ARENA_ARRAYS:
            getattr(world, key)[arenas] = state[key]
        out = np.zeros_like(world.alive)
        out[arenas] = ~state["alive"]
        world._leave(out)
        for rng, rng_state in zip(self._rngs[arenas], state["rngs"]):
            rng.bit_generator.state = rng_state

    def step(self, actions: npt.ArrayLike) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.floating], BoolArray,
                                                    BoolArray, TeamStepInfos]:
        if not self._rngs:
            raise ValueError("step() called before reset()")
        u = np.asarray(actions, dtype=np.float64)
        agents = 2 * self.team_size
        if u.shape != (self.num_envs, agents, ACT_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {agents}, {ACT_DIM}), got {u.shape}")
        bad = ~np.isfinite(u).all(axis=2) & self.world.alive
        if bad.any():
            arena, agent = np.argwhere(bad)[0]
            raise ValueError(f"action of arena {arena}, agent {agent} is not finite: {u[arena, agent]}")
        step = self.world.step(u)
        observations = self.world.observations()
        observations[~self.world.shown] = 0.0
        infos: TeamStepInfos = {"active": step.active, "eliminated": step.hit, "reward_terminal": step.terminal,
                 "reward_shaping": step.shaping, "episode_end": step.ended, "final_observation": observations.copy(),
                 "outcome": step.result[:, None] * self.world.team_signs.astype(np.int8),
                 "episode_length": self.world.steps.copy()}
        if step.ended.any():
            for i in np.flatnonzero(step.ended).tolist():
                self._start(i)
            observations[step.ended] = self.world.observations()[step.ended]
        return observations, step.reward, step.terminated, step.truncated, infos


_ARENA_ARRAYS = ("positions", "velocities", "headings", "steps", "alive", "shown")  # a TeamWorld's state per arena
