"""Scripted policies: the league's partners (docs/model.md §3) and simple baselines.

Every policy maps a batch of own-frame observations (m, OBS_DIM) to own-frame actions (m, ACT_DIM),
laid out as :mod:`duel2d.layout` says.
``policy.reset(done)`` is called with a boolean mask (m,) of the arenas whose episode just
ended (and once with all True before the first step): stateful policies draw their
per-episode state there.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from duel2d.layout import ACT_DIM, OPP_HEADING, OPP_POSITION, OWN_POSITION, OWN_VELOCITY
from duel2d.physics import DuelConfig


class Still:
    """Stage 1's partner: never accelerates, so it stays at its spawn."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((len(obs), ACT_DIM), dtype=np.float32)

    def reset(self, done: np.ndarray) -> None:
        pass


class RandomPolicy:
    """Uniform random accelerations in [-a_max, a_max]^2."""

    def __init__(self, seed: int | None = None, config: DuelConfig | None = None):
        self.a_max = (config or DuelConfig()).a_max
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-self.a_max, self.a_max, (len(obs), ACT_DIM)).astype(np.float32)

    def reset(self, done: np.ndarray) -> None:
        pass


class Bouncing:
    """Stage 2's partner: straight lines at a constant speed, reflecting off walls and obstacles.

    Each episode draws a speed uniformly in ``speed_range`` x v_max and a start direction.
    Every step it accelerates along its own velocity (its start direction while at rest) by
    ``(target - speed) / dt``, bounded by a_max, so it holds the target speed and regains it
    after the damped reflections of the env.
    """

    def __init__(self, seed: int | None = None, config: DuelConfig | None = None,
                 speed_range: tuple[float, float] = (0.5, 1.0)):
        self.config = config or DuelConfig()
        self.speed_range = speed_range
        self.rng = np.random.default_rng(seed)
        self.target_speed = np.empty(0)
        self.start_direction = np.empty((0, 2))

    def reset(self, done: np.ndarray) -> None:
        done = np.asarray(done, dtype=bool)
        if len(self.target_speed) != len(done):
            self.target_speed = np.zeros(len(done))
            self.start_direction = np.zeros((len(done), 2))
            done = np.ones(len(done), dtype=bool)
        count = int(done.sum())
        low, high = self.speed_range
        self.target_speed[done] = self.rng.uniform(low, high, count) * self.config.v_max
        angle = self.rng.uniform(0.0, 2.0 * np.pi, count)
        self.start_direction[done] = np.stack([np.cos(angle), np.sin(angle)], axis=1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if len(self.target_speed) != len(obs):
            self.reset(np.ones(len(obs), dtype=bool))
        cfg = self.config
        velocity = obs[:, OWN_VELOCITY].astype(np.float64) * cfg.v_max
        speed = np.linalg.norm(velocity, axis=1)
        moving = speed > cfg.heading_eps
        direction = self.start_direction.copy()
        direction[moving] = velocity[moving] / speed[moving, None]
        push = np.clip((self.target_speed - speed) / cfg.dt, -cfg.a_max, cfg.a_max)
        action: npt.NDArray[np.float32] = (push[:, None] * direction).astype(np.float32)
        return action


class Chase:
    """An aiming heuristic: fly at the opponent (the heading follows the velocity), slowing near it."""

    def __init__(self, config: DuelConfig | None = None, stop_distance: float = 1.5):
        self.config = config or DuelConfig()
        self.stop_distance = stop_distance

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.config
        delta = (obs[:, OPP_POSITION] - obs[:, OWN_POSITION]).astype(np.float64) * 10.0
        distance = np.linalg.norm(delta, axis=1, keepdims=True)
        direction = delta / np.maximum(distance, 1e-9)
        desired_speed = np.where(distance > self.stop_distance, cfg.v_max, 0.2 * cfg.v_max)
        velocity = obs[:, OWN_VELOCITY].astype(np.float64) * cfg.v_max
        action: npt.NDArray[np.float32] = np.clip((desired_speed * direction - velocity) / cfg.dt,
                                                  -cfg.a_max, cfg.a_max).astype(np.float32)
        return action

    def reset(self, done: np.ndarray) -> None:
        pass


class Flank(Chase):
    """A stronger aiming heuristic: circle outside the opponent's weapon cone, then close in from behind.

    While the opponent points at it (its attack angle below ``front_angle``), it steers for a
    point ``orbit_radius`` from the opponent, rotated 60 degrees around it away from the
    opponent's heading; once off the opponent's nose it flies straight at it.
    """

    def __init__(self, config: DuelConfig | None = None, orbit_radius: float = 4.0, front_angle: float = 75.0):
        super().__init__(config)
        self.orbit_radius = orbit_radius
        self.cos_front = np.cos(np.radians(front_angle))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.config
        own = obs[:, OWN_POSITION].astype(np.float64) * 10.0
        opp = obs[:, OPP_POSITION].astype(np.float64) * 10.0
        opp_heading = obs[:, OPP_HEADING].astype(np.float64)
        away = own - opp
        distance = np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
        away /= distance
        in_front = (away * opp_heading).sum(axis=1) > self.cos_front
        # Rotate 60 degrees around the opponent, on the side that leads away from its nose.
        side = np.sign(opp_heading[:, 0] * away[:, 1] - opp_heading[:, 1] * away[:, 0]) + (away[:, 0] == 0)
        angle = np.radians(60.0) * np.where(side == 0, 1.0, side)
        cos, sin = np.cos(angle), np.sin(angle)
        orbit = np.stack([cos * away[:, 0] - sin * away[:, 1], sin * away[:, 0] + cos * away[:, 1]], axis=1)
        target = np.where(in_front[:, None], opp + self.orbit_radius * orbit, opp)
        delta = target - own
        reach = np.maximum(np.linalg.norm(delta, axis=1, keepdims=True), 1e-9)
        desired = cfg.v_max * delta / reach
        velocity = obs[:, OWN_VELOCITY].astype(np.float64) * cfg.v_max
        action: npt.NDArray[np.float32] = np.clip((desired - velocity) / cfg.dt, -cfg.a_max,
                                                  cfg.a_max).astype(np.float32)
        return action


SCRIPTED = ("stationary", "bouncing", "random", "chase", "flank")


def make_policy(name: str, seed: int | None = None,
                config: DuelConfig | None = None) -> Still | Bouncing | RandomPolicy | Chase:
    """A scripted policy by name: one of :data:`SCRIPTED`."""
    if name == "stationary":
        return Still()
    if name == "bouncing":
        return Bouncing(seed, config)
    if name == "random":
        return RandomPolicy(seed, config)
    if name == "chase":
        return Chase(config)
    if name == "flank":
        return Flank(config)
    raise ValueError(f"unknown scripted policy {name!r}; choose one of {', '.join(SCRIPTED)}")
