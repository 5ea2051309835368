"""DuelVectorEnv: many duel_v0 arenas stepped at once with batched numpy arrays.

The arenas are those of one :class:`duel2d.world.World`, so one ``Space.step`` moves every
agent and the motion, rewards and observations of docs/model.md §1 are computed for all
arenas in one go; this class adds seeding, auto-reset and the infos.

Arena ``i`` of ``DuelVectorEnv(n, seed=s)`` plays the episodes of a
``duel_v0.parallel_env()`` reset once with ``seed=s + i`` and then reset without a seed
after every episode: the same spawns, observations and rewards (to the last bit of numpy's
``exp`` and ``hypot``, see :mod:`duel2d.world`). ``seed`` may instead list one seed per
arena, so that one env can hold several runs' arenas (a cohort's, agents/rollout.py): an
arena's episodes depend on its own seed alone, never on the arenas beside it, and
:meth:`DuelVectorEnv.arena_state` saves and restores a range of arenas exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypedDict, TypeVar, cast

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.utils import seeding

from duel2d.backend import BoolArray, FloatArray
from duel2d.layout import ACT_DIM
from duel2d.physics import DuelConfig, observation_bounds
from duel2d.world import World, draw_spawns


class StepInfos(TypedDict):
    """``DuelVectorEnv.step``'s infos (the class docstring says what each holds)."""

    reward_terminal: npt.NDArray[np.floating]
    reward_shaping: npt.NDArray[np.floating]
    final_observation: npt.NDArray[np.float32]
    outcome: npt.NDArray[np.int8]
    episode_length: npt.NDArray[np.int64]


