"""The world under both envs: arenas x seats of docs/model.md §1 in one pymunk space, one set of formulas.

``DuelVectorEnv`` steps a :class:`World` of n arenas and ``duel_v0`` a :class:`SingleWorld` (one
arena), as MPE2's ``core.World`` sits under its envs; the envs add only their APIs (seeding and
auto-reset; agents, dicts, infos and rendering).

Every formula of a step (motion §1.1-1.2, heading §1.3, aim and firing §1.4, reward §1.5,
observation §1.6) is written once, on x and y components, with ``xp`` (duel2d.backend) for the functions that
depend on how the numbers are held. A ``World`` holds numpy arrays and its ``xp`` is numpy: a
per-agent formula takes every agent of every arena at once, one between the seats every arena
at once. A ``SingleWorld`` holds Python floats and its ``xp`` is the math module: the formulas
take one agent, or the one arena, at a time, since on one arena numpy's cost per call would be
most of a step. numpy's ``exp`` and ``hypot`` may differ from the math module's in the last bit,
so the two worlds agree to rounding, each exactly reproducible.

The outcome has one encoding: ``Step.result``, seat a's signed result (+1 win, -1 loss, 0 draw;
seat b's is its negation), read on the steps that end an episode. duel_v0's infos turn it into a
:class:`duel2d.Outcome` code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Generic, NamedTuple, TypeVar, cast, overload

import numpy as np
import numpy.typing as npt
import pymunk
import pymunk.batch

from duel2d.backend import NUMPY, SCALAR, Backend, BoolArray, Flag, FloatArray, Number, Pair, Sight, Signed, Vectors
from duel2d.layout import ENCODING, KINEMATICS, NUM_OBSTACLES, OBS_DIM
from duel2d.physics import Contacts, DuelConfig, body_order, build_space, line_of_sight

_NumberT = TypeVar("_NumberT", covariant=True)
_FlagT = TypeVar("_FlagT", covariant=True)
_SignedT = TypeVar("_SignedT", covariant=True)


class Step(NamedTuple, Generic[_NumberT, _FlagT, _SignedT]):
    """One step of every arena, from seat a's view (seat b's reward, shaping, terminal and result are
    the negations): a World's ``Step[Number, Flag, Signed]`` holds arrays, a SingleWorld's floats, bools
    and an int."""

    reward: _NumberT      # shaping + terminal (docs/model.md §1.5)
    shaping: _NumberT
    terminal: _NumberT    # +win_reward, -win_reward or 0
    result: _SignedT      # +1 a won, -1 a lost, 0 a draw (or the episode goes on)
    terminated: _FlagT    # someone can fire
    truncated: _FlagT     # max_cycles reached with no shot
    sight: tuple[_NumberT, _NumberT, _NumberT, _FlagT, _FlagT, _FlagT]  # World.sight() after the move


# --- the formulas: plain floats or arrays over arenas, with xp ---------------------------

@overload
def accelerate(vx: float, vy: float, ux: float, uy: float, config: DuelConfig, xp: Backend) -> tuple[float, float]: ...
@overload
def accelerate(vx: Number, vy: Number, ux: Number, uy: Number, config: DuelConfig, xp: Backend) -> Pair: ...
def accelerate(vx: Number, vy: Number, ux: Number, uy: Number, config: DuelConfig, xp: Backend) -> Pair:
    """§1.1: ``v' = v + clip(u, -a_max, a_max) dt``, then the speed clamp ``|v'| <= v_max``."""
    a_max, v_max = config.a_max, config.v_max
    vx = vx + xp.clip(ux, -a_max, a_max) * config.dt
    vy = vy + xp.clip(uy, -a_max, a_max) * config.dt
    scale = v_max / xp.maximum(xp.hypot(vx, vy), v_max)  # 1 unless too fast
    return vx * scale, vy * scale


@overload
def turn(hx: float, hy: float, vx: float, vy: float, eps: float, xp: Backend) -> tuple[float, float]: ...
@overload
def turn(hx: Number, hy: Number, vx: Number, vy: Number, eps: float, xp: Backend) -> Pair | FloatArray: ...
def turn(hx: Number, hy: Number, vx: Number, vy: Number, eps: float, xp: Backend) -> Pair | FloatArray:
    """§1.3: the heading is the unit velocity while the speed exceeds ``heading_eps``, else the last heading."""
    speed = xp.hypot(vx, vy)
    moving = speed > eps
    speed = speed + xp.logical_not(moving)  # never 0: where the agent is not moving the quotient is not used
    return xp.where(moving, (vx / speed, vy / speed), (hx, hy))


def shaping_reward(cos_self: Number, cos_opp: Number, distance: Number, config: DuelConfig,
                   exp: Callable[[Number], Number] = math.exp) -> Number:
    """§1.5: the per-step shaping ``k_ang r_ang + k_dist w(d) r_ang``, with
    ``r_ang = (cos theta_self - cos theta_opp) / 2`` and ``w(d) = exp(-(d - d_safe)^2 / (2 sigma^2))``."""
    r_ang = (cos_self - cos_opp) * 0.5
    window = exp(-((distance - config.d_safe) ** 2) / (2.0 * config.sigma ** 2))
    return config.k_ang * r_ang + config.k_dist * window * r_ang


def aim(pa: Pair, pb: Pair, ha: Pair, hb: Pair, xp: Backend) -> tuple[Number, Number, Number, Flag]:
    """§1.3: (cos theta_a, cos theta_b, d, apart) of agents a and b at ``pa``, ``pb`` heading ``ha``, ``hb``.

    ``cos theta_a = h_a . (p_b - p_a) / d`` with ``d = |p_b - p_a|`` (theta_b likewise toward a), 1 where
    the two share a point (``apart`` false). Components may be arrays of any shapes that broadcast."""
    dx, dy = pb[0] - pa[0], pb[1] - pa[1]
    distance = xp.hypot(dx, dy)
    apart = distance > 0.0
    length = distance + xp.logical_not(apart)  # 1 where the two share a point (and dx = dy = 0)
    dx, dy = dx / length, dy / length
    cos_a = xp.where(apart, xp.clip(ha[0] * dx + ha[1] * dy, -1.0, 1.0), 1.0)
    cos_b = xp.where(apart, xp.clip(-(hb[0] * dx + hb[1] * dy), -1.0, 1.0), 1.0)
    return cos_a, cos_b, distance, apart


def initial_heading(x: float, y: float) -> tuple[float, float]:
    """§1.3: the unit vector from (x, y) toward the arena centre, the origin; +x at the centre itself."""
    norm = math.hypot(x, y)
    return (-x / norm, -y / norm) if norm > 0.0 else (1.0, 0.0)


def draw_spawns(rng: np.random.Generator, config: DuelConfig, team_size: int = 1) -> list[list[float]]:
    """§1 and §5.1: start positions, uniform in the spawn boxes: team a's ``team_size`` agents in
    ``spawn_a``, then team b's in ``spawn_b``, drawn in that order (seats a and b at ``team_size`` 1)."""
    spawns = []
    for xmin, xmax, ymin, ymax in (config.spawn_a, config.spawn_b):
        for _ in range(team_size):
            spawns.append(rng.uniform((xmin, ymin), (xmax, ymax)).tolist())
    return spawns


