"""Playing seeded episodes between two batched policies, one episode per arena."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from duel2d.layout import ACT_DIM
from duel2d.physics import DuelConfig
from duel2d.vector import DuelVectorEnv

BatchPolicy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MatchResult:
    """Per episode, from seat a's view: outcome (+1 win, -1 loss, 0 draw), length, discounted return."""

    outcome: np.ndarray
    length: np.ndarray
    discounted_return: np.ndarray

    @property
    def win_rate(self) -> float:
        return float(np.mean(self.outcome == 1))

    @property
    def loss_rate(self) -> float:
        return float(np.mean(self.outcome == -1))

    @property
    def draw_rate(self) -> float:
        return float(np.mean(self.outcome == 0))


def reset_policy(policy: object, done: np.ndarray) -> None:
    """Tell a stateful policy which arenas start a new episode (plain callables have no ``reset``)."""
    reset = getattr(policy, "reset", None)
    if reset is not None:
        reset(done)


def play_episodes(policy_a: BatchPolicy, policy_b: BatchPolicy, episodes: int, seed: int | Sequence[int],
                  config: DuelConfig | None = None, gamma: float = 1.0) -> MatchResult:
    """Play ``episodes`` episodes, arena i seeded with ``seed + i`` (or ``seed[i]``), seat a against seat b.

    Each policy maps own-frame observations (m, OBS_DIM) to actions (m, ACT_DIM) for all arenas at once;
    an arena that finished keeps stepping (auto-reset) but its later episodes are not counted.
    ``discounted_return`` is seat a's ``sum_t gamma^t r_t`` under the preset reward.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    env = DuelVectorEnv(episodes, config, seed=seed)
    obs, _ = env.reset()
    start = np.ones(episodes, dtype=bool)
    reset_policy(policy_a, start)
    reset_policy(policy_b, start)
    joint = np.empty((episodes, 2, ACT_DIM), dtype=np.float32)
    outcome = np.zeros(episodes, dtype=np.int8)
    length = np.zeros(episodes, dtype=np.int64)
    returns, discount = np.zeros(episodes), np.ones(episodes)
    running = start.copy()
    while running.any():
        joint[:, 0] = policy_a(obs[:, 0])
        joint[:, 1] = policy_b(obs[:, 1])
        obs, reward, terminated, truncated, info = env.step(joint)
        returns += np.where(running, discount * reward[:, 0], 0.0)
        discount *= gamma
        done = terminated | truncated
        finished = done & running
        outcome[finished] = info["outcome"][finished, 0]
        length[finished] = info["episode_length"][finished]
        running &= ~done
        reset_policy(policy_a, done)
        reset_policy(policy_b, done)
    return MatchResult(outcome, length, returns)
