"""teams_v0: n against n in the duel2d arena, with line of sight, attack angles, obstacles and eliminations.

| Import             | ``from duel2d import teams_v0``                                              |
|--------------------|------------------------------------------------------------------------------|
| Actions            | Continuous                                                                   |
| Parallel API       | Yes (``teams_v0.parallel_env()``; ``teams_v0.env()`` is the AEC form)        |
| Agents             | ``agents = ["a_0", ..., "a_{n-1}", "b_0", ..., "b_{n-1}"]``                  |
| Agents count       | 2 n, n = ``team_size`` from 1 to 4 (default 2); eliminated agents leave      |
| Action shape       | (2,) (``duel2d.ACT_DIM``)                                                    |
| Action values      | Box(-a_max, a_max, (2,), float32), a_max = 2 m/s^2                          |
| Observation shape  | (14 n + 15,): 29, 43, 57, 71 (``duel2d.TeamLayout(n)``'s ``obs_dim``)       |
| Observation values | Box(-1, 1) with the default arena, alive flags in [0, 1]                     |
| State shape        | (14 n + 16,) (``TeamLayout(n).state_dim``)                                   |

Team a (``a_0`` ..) and team b (``b_0`` ..) are point masses of duel_v0's arena: the square
[-10, 10]^2 m with the obstacles O1 = [-5, -1] x [-2, 4] and O2 = [1, 5] x [-4, 2]. Each team a
agent spawns uniformly in [-9, -6]^2, each team b agent in [6, 9]^2, at rest, heading toward the
centre. Motion, reflections and headings are duel_v0's; agents pass through each other.

**Actions and frames.** An acceleration (ax, ay) in the agent's own frame: team a sees world
coordinates, team b the world rotated by 180 degrees (as duel_v0's seat b). Finite values outside
the box are clipped; NaN or inf is an error. Actions of agents that are no longer in play are
ignored (TorchRL passes them).

**Firing.** After the motion, an agent can fire at a living opponent whose attack angle
theta = arccos(h . (p_j - p_i) / |p_j - p_i|) is at most 30 degrees, at most 3 m away, with no
obstacle on the segment between them (agents, teammates included, never block it). It fires at the
nearest such opponent (ties to the lower index). Every shot of a step hits, all at once: two agents
can eliminate each other. A hit agent is eliminated: terminated, it leaves ``agents`` and the pymunk
space. A team wins when every opponent is eliminated; both teams eliminated at once is a draw, and
so is the time limit, 300 steps (``max_cycles``: the agents in play are truncated).

**Rewards** (per agent). Every step in play, duel_v0's shaping toward its nearest living opponent,
``0.02 r_ang + 0.03 w(d) r_ang``. On the step that ends the episode by elimination, the team's
+10 / -10 / 0 (win / loss / draw) to every agent in play, the agents hit on it included; an agent hit
earlier gets -10 on its last step (being eliminated is never better than playing on). No reward for
a hit scored.

**Observations** (own frame). Own position / 10, velocity / v_max and heading; then an entry per
teammate, in index order, and per opponent, living ones nearest first and eliminated ones after
them: (position / 10, velocity / v_max, heading, alive), all 0 once the agent is out; then duel_v0's
environment encoding. ``duel2d.TeamLayout(n)`` names each slice. With n = 1 this is duel_v0's
observation with the opponent's alive flag inserted at index 12, and the game is duel_v0's: the same
seeds and actions give the same spawns, motion, rewards and outcomes (to rounding). ``state()`` is
every agent's entry in the world frame, in index order, then the encoding.

**Infos.** ``infos[agent]`` has the same keys, all numbers, from ``reset()`` on: ``theta_self``,
``theta_opp`` and ``distance`` toward the nearest living opponent, ``can_fire`` (it fires at this
step), ``target`` (the index within the other team of the opponent it fires at, -1 if none),
``eliminated`` (hit at this step), ``reward_terminal``, ``reward_shaping`` and ``outcome``, the
:class:`duel2d.Outcome` code of its team's result: 0 = NONE while the episode runs (and on a hit that
does not end it), then 1 = WIN, 2 = LOSS or 3 = DRAW on the last step. ``env.last_outcome`` maps
every possible agent to its team's "win" / "lose" / "draw" of the last finished episode.

**Arguments.** ``parallel_env(team_size=2, render_mode=None, config=None, **overrides)``, as
duel_v0's (``config`` a :class:`duel2d.DuelConfig`, overrides naming its keys); ``reset(seed,
options)`` takes duel_v0's options, keyed by these agents' names. ``render()`` draws team a in blues,
team b in reds, each shot as a green line; ``render_mode="human"`` opens a window where one can.

Every constant and formula is fixed by ``docs/model.md`` §1 and §5; the dynamics are
:class:`duel2d.teams_world.TeamWorld`'s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from pettingzoo.utils import OrderEnforcingWrapper

from duel2d.duel_v0 import DuelAECEnv, DuelEnv, Info, Observations, _action_pair
from duel2d.layout import ACT_DIM
from duel2d.outcome import Outcome
from duel2d.physics import DuelConfig
from duel2d.teams_layout import TeamLayout
from duel2d.teams_world import TeamView, TeamWorld

_NONE = int(Outcome.NONE)


def parallel_env(team_size: int = 2, render_mode: str | None = None, config: DuelConfig | None = None,
                 **overrides: Any) -> TeamEnv:
    return TeamEnv(team_size=team_size, render_mode=render_mode, config=config, **overrides)


def raw_env(team_size: int = 2, render_mode: str | None = None, config: DuelConfig | None = None,
            **overrides: Any) -> DuelAECEnv:
    """The AEC form, converted from the parallel env by PettingZoo's own wrapper (``env()`` adds the
    order enforcing); each action is checked at its own agent's turn, as in duel_v0."""
    return DuelAECEnv(parallel_env(team_size=team_size, render_mode=render_mode, config=config, **overrides))


