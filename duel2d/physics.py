"""The arena's constants and its pymunk space: walls, obstacles and agent discs, contacts, line of sight.

Everything here follows ``docs/model.md`` §1; :mod:`duel2d.world` steps it. The motion of one step is,
per agent:

1. ``a = clip(u, -a_max, a_max)``; ``v' = v + a dt``, clamped to ``|v'| <= v_max`` (§1.1);
2. ``p' = p + v' dt``, integrated by pymunk's ``Space.step(dt)``, which also finds the contacts;
3. at each contact with a wall or an obstacle, the agent is moved back out along the contact
   normal to touching distance and, if it was moving into the surface, its velocity becomes
   ``eta (v' - 2 (v' . n) n)`` (§1.2). Pymunk's own contact response is switched off
   (no restitution, no friction, no position bias): pymunk only finds the contacts.

The agent ends the step touching the surface rather than at the mirror image of its path: a
first-order contact model whose position error is at most ``|v'| dt`` on the impact step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self, cast

import numpy as np
import numpy.typing as npt
import pymunk
import pymunk.batch

from duel2d.layout import (
    OBS_DIM,
    OPP_HEADING,
    OPP_VELOCITY,
    OWN_HEADING,
    OWN_VELOCITY,
    STATE_DIM,
    STATE_HEADINGS,
    STATE_VELOCITIES,
)
from tomlconfig import ConfigError, TomlConfig, param

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class DuelConfig(TomlConfig):
    """Every constant of docs/model.md §1, mirrored one to one by ``configs/duel2d.toml``."""

    arena: tuple[float, float] = param((-10.0, 10.0), "the square arena: x and y in [low, high], m")
    obstacles: tuple[Box, ...] = param(((-5.0, -1.0, -2.0, 4.0), (1.0, 5.0, -4.0, 2.0)),
                                       "axis-aligned boxes [xmin, xmax, ymin, ymax], m")
    spawn_a: Box = param((-9.0, -6.0, -9.0, -6.0), "seat a starts uniformly in [xmin, xmax, ymin, ymax], m")
    spawn_b: Box = param((6.0, 9.0, 6.0, 9.0), "seat b starts uniformly in [xmin, xmax, ymin, ymax], m")
    agent_radius: float = param(0.2, "contact radius of an agent, m", low=0.0, high=5.0, low_open=True)
    dt: float = param(0.1, "step length, s", low=0.0, high=1.0, low_open=True)
    a_max: float = param(2.0, "per-component bound on acceleration, m/s^2", low=0.0, low_open=True)
    v_max: float = param(2.0, "bound on speed, m/s", low=0.0, low_open=True)
    eta: float = param(0.8, "damping factor of a reflection", low=0.0, high=1.0, low_open=True)
    d_max: float = param(3.0, "weapon range, m", low=0.0, low_open=True)
    phi_max: float = param(30.0, "weapon half-angle, degrees", low=0.0, high=180.0)
    max_cycles: int = param(300, "time limit of an episode, steps", low=1)
    heading_eps: float = param(1e-3, "below this speed the heading is kept, m/s", low=0.0)
    win_reward: float = param(10.0, "terminal reward: +win_reward on a win, -win_reward on a loss", low=0.0)
    d_safe: float = param(3.5, "safety radius, the centre of the distance window, m", low=0.0)
    sigma: float = param(1.0, "width of the distance window, m", low=0.0, low_open=True)
    k_ang: float = param(0.02, "weight of the angular shaping term", low=0.0)
    k_dist: float = param(0.03, "weight of the distance-window shaping term", low=0.0)

    @classmethod
    def from_toml(cls, path: str | Path | None, **overrides: Any) -> Self:
        """Read ``path`` as every config does; ``None`` gives the defaults (those of configs/duel2d.toml),
        as ``EgoConfig.from_toml(None)`` and ``LeagueConfig.from_toml(None)`` do."""
        if path is None:
            return cls.from_dict(overrides)
        return super().from_toml(path, **overrides)

    def check(self) -> None:
        low, high = self.arena
        if not (low < high and low == -high):
            raise ConfigError(f"arena: must be [-L, L] with L > 0 (own frames rotate about the origin), "
                              f"got {list(self.arena)}")
        for name in ("obstacles", "spawn_a", "spawn_b"):
            boxes = self.obstacles if name == "obstacles" else (getattr(self, name),)
            for box in boxes:
                xmin, xmax, ymin, ymax = box
                if not (xmin < xmax and ymin < ymax):
                    raise ConfigError(f"{name}: {box} needs xmin < xmax and ymin < ymax")
                if not (low <= xmin and xmax <= high and low <= ymin and ymax <= high):
                    raise ConfigError(f"{name}: {box} lies outside the arena {self.arena}")
        for name in ("spawn_a", "spawn_b"):
            xmin, xmax, ymin, ymax = getattr(self, name)
            corners = [(x, y) for x in (xmin, xmax) for y in (ymin, ymax)]
            if any(not self.disc_fits(x, y) for x, y in corners) or any(
                    _boxes_overlap(getattr(self, name), box, self.agent_radius) for box in self.obstacles):
                raise ConfigError(f"{name}: an agent of radius {self.agent_radius} spawned in "
                                  f"{getattr(self, name)} could touch a wall or an obstacle")
        thinnest = min([high - low] + [min(b[1] - b[0], b[3] - b[2]) for b in self.obstacles])
        if self.v_max * self.dt >= self.agent_radius + thinnest / 2:
            raise ConfigError(f"v_max * dt = {self.v_max * self.dt} must stay below agent_radius + half "
                              f"the thinnest obstacle ({self.agent_radius + thinnest / 2}) or agents tunnel")

    def disc_fits(self, x: float, y: float) -> bool:
        """Whether an agent centred at (x, y) lies inside the arena and clear of every obstacle."""
        low, high = self.arena
        r = self.agent_radius
        if not (low + r <= x <= high - r and low + r <= y <= high - r):
            return False
        return all(_point_box_distance(x, y, box) >= r for box in self.obstacles)


def _point_box_distance(x: float, y: float, box: Box) -> float:
    xmin, xmax, ymin, ymax = box
    dx = max(xmin - x, 0.0, x - xmax)
    dy = max(ymin - y, 0.0, y - ymax)
    return math.hypot(dx, dy)


def _boxes_overlap(a: Box, b: Box, margin: float) -> bool:
    return a[0] < b[1] + margin and b[0] - margin < a[1] and a[2] < b[3] + margin and b[2] - margin < a[3]


# --- the pymunk world ------------------------------------------------------------------

AGENT_COLLISION_TYPE = 1
AGENT_CATEGORY = 0b001
WALL_CATEGORY = 0b010
OBSTACLE_CATEGORY = 0b100
# Agents share a group, so pymunk never makes contacts between them (docs/model.md §1: they pass through).
AGENT_FILTER = pymunk.ShapeFilter(group=1, categories=AGENT_CATEGORY, mask=WALL_CATEGORY | OBSTACLE_CATEGORY)
LINE_OF_SIGHT_FILTER = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)
ARBITER_FIELDS = (pymunk.batch.ArbiterFields.BODY_A_ID | pymunk.batch.ArbiterFields.BODY_B_ID
                  | pymunk.batch.ArbiterFields.NORMAL | pymunk.batch.ArbiterFields.DISTANCE_1)


def build_space(config: DuelConfig, num_agents: int) -> tuple[pymunk.Space, list[pymunk.Body]]:
    """One pymunk space holding the walls, the obstacles and ``num_agents`` agent discs.

    Many arenas share one space: their geometry is identical and agents never touch
    each other, so the contacts of every agent are those of its own arena.
    The walls are boxes as thick as the arena, so nothing can pass through them.
    """
    space = pymunk.Space()
    space.collision_bias = 1.0  # no position correction by pymunk: we move agents out ourselves
    space.collision_persistence = 1  # keep no contact past its step: the batch API reports cached ones too
    low, high = config.arena
    size = high - low
    walls = [(low - size, low, low - size, high + size), (high, high + size, low - size, high + size),
             (low, high, low - size, low), (low, high, high, high + size)]
    for box, category in [(w, WALL_CATEGORY) for w in walls] + [(o, OBSTACLE_CATEGORY) for o in config.obstacles]:
        xmin, xmax, ymin, ymax = box
        shape = pymunk.Poly(space.static_body, [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])
        shape.elasticity, shape.friction = 0.0, 0.0
        shape.filter = pymunk.ShapeFilter(categories=category)
        space.add(shape)
    bodies = []
    for _ in range(num_agents):
        body = pymunk.Body(1.0, math.inf)
        disc = pymunk.Circle(body, config.agent_radius)
        disc.elasticity, disc.friction = 0.0, 0.0
        disc.filter = AGENT_FILTER
        disc.collision_type = AGENT_COLLISION_TYPE
        space.add(body, disc)
        bodies.append(body)
    return space, bodies


def body_order(space: pymunk.Space, bodies: list[pymunk.Body]) -> tuple[int, np.ndarray, np.ndarray]:
    """How pymunk's batch API orders the bodies: (record count, rows, agent index of each row).

    The batch records also cover the space's static body, which is no agent.
    """
    buffer = pymunk.batch.Buffer()
    pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, buffer)
    native_ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp).tolist()
    index_of = {body.id: i for i, body in enumerate(bodies)}
    rows = [row for row, body_id in enumerate(native_ids) if body_id in index_of]
    agents = [index_of[native_ids[row]] for row in rows]
    return len(native_ids), np.array(rows, dtype=np.intp), np.array(agents, dtype=np.intp)


class Contacts:
    """Reads the contacts of the last ``Space.step`` and applies docs/model.md §1.2 to them."""

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body], eta: float):
        self.space = space
        self.eta = eta
        self.bodies = list(bodies)
        self.agent_of_id = {body.id: i for i, body in enumerate(bodies)}
        self._buffer = pymunk.batch.Buffer()
        # A callback flags steps with contacts, so that contact-free steps cost nothing.
        self._flag = {"touched": False}
        space.on_collision(AGENT_COLLISION_TYPE, None, pre_solve=_flag_contact, data=self._flag)

    def __getstate__(self) -> dict[str, object]:
        return {k: v for k, v in self.__dict__.items() if k not in ("_buffer", "agent_of_id")}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._buffer = pymunk.batch.Buffer()
        # pymunk gives bodies new ids when a space is copied or unpickled.
        self.agent_of_id = {body.id: i for i, body in enumerate(self.bodies)}

    def has_contacts(self) -> bool:
        """Fetch the contacts of the last ``Space.step``; whether there are any."""
        if not self._flag["touched"]:
            return False
        self._flag["touched"] = False
        self._buffer.clear()
        pymunk.batch.get_space_arbiters(self.space, ARBITER_FIELDS, self._buffer)
        return len(self._buffer.float_buf()) > 0

    def _rows(self) -> list[tuple[int, float, float, float]]:
        """(agent index, outward unit normal x and y (surface to agent), signed gap) of each contact."""
        floats = memoryview(self._buffer.float_buf()).cast("d").tolist()
        ids = memoryview(self._buffer.int_buf()).cast("P").tolist()
        rows: list[tuple[int, float, float, float]] = []
        for k in range(len(floats) // 3):
            nx, ny, gap = floats[3 * k:3 * k + 3]
            id_a, id_b = ids[2 * k], ids[2 * k + 1]
            # pymunk's normal points from shape A to shape B; we want it pointing at the agent.
            if id_a in self.agent_of_id:
                rows.append((self.agent_of_id[id_a], -nx, -ny, gap))
            else:
                rows.append((self.agent_of_id[id_b], nx, ny, gap))
        return rows

    def resolve(self, positions: npt.NDArray[np.float64] | list[list[float]],
                velocities: npt.NDArray[np.float64] | list[list[float]]) -> list[int]:
        """Apply the fetched contacts in place; returns the agents that touched something.

        ``positions[i]`` and ``velocities[i]`` are agent i's mutable (x, y) pairs (lists or
        numpy rows). Contacts are a handful per step, so a loop over them beats array calls.
        Each contact moves the agent out along its normal to touching distance and reflects
        its velocity if it moves into the surface: ``v <- eta (v - 2 (v . n) n)`` (docs/model.md §1.2).
        An agent in a corner of the arena touches two walls, and both contacts apply in turn.
        """
        eta = self.eta
        touched = []
        for agent, nx, ny, gap in self._rows():
            p, v = positions[agent], velocities[agent]
            if gap < 0.0:
                p[0] -= gap * nx
                p[1] -= gap * ny
            v_dot_n = v[0] * nx + v[1] * ny
            if v_dot_n < 0.0:
                v[0] = eta * (v[0] - 2.0 * v_dot_n * nx)
                v[1] = eta * (v[1] - 2.0 * v_dot_n * ny)
            touched.append(agent)
        return touched


def _flag_contact(arbiter: pymunk.Arbiter, space: pymunk.Space, flag: dict[str, bool]) -> None:
    flag["touched"] = True


# --- line of sight ----------------------------------------------------------------------

# Within this distance (m) of an obstacle's boundary pymunk decides a line of sight; farther away
# the verdict of _sight_verdict is pymunk's too, since both round at about 1e-14 m.
SIGHT_MARGIN = 1e-6


def line_of_sight(space: pymunk.Space, obstacles: tuple[Box, ...], a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether no obstacle blocks the segment from a to b (docs/model.md §1.4): pymunk's segment query.

    Nearly every segment passes each box by more than ``SIGHT_MARGIN`` or crosses one of its edges
    more than that inside the edge, from more than that outside to more than that past it; on those
    pymunk's query (chipmunk's ``cpPolyShapeSegmentQuery``, radius 0) surely reports a miss or a hit,
    so the verdict is taken here, several times faster than the query's Python wrapper. The rest
    (grazing, corners, endpoints on a boundary) is asked of pymunk.
    """
    verdict = _sight_verdict(a[0], a[1], b[0], b[1], obstacles, SIGHT_MARGIN)
    if verdict is None:
        start, end = cast("tuple[float, float]", tuple(a)), cast("tuple[float, float]", tuple(b))  # (x, y) pairs
        return space.segment_query_first(start, end, 0.0, LINE_OF_SIGHT_FILTER) is None
    return verdict