def encoding(config: DuelConfig, sign: float) -> np.ndarray:
    """§1.6: the environment encoding ``e`` in a frame rotated by 0 (sign +1) or 180 degrees (sign -1).

    Each obstacle's (xmin, xmax, ymin, ymax) / 10, boxes sorted by (xmin, ymin), then the
    arena's corners / 10 counter-clockwise from the one of smallest x and y. The observation
    layout (``duel2d.layout``) has room for exactly ``NUM_OBSTACLES`` boxes.
    """
    if len(config.obstacles) != NUM_OBSTACLES:
        raise ValueError(f"the duel2d envs need exactly {NUM_OBSTACLES} obstacles (the observation layout encodes "
                         f"{NUM_OBSTACLES} boxes), got {len(config.obstacles)}")
    boxes = []
    for xmin, xmax, ymin, ymax in config.obstacles:
        xs, ys = sorted((sign * xmin, sign * xmax)), sorted((sign * ymin, sign * ymax))
        boxes.append((xs[0], xs[1], ys[0], ys[1]))
    boxes.sort(key=lambda b: (b[0], b[2]))
    low, high = sorted((sign * config.arena[0], sign * config.arena[1]))
    corners = [(low, low), (high, low), (high, high), (low, high)]
    return np.array([v / 10.0 for box in boxes for v in box] + [v / 10.0 for c in corners for v in c])


