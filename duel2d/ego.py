"""EgoEnv: the Gymnasium single-agent view of duel_v0 against a fixed opponent."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from duel2d.duel_v0 import AGENTS, DuelEnv, Info
from duel2d.layout import ACT_DIM
from duel2d.physics import DuelConfig

Policy = Callable[[np.ndarray], Any]


def stay_still(observation: np.ndarray) -> np.ndarray:
    """The default opponent: no acceleration, ever."""
    return np.zeros(ACT_DIM, dtype=np.float32)


class EgoEnv(gymnasium.Env):
    """One seat of duel_v0 as a Gymnasium env; the other seat plays ``opponent``.

    ``opponent`` maps the opponent's own-frame observation (OBS_DIM,) to its action (ACT_DIM,);
    the default stays still. Rewards, termination and truncation are the ego seat's,
    and ``info`` is the ego seat's info dict of duel_v0.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": DuelEnv.metadata["render_fps"]}

    def __init__(self, opponent: Policy | None = None, seat: str = "a", config: DuelConfig | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if seat not in AGENTS:
            raise ValueError(f"seat must be one of {list(AGENTS)}, got {seat!r}")
        if opponent is not None and not callable(opponent):
            raise ValueError(f"opponent must be a callable from observation to action, got {opponent!r}")
        self.duel = DuelEnv(render_mode=render_mode, config=config, **overrides)
        self.render_mode = render_mode
        self.seat = seat
        self.opponent_seat = AGENTS[1 - AGENTS.index(seat)]
        self.opponent = opponent if opponent is not None else stay_still
        self.observation_space = self.duel.observation_space(seat)
        self.action_space = self.duel.action_space(seat)
        self._opponent_obs: Any = None  # the opponent's observation, from the first reset on

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[npt.NDArray[np.float32], Info]:
        super().reset(seed=seed)
        observations, infos = self.duel.reset(seed=seed, options=options)
        self._opponent_obs = observations[self.opponent_seat]
        return observations[self.seat], infos[self.seat]

    def step(self, action: npt.ArrayLike) -> tuple[npt.NDArray[np.float32], float, bool, bool, Info]:
        opponent_action = np.asarray(self.opponent(self._opponent_obs), dtype=np.float64).reshape(ACT_DIM)
        actions = {self.seat: action, self.opponent_seat: opponent_action}
        observations, rewards, terminations, truncations, infos = self.duel.step(actions)
        self._opponent_obs = observations[self.opponent_seat]
        seat = self.seat
        return observations[seat], float(rewards[seat]), terminations[seat], truncations[seat], infos[seat]

    def render(self) -> npt.NDArray[np.uint8] | None:
        return self.duel.render()

    def close(self) -> None:
        self.duel.close()
