"""DuelVectorEnv: many duel_v0 arenas stepped at once with batched numpy arrays.

All arenas share one pymunk space (their agents never touch each other, see
:func:`duel2d.physics.build_space`), so one ``Space.step`` moves every agent, and the
motion, rewards and observations of docs/model.md §1 are computed for all arenas in one go.

Arena ``i`` of ``DuelVectorEnv(n, seed=s)`` plays exactly the episodes of a
``duel_v0.parallel_env()`` reset once with ``seed=s + i`` and then reset without a seed
after every episode: the same spawns, the same observations and rewards. ``seed`` may
instead list one seed per arena, so that one env can hold several runs' arenas (a
cohort's, agents/rollout.py): an arena's episodes depend on its own seed alone, never on
the arenas beside it, and :meth:`DuelVectorEnv.arena_state` saves and restores a range of
arenas exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk
import pymunk.batch
from gymnasium import spaces
from gymnasium.utils import seeding

from duel2d.layout import ACT_DIM, ENCODING, OBS_DIM, OPP, OWN
from duel2d.physics import (
    LINE_OF_SIGHT_FILTER,
    Contacts,
    DuelConfig,
    body_order,
    build_space,
    draw_spawns,
    encoding,
    initial_heading,
    observation_bounds,
    shaping_reward,
)

_STATE_FIELDS = pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY
_POSITION_FIELD = pymunk.batch.BodyFields.POSITION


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
    """

    def __init__(self, num_envs: int, config: DuelConfig | None = None, seed: int | Sequence[int] | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self._arena_seeds(seed)  # a bad seed is refused here, not at the first reset
        self.config = config = config if config is not None else DuelConfig()
        low, high = observation_bounds(config)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-config.a_max, config.a_max, (ACT_DIM,), np.float32)
        self.space, bodies = build_space(config, 2 * self.num_envs)
        self._contacts = Contacts(self.space, bodies, config.eta)
        self._index_bodies()
        layout = pymunk.batch.get_body_layout(_STATE_FIELDS)
        self._stride = layout.float_stride
        self._pos_col = layout[pymunk.batch.BodyFields.POSITION][0]
        self._vel_col = layout[pymunk.batch.BodyFields.VELOCITY][0]
        self._encoding = np.stack([encoding(config, 1.0), encoding(config, -1.0)])
        self._cos_phi_max = np.cos(np.radians(config.phi_max))
        n = self.num_envs
        self.positions = np.zeros((n, 2, 2))
        self.velocities = np.zeros((n, 2, 2))
        self.headings = np.zeros((n, 2, 2))
        self.steps = np.zeros(n, dtype=np.int64)
        self._rngs: list[np.random.Generator] = []
        self._seed = seed

    def _index_bodies(self) -> None:
        # Body 2 i + s is arena i, seat s; pymunk's batch records list it at its own row.
        self._records, self._rows, self._agents = body_order(self.space, self._contacts.bodies)

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._index_bodies()  # pymunk gives bodies new ids (and maybe a new order) when unpickled

    def _arena_seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        """One seed per arena: seed + i for an integer (None: unseeded), else the listed ones (checked)."""
        if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence | np.ndarray) or len(seed) != self.num_envs:
            raise ValueError(f"seed must be an integer or a sequence of {self.num_envs} integers (one per arena), "
                             f"got {seed!r}")
        return [int(s) for s in seed]

    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, dict]:
        """Start a new episode in every arena; ``seed`` (or the constructor's) seeds arena i with
        seed + i, or with seed[i] where it lists one seed per arena."""
        if seed is not None or not self._rngs:
            seeds = self._arena_seeds(seed if seed is not None else self._seed)
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        for i in range(self.num_envs):
            self._reset_arena(i)
        return self._observations(), {}

    def _reset_arena(self, i: int) -> None:
        spawn_a, spawn_b = draw_spawns(self._rngs[i], self.config)
        self.positions[i] = spawn_a, spawn_b
        self.velocities[i] = 0.0
        self.headings[i] = initial_heading(*spawn_a), initial_heading(*spawn_b)
        self.steps[i] = 0

    def arena_state(self, arenas: slice) -> dict:
        """The state of arenas ``arenas`` (positions, velocities, headings, step counts and spawn
        RNGs), enough for :meth:`set_arena_state` to go on exactly: pymunk keeps nothing across
        steps (every step writes the agents into it anew and keeps no contact past its step)."""
        if not self._rngs:
            raise ValueError("arena_state() called before reset()")
        return {"positions": self.positions[arenas].copy(), "velocities": self.velocities[arenas].copy(),
                "headings": self.headings[arenas].copy(), "steps": self.steps[arenas].copy(),
                "rngs": [rng.bit_generator.state for rng in self._rngs[arenas]]}

    def set_arena_state(self, arenas: slice, state: dict) -> None:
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

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._rngs:
            raise ValueError("step() called before reset()")
        cfg = self.config
        u = np.array(actions, dtype=np.float64)
        if u.shape != (self.num_envs, 2, ACT_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2, {ACT_DIM}), got {u.shape}")
        finite = np.isfinite(u).all(axis=2)
        if not finite.all():
            arena, seat = np.argwhere(~finite)[0]
            raise ValueError(f"action of arena {arena}, seat {'ab'[seat]!r} is not finite: {u[arena, seat]}")
        u[:, 1] *= -1.0  # seat b acts in its own frame, rotated by 180 degrees

        v = self.velocities + np.clip(u, -cfg.a_max, cfg.a_max) * cfg.dt
        speed = np.hypot(v[..., 0], v[..., 1])
        too_fast = speed > cfg.v_max
        v[too_fast] *= (cfg.v_max / speed[too_fast])[:, None]
        self.velocities = v
        self._push_state()
        self.space.step(cfg.dt)
        self._pull_positions()
        if self._contacts.has_contacts():
            self._contacts.resolve(self.positions.reshape(-1, 2), self.velocities.reshape(-1, 2))
        speed = np.hypot(self.velocities[..., 0], self.velocities[..., 1])
        moving = speed > cfg.heading_eps
        self.headings[moving] = self.velocities[moving] / speed[moving][:, None]
        self.steps += 1

        cos_a, cos_b, distance, can_a, can_b = self._geometry()
        shaping = shaping_reward(cos_a, cos_b, distance, cfg, np.exp)
        terminated = can_a | can_b
        truncated = ~terminated & (self.steps >= cfg.max_cycles)
        terminal = cfg.win_reward * (can_a.astype(np.float64) - can_b)
        reward_a = shaping + terminal
        rewards = np.stack([reward_a, -reward_a], axis=1)
        observations = self._observations()
        outcome_a = can_a.astype(np.int8) - can_b.astype(np.int8)
        done = terminated | truncated
        infos = {"reward_terminal": np.stack([terminal, -terminal], axis=1),
                 "reward_shaping": np.stack([shaping, -shaping], axis=1),
                 "final_observation": observations.copy(),
                 "outcome": np.stack([outcome_a, -outcome_a], axis=1),
                 "episode_length": self.steps.copy()}
        if done.any():
            for i in np.flatnonzero(done).tolist():
                self._reset_arena(i)
            observations[done] = self._observations()[done]
        return observations, rewards, terminated, truncated, infos

    def _push_state(self) -> None:
        """Write every agent's position and velocity into pymunk, in its native body order."""
        records = np.zeros((self._records, self._stride))
        records[self._rows, self._pos_col:self._pos_col + 2] = self.positions.reshape(-1, 2)[self._agents]
        records[self._rows, self._vel_col:self._vel_col + 2] = self.velocities.reshape(-1, 2)[self._agents]
        buffer = pymunk.batch.Buffer()
        buffer.set_float_buf(records.ravel())
        pymunk.batch.set_space_bodies(self.space, _STATE_FIELDS, buffer)

    def _pull_positions(self) -> None:
        buffer = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, _POSITION_FIELD, buffer)
        native = np.frombuffer(buffer.float_buf(), dtype=np.float64).reshape(-1, 2)
        self.positions.reshape(-1, 2)[self._agents] = native[self._rows]

    def _geometry(self):
        """cos of both attack angles, distance and who can fire (docs/model.md §1.3, §1.4), per arena."""
        cfg = self.config
        delta = self.positions[:, 1] - self.positions[:, 0]
        distance = np.hypot(delta[:, 0], delta[:, 1])
        apart = distance > 0.0
        unit = np.zeros_like(delta)
        unit[apart] = delta[apart] / distance[apart][:, None]
        cos_a = np.where(apart, np.clip((self.headings[:, 0] * unit).sum(axis=1), -1.0, 1.0), 1.0)
        cos_b = np.where(apart, np.clip(-(self.headings[:, 1] * unit).sum(axis=1), -1.0, 1.0), 1.0)
        aimed_a, aimed_b = cos_a >= self._cos_phi_max, cos_b >= self._cos_phi_max
        in_range = (distance <= cfg.d_max) & (aimed_a | aimed_b)
        # Only arenas where a shot is otherwise possible need the (pymunk) line-of-sight query.
        for i in np.flatnonzero(in_range & apart).tolist():
            (pax, pay), (pbx, pby) = self.positions[i].tolist()
            if self.space.segment_query_first((pax, pay), (pbx, pby), 0.0, LINE_OF_SIGHT_FILTER) is not None:
                in_range[i] = False
        return cos_a, cos_b, distance, in_range & aimed_a, in_range & aimed_b

    def _observations(self) -> np.ndarray:
        own = np.concatenate([self.positions * 0.1, self.velocities * (1.0 / self.config.v_max), self.headings],
                             axis=2)
        obs = np.empty((self.num_envs, 2, OBS_DIM), dtype=np.float32)
        obs[:, 0, OWN], obs[:, 0, OPP] = own[:, 0], own[:, 1]
        obs[:, 1, OWN], obs[:, 1, OPP] = -own[:, 1], -own[:, 0]
        obs[:, :, ENCODING] = self._encoding
        return obs