# --- the world ---------------------------------------------------------------------------

class World:
    """``num_arenas`` arenas of two seats in one pymunk space (agents never touch, so arenas never meet).

    ``positions``, ``velocities`` and ``headings`` are world-frame arrays ``(num_arenas, 2, 2)``
    indexed [arena, seat (0 = a, 1 = b), x or y]; ``steps`` ``(num_arenas,)`` counts each arena's
    steps in its episode. pymunk keeps nothing across steps: every step writes the agents into it anew.
    """

    xp = NUMPY
    team_size = 1  # agents per seat: one in a duel, n in the team duels of §5 (duel2d.teams_world)
    # The state: arrays here, lists of floats and an int in a SingleWorld (which redeclares them).
    positions: FloatArray
    velocities: FloatArray
    headings: FloatArray
    steps: npt.NDArray[np.int64]

    def __init__(self, config: DuelConfig, num_arenas: int):
        self.config, self.num_arenas = config, num_arenas
        self.space, bodies = build_space(config, 2 * self.team_size * num_arenas)
        self.contacts = Contacts(self.space, bodies, config.eta)
        self.cos_phi_max = self.xp.cos(self.xp.radians(config.phi_max))
        self.frame_signs = np.repeat(_SEAT_FRAMES, self.team_size, axis=0)  # each agent's seat, as _SEAT_FRAMES
        self._init_state()
        self._frames = self._encoded_frames()

    def _init_state(self) -> None:
        n, agents = self.num_arenas, 2 * self.team_size
        self.positions, self.velocities, self.headings = (np.zeros((n, agents, 2)) for _ in range(3))
        self.steps = np.zeros(n, dtype=np.int64)
        self._index_bodies()

    def _encoded_frames(self) -> npt.NDArray[np.float32]:
        """Each seat's observation with e filled in (§1.6) and 0 elsewhere, ``(num_arenas, 2, OBS_DIM)``."""
        frames = np.zeros((self.num_arenas, 2, OBS_DIM), dtype=np.float32)
        frames[:, 0, ENCODING] = encoding(self.config, 1.0)
        frames[:, 1, ENCODING] = encoding(self.config, -1.0)  # seat b's frame: the world rotated by 180 degrees
        return frames

    def _index_bodies(self) -> None:
        # Body 2 n i + k is arena i, agent k (n agents per seat); pymunk's batch records list it at its own row.
        count, self._record_rows, self._record_agents = body_order(self.space, self.contacts.bodies)
        self._records = np.zeros((count, _LAYOUT.float_stride))

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._index_bodies()  # pymunk gives bodies new ids (and maybe a new order) when unpickled

    # --- how the numbers are held: the formulas applied to all agents, pymunk read and written ---

    @staticmethod
    def seats(array: FloatArray) -> tuple[Pair, Pair]:
        """((a's x, a's y), (b's x, b's y)) of an array laid out as ``positions``: views, one entry per arena."""
        return (array[:, 0, 0], array[:, 0, 1]), (array[:, 1, 0], array[:, 1, 1])

    def _accelerate(self, actions: Vectors) -> None:
        """:func:`accelerate` for every agent of every arena in one go; seat b's frame is rotated by 180 degrees."""
        v, u = self.velocities, actions * self.frame_signs
        v[..., 0], v[..., 1] = accelerate(v[..., 0], v[..., 1], u[..., 0], u[..., 1], self.config, NUMPY)

    def _turn(self) -> None:
        """:func:`turn` for every agent of every arena in one go."""
        h, v = self.headings, self.velocities
        h[..., 0], h[..., 1] = turn(h[..., 0], h[..., 1], v[..., 0], v[..., 1], self.config.heading_eps, NUMPY)

    @staticmethod
    def _both_rows(row_a: tuple[Number, ...], row_b: tuple[Number, ...]) -> FloatArray:
        """Seat a's and seat b's rows, ``(num_arenas, 2, len)``, from each seat's tuple of entries."""
        return np.array((row_a, row_b)).transpose(2, 0, 1)

    def _move(self) -> None:
        """§1.1-1.2: ``Space.step`` moves every agent by ``v' dt``, then the contacts move them back out."""
        records = self._records
        records[self._record_rows, _POSITION_COLUMNS] = self.positions.reshape(-1, 2)[self._record_agents]
        records[self._record_rows, _VELOCITY_COLUMNS] = self.velocities.reshape(-1, 2)[self._record_agents]
        buffer = pymunk.batch.Buffer()
        buffer.set_float_buf(records.ravel())
        pymunk.batch.set_space_bodies(self.space, _STATE_FIELDS, buffer)
        self.space.step(self.config.dt)
        buffer = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, _POSITION, buffer)
        moved = np.frombuffer(buffer.float_buf(), dtype=np.float64).reshape(-1, 2)
        self.positions.reshape(-1, 2)[self._record_agents] = moved[self._record_rows]
        if self.contacts.has_contacts():
            self.contacts.resolve(self.positions.reshape(-1, 2), self.velocities.reshape(-1, 2))

    def _line_of_sight(self, pa: Pair, pb: Pair, apart: Flag, in_range: Flag) -> Flag:
        """Whether no obstacle blocks the segment a-b, asked only where a shot is otherwise possible."""
        asked = cast("BoolArray", apart & in_range)  # a World's flags are arrays
        clear = np.ones(asked.shape, dtype=bool)
        if asked.any():
            ax, ay, bx, by = (np.broadcast_to(c, asked.shape)[asked].tolist() for c in (*pa, *pb))
            clear[asked] = [line_of_sight(self.space, self.config.obstacles, a, b)
                            for a, b in zip(zip(ax, ay), zip(bx, by))]
        return clear

    # --- episodes and steps ----------------------------------------------------------------

    def start(self, arena: int, positions: Vectors, velocities: Vectors = ((0.0, 0.0), (0.0, 0.0)),
              headings: Sequence[Sequence[float] | None] = (None, None)) -> None:
        """Begin an episode in ``arena``: both seats' world-frame positions, velocities (at rest unless
        given) and headings (toward the centre where not given, §1.3)."""
        self.positions[arena] = positions
        self.velocities[arena] = velocities
        self.headings[arena] = [h if h is not None else initial_heading(*p) for p, h in zip(positions, headings)]
        self.steps[arena] = 0

    def step(self, actions: Vectors) -> Step[Number, Flag, Signed]:
        """One step of every arena with own-frame actions, laid out as ``positions``, finite: the front-ends
        (duel_v0, DuelVectorEnv) refuse any other."""
        cfg, xp = self.config, self.xp
        self._accelerate(actions)
        self._move()
        self._turn()
        self.steps += 1

        sight = self.sight()
        cos_a, cos_b, distance, _, can_a, can_b = sight
        shaping = shaping_reward(cos_a, cos_b, distance, cfg, xp.exp)
        result = xp.signed(can_a) - xp.signed(can_b)
        terminal = cfg.win_reward * result
        terminated = can_a | can_b
        truncated = xp.logical_not(terminated) & (self.steps >= cfg.max_cycles)
        return Step(shaping + terminal, shaping, terminal, result, terminated, truncated, sight)

    def sight(self) -> Sight:
        """§1.3-1.4 per arena: (cos theta_a, cos theta_b, distance, line of sight, can_fire_a, can_fire_b)."""
        pa, pb = self.seats(self.positions)
        ha, hb = self.seats(self.headings)
        return self.sight_between(pa, pb, ha, hb)

    def sight_between(self, pa: Pair, pb: Pair, ha: Pair, hb: Pair, able: Flag = True) -> Sight:
        """§1.4 between agents a and b (:func:`aim`'s arguments): (cos theta_a, cos theta_b, distance, line of
        sight, can_fire_a, can_fire_b).

        i can fire when ``theta_i <= phi_max``, the distance is at most ``d_max`` and no obstacle blocks
        the line; ``able`` masks the pairs that may fire at all (both in play, §5.2)."""
        cos_a, cos_b, distance, apart = aim(pa, pb, ha, hb, self.xp)
        aimed_a, aimed_b = cos_a >= self.cos_phi_max, cos_b >= self.cos_phi_max
        in_range = (distance <= self.config.d_max) & (aimed_a | aimed_b) & able
        clear = self._line_of_sight(pa, pb, apart, in_range)
        in_range = in_range & clear
        return cos_a, cos_b, distance, clear, in_range & aimed_a, in_range & aimed_b

    def observations(self) -> npt.NDArray[np.float32]:
        """§1.6: each seat's own-frame observation, ``(num_arenas, 2, OBS_DIM)`` (``(2, OBS_DIM)`` in a
        SingleWorld): own position / 10, velocity / v_max and heading, the other's, then e."""
        w = 1.0 / self.config.v_max
        pa, pb = self.seats(self.positions)
        va, vb = self.seats(self.velocities)
        (hax, hay), (hbx, hby) = self.seats(self.headings)
        pax, pay, pbx, pby = pa[0] * 0.1, pa[1] * 0.1, pb[0] * 0.1, pb[1] * 0.1
        vax, vay, vbx, vby = va[0] * w, va[1] * w, vb[0] * w, vb[1] * w
        obs = self._frames.copy()
        # Seat b sees the world rotated by 180 degrees: every vector negated.
        obs[..., KINEMATICS] = self._both_rows((pax, pay, vax, vay, hax, hay, pbx, pby, vbx, vby, hbx, hby),
                                               (-pbx, -pby, -vbx, -vby, -hbx, -hby, -pax, -pay, -vax, -vay, -hax, -hay))
        return obs