def _sight_verdict(ax: float, ay: float, bx: float, by: float, obstacles: tuple[Box, ...],
                   m: float) -> bool | None:
    """True: the segment passes every box by more than m; False: it crosses a box's edge as above; None: unsure."""
    dx, dy = bx - ax, by - ay
    length = math.hypot(dx, dy)
    if length < 1e-3:
        return None  # the direction of so short a segment is too uncertain for the test across it
    reach = m * length
    verdict: bool | None = True
    for xmin, xmax, ymin, ymax in obstacles:
        # Separated along x or y: both ends beyond the same side.
        if (ax < xmin - m and bx < xmin - m) or (ax > xmax + m and bx > xmax + m) \
                or (ay < ymin - m and by < ymin - m) or (ay > ymax + m and by > ymax + m):
            continue
        # Separated across the segment: every corner on one side of its line (cross products are length x distance).
        c1, c2 = (xmin - ax) * dy - (ymin - ay) * dx, (xmax - ax) * dy - (ymin - ay) * dx
        c3, c4 = (xmin - ax) * dy - (ymax - ay) * dx, (xmax - ax) * dy - (ymax - ay) * dx
        if min(c1, c2, c3, c4) > reach or max(c1, c2, c3, c4) < -reach:
            continue
        # Crossing an edge well inside it, entering from well outside and ending well past its line.
        if (ax < xmin - m < xmin + m < bx and ymin + m < ay + (xmin - ax) / dx * dy < ymax - m) \
                or (ax > xmax + m > xmax - m > bx and ymin + m < ay + (xmax - ax) / dx * dy < ymax - m) \
                or (ay < ymin - m < ymin + m < by and xmin + m < ax + (ymin - ay) / dy * dx < xmax - m) \
                or (ay > ymax + m > ymax - m > by and xmin + m < ax + (ymax - ay) / dy * dx < xmax - m):
            return False
        verdict = None
    return verdict


# --- bounds of the observation and state spaces -----------------------------------------

def observation_bounds(config: DuelConfig) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the OBS_DIM observation entries: positions and e scale with the arena, the rest is unit."""
    high = np.full(OBS_DIM, config.arena[1] / 10.0, dtype=np.float32)
    for unit in (OWN_VELOCITY, OWN_HEADING, OPP_VELOCITY, OPP_HEADING):
        high[unit] = 1.0
    return -high, high


def state_bounds(config: DuelConfig) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of ``state()``: both positions, both velocities, both headings, then e."""
    high = np.full(STATE_DIM, config.arena[1] / 10.0, dtype=np.float32)
    high[STATE_VELOCITIES] = 1.0
    high[STATE_HEADINGS] = 1.0
    return -high, high
