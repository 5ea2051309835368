"""duel_v0: a two-agent 2D duel with line of sight, attack angles and obstacles.

| Import             | ``from duel2d import duel_v0``                                   |
|--------------------|------------------------------------------------------------------|
| Actions            | Continuous                                                       |
| Parallel API       | Yes (``duel_v0.parallel_env()``; ``duel_v0.env()`` is the AEC form)|
| Agents             | ``agents = ["a", "b"]``                                          |
| Action shape       | (2,) (``duel2d.ACT_DIM``)                                        |
| Action values      | Box(-a_max, a_max, (2,), float32), a_max = 2 m/s^2              |
| Observation shape  | (28,) (``duel2d.OBS_DIM``; field slices in ``duel2d.layout``)    |
| Observation values | Box(-1, 1, (28,), float32) with the default arena                |
| State shape        | (28,) (``duel2d.STATE_DIM``)                                     |

Two point masses (radius 0.2 m) fly in the square [-10, 10]^2 m with two box obstacles
O1 = [-5, -1] x [-2, 4] and O2 = [1, 5] x [-4, 2]. Seat ``a`` spawns uniformly in
[-9, -6]^2, seat ``b`` in [6, 9]^2, at rest, each heading toward the centre.

**Actions.** An acceleration (ax, ay) in the agent's own frame. Finite values outside the
box are clipped (a Gaussian policy samples unbounded raw actions); NaN or inf is an error. The
AEC form refuses a bad action at its own agent's turn, and that agent stays selected.
Speed is clamped to v_max = 2 m/s. Walls and obstacles reflect an agent with the damped
mirror ``v <- eta (v - 2 (v . n) n)``, eta = 0.8. Agents pass through each other.

**Observations** (own frame: seat ``a`` sees world coordinates, seat ``b`` sees them
rotated by 180 degrees, and its action is rotated back). In order: own position / 10, own
velocity / v_max, own heading, the opponent's position / 10, velocity / v_max and heading,
then the environment encoding: both obstacles (xmin, xmax, ymin, ymax) / 10 sorted by
(xmin, ymin), and the arena's corners / 10 counter-clockwise from the lowest. The heading is
the unit velocity while the speed exceeds 1e-3 m/s, else the last heading. ``duel2d.layout``
names each field's slice (``OWN_POSITION`` = [0:2], ... ``ENCODING`` = [12:28]).

**Firing and termination.** Agent i can fire when its attack angle
theta_i = arccos(h_i . (p_j - p_i) / |p_j - p_i|) is at most 30 degrees, the distance is at
most 3 m and the segment between them crosses no obstacle. If both can fire: draw; if one
can: it wins. The episode then terminates. After 300 steps with no shot it is truncated
(a draw; learners should bootstrap).

**Rewards** (each from its own view): +10 / -10 / 0 on win / loss / draw, plus every step
``0.02 r_ang + 0.03 w(d) r_ang`` with ``r_ang = (cos theta_self - cos theta_opp) / 2`` and
``w(d) = exp(-(d - 3.5)^2 / 2)``.

**Infos.** ``infos[agent]`` has the same keys, all numbers, from ``reset()`` on (TorchRL
and Tianshou stack them step after step): ``reward_terminal`` and ``reward_shaping`` (the
reward's split; 0.0 in reset's infos), ``theta_self``, ``theta_opp`` (radians),
``distance`` (m), ``line_of_sight``, ``can_fire`` (bools) and ``outcome``, an int code of
:class:`duel2d.Outcome` from the agent's own view: 0 = NONE while the episode runs (and in
reset's infos), then on the last step 1 = WIN, 2 = LOSS or 3 = DRAW (a time-out is a draw).
The readable form stays on the env: ``env.last_outcome`` is ``{"a": "win", "b": "lose"}``
(each seat's "win" / "lose" / "draw") for the most recently finished episode, kept through
``reset()`` until the next one ends, and ``None`` before the first ends; the AEC form
``env()`` has it too, through PettingZoo's wrappers.

**Arguments.** ``parallel_env(render_mode=None, config=None, **overrides)``: ``config`` is
a :class:`duel2d.DuelConfig` (``configs/duel2d.toml``); keyword overrides name its keys,
e.g. ``max_cycles=100``. ``reset(seed, options)`` takes ``options`` with any of
``positions``, ``velocities``, ``headings``, each a dict from agent to a world-frame pair;
any other key is a ValueError (except ``"options"``, the probe PettingZoo's API tests pass).
``env.np_random`` is the env's numpy Generator (the spawn draws), seeded by
``reset(seed=...)`` as in Gymnasium; wrappers that draw from it (SuperSuit's
``frame_skip_v0``) shift later unseeded spawns. ``render()`` ignores any positional
argument (RLlib passes the render mode). ``step()``, ``state()`` and ``render()`` before the
first ``reset()`` are a ValueError, and so is the space of an agent other than "a" or "b".
``render_mode="human"`` where no window can open (no display, or matplotlib's agg backend)
warns once and shows nothing.

Every constant and formula is fixed by ``docs/model.md`` §1.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import OrderEnforcingWrapper
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from duel2d.backend import Flag, Number, Sight
from duel2d.layout import ACT_DIM
from duel2d.outcome import Outcome
from duel2d.physics import DuelConfig, observation_bounds, state_bounds
from duel2d.world import SingleWorld, draw_spawns, encoding

if TYPE_CHECKING:
    from duel2d.render import Renderer  # imported where a frame is drawn: `import duel2d` stays light

AGENTS = ("a", "b")
OPTIONS = ("positions", "velocities", "headings")
# PettingZoo's api_test and parallel_api_test call reset(options={"options": 1}) to probe the signature.
PROBE_OPTIONS = ("options",)
_NONE = int(Outcome.NONE)
# An agent's info: its numbers and flags (floats, bools and ints in a duel), by name.
Info = dict[str, Number | Flag]
Observations = dict[str, npt.NDArray[np.float32]]


def parallel_env(render_mode: str | None = None, config: DuelConfig | None = None, **overrides: Any) -> DuelEnv:
    return DuelEnv(render_mode=render_mode, config=config, **overrides)


def raw_env(render_mode: str | None = None, config: DuelConfig | None = None, **overrides: Any) -> DuelAECEnv:
    """The AEC form, converted from the parallel env by PettingZoo's own wrapper (``env()`` adds the
    order enforcing)."""
    return DuelAECEnv(parallel_env(render_mode=render_mode, config=config, **overrides))


def env(render_mode: str | None = None, config: DuelConfig | None = None, **overrides: Any) -> OrderEnforcingWrapper:
    return OrderEnforcingWrapper(raw_env(render_mode=render_mode, config=config, **overrides))


class DuelEnv(ParallelEnv):  # type: ignore[misc]  # pettingzoo ships no type information
    """The PettingZoo front-end of one arena: ``world`` is its :class:`duel2d.world.SingleWorld`, whose
    ``positions``, ``velocities`` and ``headings`` are world-frame ``[[x, y], [x, y]]`` (seat a, then b)."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "name": "duel_v0", "is_parallelizable": True,
                                "render_fps": 10}
    possible_agents = list(AGENTS)
    world: SingleWorld  # teams_v0's TeamEnv holds a TeamWorld

    def __init__(self, render_mode: str | None = None, config: DuelConfig | None = None, **overrides: Any):
        self._configure(render_mode, config, overrides)
        config = self.config
        low, high = observation_bounds(config)
        self.observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in AGENTS}
        self.action_spaces = {a: spaces.Box(-config.a_max, config.a_max, (ACT_DIM,), np.float32) for a in AGENTS}
        self.state_space = spaces.Box(*state_bounds(config), dtype=np.float32)
        self.world = SingleWorld(config)
        self._encoding = encoding(config, 1.0)

    def _configure(self, render_mode: str | None, config: DuelConfig | None, overrides: dict[str, Any]) -> None:
        """What every front-end of the arena starts from: the checked render mode, the config with its
        overrides, and no episode yet."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        config = config if config is not None else DuelConfig()
        if overrides:
            config = config.replace(**overrides)
        self.config = config
        self.render_mode = render_mode
        self._renderer: Renderer | None = None
        self._np_random: np.random.Generator | None = None
        self._has_reset = False  # agents is empty both before the first reset and after an episode ends
        self.agents: list[str] = []
        self.last_outcome: dict[str, str] | None = None

    @property
    def np_random(self) -> np.random.Generator:
        """The env's random generator (it draws the spawns), as in Gymnasium and PettingZoo:
        ``reset(seed=...)`` seeds it; used before any seeded reset, it starts unseeded."""
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._np_random = value

    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise _unknown_agent(agent, self.possible_agents) from None

    def action_space(self, agent: str) -> spaces.Box:
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise _unknown_agent(agent, self.possible_agents) from None

    # --- episode ---------------------------------------------------------------------

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Observations, dict[str, Info]]:
        # Options are checked first: a refused reset draws nothing and changes nothing.
        placed = self._parse_options({} if options is None else options)
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        spawns = draw_spawns(self._np_random, self.config, self.world.team_size)
        positions = [placed["positions"].get(i, p) for i, p in enumerate(spawns)]
        velocities = [placed["velocities"].get(i, [0.0, 0.0]) for i in range(len(spawns))]
        self.world.start(0, positions, velocities, [placed["headings"].get(i) for i in range(len(spawns))])
        self.agents = list(self.possible_agents)
        self._has_reset = True
        infos = self._reset_infos()
        if self.render_mode == "human":
            self.render()
        return self._observations(), infos

    def _reset_infos(self) -> dict[str, Info]:
        return self._infos(self.world.sight(), 0.0, 0.0, _NONE, _NONE)

    def _option_pairs(self, options: dict[str, Any], key: str) -> Iterator[tuple[int, list[float]]]:
        table = options.get(key, {})
        if not isinstance(table, dict):
            raise ValueError(f"options[{key!r}] must be a dict from agent to an (x, y) pair, got {table!r}")
        for agent, pair in table.items():
            if agent not in self.possible_agents:
                raise ValueError(f"options[{key!r}] names unknown agent {agent!r}; agents are {self.possible_agents}")
            try:
                values = np.asarray(pair, dtype=np.float64)
            except (TypeError, ValueError):
                values = np.full(0, np.nan)
            if values.shape != (2,) or not np.all(np.isfinite(values)):
                raise ValueError(f"options[{key!r}][{agent!r}] must be two finite numbers, got {pair!r}")
            yield self.possible_agents.index(agent), values.tolist()

    def _parse_options(self, options: dict[str, Any]) -> dict[str, dict[int, list[float]]]:
        """``options`` checked, as {option: {agent index: world-frame pair}}; headings normalised.

        An unknown key is an error: a typo ("position") would otherwise do nothing."""
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict with any of the keys {', '.join(OPTIONS)}, got {options!r}")
        for key in options:
            if key not in OPTIONS and key not in PROBE_OPTIONS:
                raise ValueError(f"unknown reset option {key!r}; the known options are {', '.join(OPTIONS)}")
        placed: dict[str, dict[int, list[float]]] = {key: {} for key in OPTIONS}
        names = self.possible_agents
        for i, (x, y) in self._option_pairs(options, "positions"):
            if not self.config.disc_fits(x, y):
                raise ValueError(f"options['positions'][{names[i]!r}] = ({x}, {y}) puts agent {names[i]!r} "
                                 f"(radius {self.config.agent_radius}) inside an obstacle or outside the arena")
            placed["positions"][i] = [x, y]
        for i, (vx, vy) in self._option_pairs(options, "velocities"):
            if math.hypot(vx, vy) > self.config.v_max:
                raise ValueError(f"options['velocities'][{names[i]!r}] = ({vx}, {vy}) exceeds "
                                 f"v_max = {self.config.v_max}")
            placed["velocities"][i] = [vx, vy]
        for i, (hx, hy) in self._option_pairs(options, "headings"):
            norm = math.hypot(hx, hy)
            if norm == 0.0:
                raise ValueError(f"options['headings'][{names[i]!r}] must be a non-zero vector")
            placed["headings"][i] = [hx / norm, hy / norm]
        return placed

    def _check_step_call(self, actions: Any) -> None:
        """Refuse a step with no live agents or with actions that are not a mapping of agent to action."""
        if not self.agents:
            raise ValueError("step() called with no live agents: the episode has ended (or never began); "
                             "call reset() first")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")

    def step(self, actions: dict[str, Any]) -> tuple[Observations, dict[str, float], dict[str, bool], dict[str, bool],
                                                    dict[str, Info]]:
        self._check_step_call(actions)
        if len(actions) != 2 or "a" not in actions or "b" not in actions:
            _check_action_keys(actions)
        # Both actions are checked before anything moves: a refused step leaves the state as it was.
        step = self.world.step((_action_pair("a", actions["a"]), _action_pair("b", actions["b"])))
        terminated, truncated = step.terminated, step.truncated
        if terminated or truncated:
            outcome = Outcome.of_result(step.result)
            outcome_a, outcome_b = int(outcome), int(outcome.opposite)
            self.last_outcome = {"a": outcome.label, "b": outcome.opposite.label}
            self.agents = []
        else:
            outcome_a = outcome_b = _NONE
        infos = self._infos(step.sight, step.terminal, step.shaping, outcome_a, outcome_b)
        if self.render_mode == "human":
            self.render()
        reward = step.reward
        return (self._observations(), {"a": reward, "b": -reward}, {"a": terminated, "b": terminated},
                {"a": truncated, "b": truncated}, infos)

    # --- what the agents see -----------------------------------------------------------

    @staticmethod
    def _infos(sight: Sight, terminal: Number, shaping: Number, outcome_a: int, outcome_b: int) -> dict[str, Info]:
        """Each seat's info: its view of :meth:`SingleWorld.sight` (angles, distance, line of sight, who can
        fire), its reward split (docs/model.md §1.4) and its Outcome code. The same keys on every step,
        reset's infos included, each holding a number."""
        cos_a, cos_b, distance, clear, can_a, can_b = sight
        theta_a, theta_b = math.acos(cos_a), math.acos(cos_b)
        return {"a": {"theta_self": theta_a, "theta_opp": theta_b, "distance": distance, "line_of_sight": clear,
                      "can_fire": can_a, "reward_terminal": terminal, "reward_shaping": shaping,
                      "outcome": outcome_a},
                "b": {"theta_self": theta_b, "theta_opp": theta_a, "distance": distance, "line_of_sight": clear,
                      "can_fire": can_b, "reward_terminal": -terminal, "reward_shaping": -shaping,
                      "outcome": outcome_b}}

    def _observations(self) -> Observations:
        obs = self.world.observations()
        return {"a": obs[0], "b": obs[1]}

    def state(self) -> np.ndarray:
        """World-frame state: positions / 10, velocities / v_max and headings of a then b, then e
        (``duel2d.layout``'s ``STATE_POSITIONS``, ``STATE_VELOCITIES``, ``STATE_HEADINGS``, ``STATE_ENCODING``)."""
        self._require_reset("state()")
        (pa, pb), (va, vb), (ha, hb) = self.world.positions, self.world.velocities, self.world.headings
        w = 1.0 / self.config.v_max
        return np.array([pa[0] * 0.1, pa[1] * 0.1, pb[0] * 0.1, pb[1] * 0.1, va[0] * w, va[1] * w,
                         vb[0] * w, vb[1] * w, *ha, *hb, *self._encoding], dtype=np.float32)

    # --- rendering ---------------------------------------------------------------------

    def render(self, *_ignored: Any) -> npt.NDArray[np.uint8] | None:
        """A frame in ``render_mode``; positional arguments are ignored (RLlib's wrapper passes the mode)."""
        self._require_reset("render()")
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from duel2d.render import Renderer
            self._renderer = Renderer(self.config, human=self.render_mode == "human",
                                      fps=self.metadata["render_fps"])
        _, _, _, clear, can_a, can_b = self.world.sight()
        pa, pb = self.world.positions
        return self._renderer.draw(self.world.positions, self.world.headings, can_fire=(can_a, can_b),
                                   step=self.world.steps, lines=[(pa, pb, self._renderer.sight_colours[clear])])

    def _require_reset(self, call: str) -> None:
        # Before the first reset the world holds placeholders, no episode's state.
        if not self._has_reset:
            raise ValueError(f"{call} called before reset(): there is no episode yet; call reset() first")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