_SEAT_FRAMES = np.array([[1.0], [-1.0]])  # per seat, broadcast over (arenas, seat, x or y)
_POSITION, _VELOCITY = pymunk.batch.BodyFields.POSITION, pymunk.batch.BodyFields.VELOCITY
_STATE_FIELDS = _POSITION | _VELOCITY
_LAYOUT = pymunk.batch.get_body_layout(_STATE_FIELDS)
_POSITION_COLUMNS = slice(_LAYOUT[_POSITION][0], _LAYOUT[_POSITION][0] + 2)
_VELOCITY_COLUMNS = slice(_LAYOUT[_VELOCITY][0], _LAYOUT[_VELOCITY][0] + 2)


# pymunk's Body passes every attribute set through a Python-level __setattr__ (a typing aid); setting
# the velocity through the property itself skips that frame, a tenth of a SingleWorld step.
_VELOCITY_PROPERTY: property = vars(pymunk.Body)["velocity"]
_set_velocity = _VELOCITY_PROPERTY.__set__


class SingleWorld(World):
    """The world of one arena, in Python floats: ``positions``, ``velocities`` and ``headings`` are
    ``[[x, y], [x, y]]`` (seat a, then b) and ``steps`` an int. Its two pymunk bodies keep their state
    between steps, and only what changed is written to them."""

    xp = SCALAR
    # A SingleWorld's state, in place of World's arrays: it is not a World's in type, only in use.
    positions: list[list[float]]  # type: ignore[assignment]
    velocities: list[list[float]]  # type: ignore[assignment]
    headings: list[list[float]]  # type: ignore[assignment]
    steps: int  # type: ignore[assignment]

    def __init__(self, config: DuelConfig):
        super().__init__(config, 1)

    if TYPE_CHECKING:  # World's, on one arena's floats and bools
        def step(self, actions: Vectors) -> Step[float, bool, int]: ...
        def sight(self) -> tuple[float, float, float, bool, bool, bool]: ...

    def _init_state(self) -> None:
        self.positions, self.velocities = [[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]
        self.headings = [[1.0, 0.0], [-1.0, 0.0]]
        self.steps = 0

    def _encoded_frames(self) -> npt.NDArray[np.float32]:
        frames: npt.NDArray[np.float32] = super()._encoded_frames()[0]  # (2, OBS_DIM): the one arena
        return frames

    def _index_bodies(self) -> None:
        pass  # the two bodies are read and written one by one

    @staticmethod
    def seats(array: list[list[float]]) -> tuple[Pair, Pair]:  # type: ignore[override]  # its state's lists
        return array[0], array[1]  # the [x, y] lists themselves

    def _accelerate(self, actions: Vectors) -> None:
        (uax, uay), (ubx, uby) = actions
        va, vb = self.velocities
        va[0], va[1] = accelerate(va[0], va[1], uax, uay, self.config, SCALAR)
        vb[0], vb[1] = accelerate(vb[0], vb[1], -ubx, -uby, self.config, SCALAR)  # seat b's frame, rotated

    def _turn(self) -> None:
        (ha, hb), (va, vb), eps = self.headings, self.velocities, self.config.heading_eps
        ha[0], ha[1] = turn(ha[0], ha[1], va[0], va[1], eps, SCALAR)
        hb[0], hb[1] = turn(hb[0], hb[1], vb[0], vb[1], eps, SCALAR)

    @staticmethod
    def _both_rows(  # type: ignore[override]  # the two rows themselves: numpy takes them as its array
            row_a: tuple[Number, ...], row_b: tuple[Number, ...]) -> tuple[tuple[Number, ...], tuple[Number, ...]]:
        return row_a, row_b

    def _move(self) -> None:
        body_a, body_b = self.contacts.bodies
        (pa, pb), (va, vb) = self.positions, self.velocities
        _set_velocity(body_a, va)
        _set_velocity(body_b, vb)
        self.space.step(self.config.dt)
        pa[0], pa[1] = body_a.position
        pb[0], pb[1] = body_b.position
        if self.contacts.has_contacts():
            for i in self.contacts.resolve(self.positions, self.velocities):
                # pymunk takes any (x, y) sequence, though its annotations say tuple.
                self.contacts.bodies[i].position = self.positions[i]  # type: ignore[assignment]
                self.contacts.bodies[i].velocity = self.velocities[i]  # type: ignore[assignment]

    def _line_of_sight(  # type: ignore[override]  # a SingleWorld's pairs are its state's [x, y] lists
            self, pa: list[float], pb: list[float], apart: Flag, in_range: Flag) -> Flag:
        """Asked wherever the seats are apart: duel_v0's infos report it on every step."""
        return line_of_sight(self.space, self.config.obstacles, pa, pb) if apart else True

    def start(self, arena: int, positions: Vectors, velocities: Vectors = ((0.0, 0.0), (0.0, 0.0)),
              headings: Sequence[Sequence[float] | None] = (None, None)) -> None:
        """Begin the episode (``arena`` is 0), as :meth:`World.start`."""
        self.positions = [[float(x), float(y)] for x, y in positions]
        self.velocities = [[float(x), float(y)] for x, y in velocities]
        self.headings = [[float(v) for v in (h if h is not None else initial_heading(*p))]
                         for p, h in zip(self.positions, headings)]
        self.steps = 0
        for body, p, v in zip(self.contacts.bodies, self.positions, self.velocities):
            body.position, body.velocity = p, v  # type: ignore[assignment]  # (x, y) lists, as in _move