class DuelVectorEnv:
    """``num_envs`` arenas; arrays are indexed ``[arena, seat]`` with seat 0 = ``a``, 1 = ``b``.

    ``reset()`` returns observations of shape ``(num_envs, 2, OBS_DIM)`` (each seat in its own
    frame, laid out as :mod:`duel2d.layout` says) and ``step(actions)`` takes own-frame actions
    of shape ``(num_envs, 2, ACT_DIM)`` and
    returns ``(observations, rewards (num_envs, 2), terminated (num_envs,),
    truncated (num_envs,), infos)``. A finished arena is reset at once: its row of
    ``observations`` is then the first of the next episode. ``infos`` holds arrays for every
    arena: ``reward_terminal`` and ``reward_shaping`` (num_envs, 2); and, meaningful on the
    rows where ``terminated | truncated``, ``final_observation`` (num_envs, 2, OBS_DIM: the
    observation the step reached, before the reset), ``outcome`` (num_envs, 2) and
    ``episode_length`` (num_envs,).

    ``outcome`` here is the signed result, +1 win, -1 loss, 0 draw, from each seat's view
    (what ``MatchResult.outcome`` and the learners' rollouts store), not duel_v0's
    :class:`duel2d.Outcome` code (0 none, 1 win, 2 loss, 3 draw); a win is 1 in both.
    ``world`` is the :class:`duel2d.world.World` of the arenas; ``positions``, ``velocities``,
    ``headings`` (world frame, ``(num_envs, 2, 2)``) and ``steps`` are its state.
    """

    def __init__(self, num_envs: int, config: DuelConfig | None = None, seed: int | Sequence[int] | None = None):
        self.num_envs = checked_num_envs(num_envs)
        arena_seeds(seed, self.num_envs)  # a bad seed is refused here, not at the first reset
        self.config = config = config if config is not None else DuelConfig()
        low, high = observation_bounds(config)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-config.a_max, config.a_max, (ACT_DIM,), np.float32)
        self.world = World(config, self.num_envs)
        self._rngs: list[np.random.Generator] = []
        self._seed = seed

    @property
    def positions(self) -> FloatArray:
        return self.world.positions

    @property
    def velocities(self) -> FloatArray:
        return self.world.velocities

    @property
    def headings(self) -> FloatArray:
        return self.world.headings

    @property
    def steps(self) -> npt.NDArray[np.int64]:
        return self.world.steps

    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[npt.NDArray[np.float32], dict[str, object]]:
        """Start a new episode in every arena; ``seed`` (or the constructor's) seeds arena i with
        seed + i, or with seed[i] where it lists one seed per arena."""
        if seed is not None or not self._rngs:
            seeds = arena_seeds(seed if seed is not None else self._seed, self.num_envs)
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        for i in range(self.num_envs):
            self.world.start(i, draw_spawns(self._rngs[i], self.config))
        return self.world.observations(), {}

    def arena_state(self, arenas: slice) -> dict[str, Any]:
        """The state of arenas ``arenas`` (positions, velocities, headings, step counts and spawn
        RNGs), enough for :meth:`set_arena_state` to go on exactly: pymunk keeps nothing across
        steps (every step writes the agents into it anew and keeps no contact past its step)."""
        if not self._rngs:
            raise ValueError("arena_state() called before reset()")
        return {"positions": self.positions[arenas].copy(), "velocities": self.velocities[arenas].copy(),
                "headings": self.headings[arenas].copy(), "steps": self.steps[arenas].copy(),
                "rngs": [rng.bit_generator.state for rng in self._rngs[arenas]]}

    def set_arena_state(self, arenas: slice, state: dict[str, Any]) -> None:
        """Put arenas ``arenas`` back where :meth:`arena_state` found them (after a reset of this env)."""
        if not self._rngs:
            raise ValueError("set_arena_state() called before reset()")
        count = len(range(*arenas.indices(self.num_envs)))
        if len(state["rngs"]) != count:
            raise ValueError(f"the state holds {len(state['rngs'])} arenas, the slice {count}")
        for key in ("positions", "velocities", "headings", "steps"):
            getattr(self, key)[arenas] = state[key]
        for rng, rng_state in zip(self._rngs[arenas], state["rngs"]):
            rng.bit_generator.state = rng_state

    def step(self, actions: npt.ArrayLike) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.floating], BoolArray,
                                                    BoolArray, StepInfos]:
        if not self._rngs:
            raise ValueError("step() called before reset()")
        u = np.asarray(actions, dtype=np.float64)
        if u.shape != (self.num_envs, 2, ACT_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2, {ACT_DIM}), got {u.shape}")
        finite = np.isfinite(u).all(axis=2)
        if not finite.all():
            arena, seat = np.argwhere(~finite)[0]
            raise ValueError(f"action of arena {arena}, seat {'ab'[seat]!r} is not finite: {u[arena, seat]}")
        step = self.world.step(u)
        # A World's numbers and flags are arrays, one entry per arena (the casts return them unchanged).
        terminated, truncated = cast("BoolArray", step.terminated), cast("BoolArray", step.truncated)
        observations = self.world.observations()
        infos: StepInfos = {
            "reward_terminal": _both_seats(cast("FloatArray", step.terminal)),
            "reward_shaping": _both_seats(cast("FloatArray", step.shaping)),
            "final_observation": observations.copy(), "outcome": _both_seats(cast("npt.NDArray[np.int8]", step.result)),
            "episode_length": self.steps.copy()}
        done = terminated | truncated
        if done.any():
            for i in np.flatnonzero(done).tolist():
                self.world.start(i, draw_spawns(self._rngs[i], self.config))
            observations[done] = self.world.observations()[done]
        return observations, _both_seats(cast("FloatArray", step.reward)), terminated, truncated, infos


def checked_num_envs(num_envs: int) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    return int(num_envs)


def arena_seeds(seed: int | Sequence[int] | None, num_envs: int) -> list[int | None]:
    """One seed per arena: seed + i for an integer (None: unseeded), else the listed ones (checked)."""
    if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [None if seed is None else int(seed) + i for i in range(num_envs)]
    if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence | np.ndarray) or len(seed) != num_envs:
        raise ValueError(f"seed must be an integer or a sequence of {num_envs} integers (one per arena), "
                         f"got {seed!r}")
    return [int(s) for s in seed]


_Number = TypeVar("_Number", bound=np.number)


def _both_seats(seat_a: npt.NDArray[_Number]) -> npt.NDArray[_Number]:
    """Seat a's numbers and seat b's, their negations, as ``(num_envs, 2)``."""
    both = np.empty(seat_a.shape + (2,), dtype=seat_a.dtype)
    both[:, 0], both[:, 1] = seat_a, -seat_a
    return both