def env(team_size: int = 2, render_mode: str | None = None, config: DuelConfig | None = None,
        **overrides: Any) -> OrderEnforcingWrapper:
    return OrderEnforcingWrapper(raw_env(team_size=team_size, render_mode=render_mode, config=config, **overrides))


class TeamEnv(DuelEnv):
    """The PettingZoo front-end of one team arena: ``world`` is its :class:`duel2d.teams_world.TeamWorld`
    (arena 0). Seeding, reset options, spaces and the refusals are duel_v0's :class:`DuelEnv`'s."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "name": "teams_v0", "is_parallelizable": True,
                                "render_fps": 10}
    world: TeamWorld  # type: ignore[assignment]  # not a SingleWorld: TeamEnv overrides what reads the world's state

    def __init__(self, team_size: int = 2, render_mode: str | None = None, config: DuelConfig | None = None,
                 **overrides: Any):
        self.layout = TeamLayout(team_size)
        self._configure(render_mode, config, overrides)
        config = self.config
        self.team_size = n = team_size
        self.possible_agents = [f"a_{k}" for k in range(n)] + [f"b_{k}" for k in range(n)]
        low, high = self.layout.observation_bounds(config)
        # One space object per agent, the same on every call (PettingZoo's tests check it by identity).
        self.observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-config.a_max, config.a_max, (ACT_DIM,), np.float32)
                              for a in self.possible_agents}
        self.state_space = spaces.Box(*self.layout.state_bounds(config), dtype=np.float32)
        self.world = TeamWorld(config, 1, team_size)
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        self._actions = np.zeros((1, 2 * n, ACT_DIM))
        self._view: TeamView | None = None  # the last step's (or reset's), for render()

    def _reset_infos(self) -> dict[str, Info]:
        self._view = self.world.view(self.world.sight())
        zeros = np.zeros((1, 2 * self.team_size))
        return self._team_infos(self.agents, self._view, zeros, zeros, zeros.astype(bool), [_NONE] * len(self.agents))

    def step(self, actions: dict[str, Any]) -> tuple[Observations, dict[str, float], dict[str, bool], dict[str, bool],
                                                    dict[str, Info]]:
        self._check_step_call(actions)
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"action for unknown agent {agent!r}; agents are {self.possible_agents}")
        u = self._actions
        for agent in self.agents:  # all checked before anything moves: a refused step changes nothing
            if agent not in actions:
                raise ValueError(f"missing action for live agent {agent!r}")
            u[0, self._index[agent]] = _action_pair(agent, actions[agent])
        playing = self.agents
        step = self.world.step(u)
        self._view = step.view
        if step.ended[0]:
            team_a = Outcome.of_result(int(step.result[0]))
            codes = [int(team_a if k < self.team_size else team_a.opposite) for k in (self._index[a] for a in playing)]
            self.last_outcome = {agent: (team_a if k < self.team_size else team_a.opposite).label
                                 for k, agent in enumerate(self.possible_agents)}
            self.agents = []
        else:
            codes = [_NONE] * len(playing)
            self.agents = [agent for agent in playing if not step.hit[0, self._index[agent]]]
        infos = self._team_infos(playing, step.view, step.terminal, step.shaping, step.hit, codes)
        if self.render_mode == "human":
            self.render()
        return (self._observations(playing), self._per_agent(playing, step.reward),
                self._per_agent(playing, step.terminated), self._per_agent(playing, step.truncated), infos)

    # --- what the agents see -----------------------------------------------------------

    def _per_agent(self, agents: list[str], values: np.ndarray) -> dict[str, Any]:
        """Arena 0's row of a per-agent array, as Python numbers, for ``agents``."""
        row = values[0].tolist()
        return {agent: row[self._index[agent]] for agent in agents}

    def _team_infos(self, agents: list[str], view: TeamView, terminal: np.ndarray, shaping: np.ndarray, hit: np.ndarray,
               codes: list[int]) -> dict[str, Info]:
        """Each agent's info (docs/model.md §5.7): the same keys on every step, reset's included, each a number."""
        cos_self, cos_opp, distance, fires, target = (x[0].tolist() for x in view)
        terminal_row, shaping_row, hit_row = terminal[0].tolist(), shaping[0].tolist(), hit[0].tolist()
        infos = {}
        for agent, code in zip(agents, codes):
            k = self._index[agent]
            infos[agent] = {"theta_self": math.acos(cos_self[k]), "theta_opp": math.acos(cos_opp[k]),
                            "distance": distance[k], "can_fire": fires[k], "target": target[k],
                            "eliminated": hit_row[k], "reward_terminal": terminal_row[k],
                            "reward_shaping": shaping_row[k], "outcome": code}
        return infos

    def _observations(self, agents: list[str] | None = None) -> dict[str, np.ndarray]:
        obs = self.world.observations()[0]
        return {agent: obs[self._index[agent]] for agent in (self.agents if agents is None else agents)}

    def state(self) -> npt.NDArray[np.float32]:
        """World-frame state (docs/model.md §5.6): every agent's (position / 10, velocity / v_max, heading,
        alive) in index order, 0 once eliminated, then e (``TeamLayout.state_agent``, ``state_encoding``)."""
        self._require_reset("state()")
        state: npt.NDArray[np.float32] = self.world.states()[0]
        return state

    # --- rendering ---------------------------------------------------------------------

    def render(self, *_ignored: Any) -> npt.NDArray[np.uint8] | None:
        """A frame in ``render_mode``: the agents in play and those hit at the last step, team a in blues and
        team b in reds, each shot of the last step a green line; positional arguments are ignored."""
        self._require_reset("render()")
        if self.render_mode is None:
            return None
        n = self.team_size
        if self._renderer is None:
            from duel2d.render import TEAM_COLOURS, Renderer
            self._renderer = Renderer(self.config, human=self.render_mode == "human", fps=self.metadata["render_fps"],
                                      colours=TEAM_COLOURS[0][:n] + TEAM_COLOURS[1][:n])
        assert self._view is not None  # set by every reset and step
        positions = self.world.positions[0].tolist()
        fires, target = self._view.fires[0].tolist(), self._view.target[0].tolist()
        shots = [(positions[k], positions[target[k] + (n if k < n else 0)], self._renderer.sight_colours[True])
                 for k in range(2 * n) if fires[k]]
        return self._renderer.draw(positions, self.world.headings[0].tolist(), can_fire=fires,
                                   step=int(self.world.steps[0]), lines=shots, shown=self.world.shown[0])
