"""The layout of teams_v0's observations and state (docs/model.md §5.5-5.6), defined once for every team size.

An entry describes one other agent in 7 numbers (``ENTRY_DIM``)::

    [0:2] ENTRY_POSITION  position / 10
    [2:4] ENTRY_VELOCITY  velocity / v_max
    [4:6] ENTRY_HEADING   unit heading
    [6]   ENTRY_ALIVE     1 while the agent is in play; an eliminated agent's entry is all 0

An own-frame observation of a team of ``n`` (``TeamLayout(n).obs_dim`` = 14 n + 15 float32 entries) is
own position / 10, velocity / v_max and heading (``OWN``, [0:6] as in :mod:`duel2d.layout`), then the
n - 1 teammates' entries in index order (``teammate(k)``), then the n opponents' entries, those in play
nearest first and the eliminated ones after them (``opponent(k)``), then the environment encoding e
(``encoding``, 16 numbers as in §1.6). The world-frame ``state()`` (``state_dim`` = 14 n + 16) is the
entry of every agent, a_0 .. a_{n-1} then b_0 .. b_{n-1} (``state_agent(k)``), then e (``state_encoding``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from duel2d.layout import ENCODING, OWN, OWN_HEADING, OWN_VELOCITY
from duel2d.physics import DuelConfig

ENTRY_POSITION, ENTRY_VELOCITY, ENTRY_HEADING, ENTRY_ALIVE = slice(0, 2), slice(2, 4), slice(4, 6), 6
ENTRY_DIM = 7
ENCODING_DIM = ENCODING.stop - ENCODING.start  # 16
MAX_TEAM_SIZE = 4


@dataclass(frozen=True)
class TeamLayout:
    """Where each field of a team of ``team_size`` lies in an observation and in the state."""

    team_size: int

    def __post_init__(self) -> None:
        if isinstance(self.team_size, bool) or not isinstance(self.team_size, int) \
                or not 1 <= self.team_size <= MAX_TEAM_SIZE:
            raise ValueError(f"team_size must be an integer from 1 to {MAX_TEAM_SIZE}, got {self.team_size!r}")

    @property
    def others(self) -> slice:
        """The 2n - 1 entries of the teammates, then of the opponents."""
        return slice(OWN.stop, OWN.stop + ENTRY_DIM * (2 * self.team_size - 1))

    def teammate(self, k: int) -> slice:
        """The entry of the k-th teammate (k = 0 .. n - 2, index order, the observer left out)."""
        start = OWN.stop + ENTRY_DIM * k
        return slice(start, start + ENTRY_DIM)

    def opponent(self, k: int) -> slice:
        """The entry of the k-th opponent (k = 0 .. n - 1: those in play nearest first, then the eliminated)."""
        return self.teammate(self.team_size - 1 + k)

    def duel_observation(self, obs: np.ndarray) -> np.ndarray:
        """The §1.6 observation that a 1v1 policy reads in ``obs`` (..., obs_dim): own state, the first opponent
        entry (the nearest in play) without its alive flag, and e; (..., OBS_DIM) (§5.5)."""
        first = self.opponent(0).start
        return np.concatenate([obs[..., OWN], obs[..., first:first + ENTRY_ALIVE], obs[..., self.encoding]], axis=-1)

    @property
    def encoding(self) -> slice:
        return slice(self.others.stop, self.others.stop + ENCODING_DIM)

    @property
    def obs_dim(self) -> int:
        stop: int = self.encoding.stop  # 14 n + 15
        return stop

    def state_agent(self, k: int) -> slice:
        """The entry of agent k (a_k for k < n, else b_{k - n}) in ``state()``."""
        return slice(ENTRY_DIM * k, ENTRY_DIM * (k + 1))

    @property
    def state_encoding(self) -> slice:
        start = ENTRY_DIM * 2 * self.team_size
        return slice(start, start + ENCODING_DIM)

    @property
    def state_dim(self) -> int:
        stop: int = self.state_encoding.stop  # 14 n + 16
        return stop

    def observation_bounds(self, config: DuelConfig) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of an observation, as §1.6's: positions and e scale with the arena, velocities and headings
        are unit, alive flags lie in [0, 1]."""
        entries = [self.teammate(k).start for k in range(2 * self.team_size - 1)]
        return self._bounds(config, self.obs_dim, [OWN_VELOCITY, OWN_HEADING], entries)

    def state_bounds(self, config: DuelConfig) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``state()``, as :meth:`observation_bounds`."""
        return self._bounds(config, self.state_dim, [], [self.state_agent(k).start for k in range(2 * self.team_size)])

    @staticmethod
    def _bounds(config: DuelConfig, dim: int, unit: list[slice], entries: list[int]) -> tuple[np.ndarray, np.ndarray]:
        high = np.full(dim, config.arena[1] / 10.0, dtype=np.float32)
        for where in unit + [slice(start + ENTRY_VELOCITY.start, start + ENTRY_HEADING.stop) for start in entries]:
            high[where] = 1.0
        low = -high
        alive = [start + ENTRY_ALIVE for start in entries]
        high[alive], low[alive] = 1.0, 0.0
        return low, high