class DuelAECEnv(parallel_to_aec_wrapper):  # type: ignore[misc]  # pettingzoo ships no type information
    """PettingZoo's parallel-to-AEC wrapper around :class:`DuelEnv` that checks each action at its own turn.

    PettingZoo's wrapper only stores seat a's action and hands both to the parallel step at seat b's
    turn: a bad action of a's would be refused at b's turn, and at every later one (it stays stored),
    until a reset. Checked here, it is refused at a's turn with nothing stored, and a stays selected."""

    env: DuelEnv

    @property
    def last_outcome(self) -> dict[str, str] | None:
        """:attr:`DuelEnv.last_outcome`; PettingZoo's wrappers (``env()``'s order enforcing) forward it,
        as they forward any public attribute of the env they wrap."""
        return self.env.last_outcome

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        # A finished agent's step must pass None (PettingZoo's dead step); the wrapper checks that.
        if not (self.terminations[agent] or self.truncations[agent]):
            _action_pair(agent, action)
        super().step(action)


def _unknown_agent(agent: Any, agents: list[str]) -> ValueError:
    return ValueError(f"unknown agent {agent!r}; agents are {agents}")


def _check_action_keys(actions: Mapping[str, Any]) -> None:
    for agent in actions:
        if agent not in AGENTS:
            raise ValueError(f"action for unknown agent {agent!r}; agents are {list(AGENTS)}")
    for agent in AGENTS:
        if agent not in actions:
            raise ValueError(f"missing action for live agent {agent!r}")


def _action_pair(agent: str, action: Any) -> tuple[float, float]:
    """The action as two finite floats, or a ValueError that names the agent."""
    if type(action) is np.ndarray and action.shape == (2,):
        ux, uy = action.tolist()
    else:
        try:
            values = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action for agent {agent!r} must be two numbers, got {action!r}") from None
        if values.shape != (2,):
            raise ValueError(f"action for agent {agent!r} must have shape (2,), got shape {values.shape}")
        ux, uy = values.tolist()
    if not (math.isfinite(ux) and math.isfinite(uy)):
        raise ValueError(f"action for agent {agent!r} is not finite: {action!r}")
    return float(ux), float(uy)
