"""PBRS + PPO (docs/model.md §2.2): potential-based shaping with a hand-made potential.

    r'_t = r_t + gamma (1 - d_t) Phi(s_{t+1}) - Phi(s_t),
    Phi(s) = -(w_theta theta_self / pi + w_d d / D),

with Phi(s_T) = 0 at a terminal state (d_t = 1; a truncated step keeps Phi of its final
observation), theta_self the ego's attack angle, d the distance to the opponent and D
the arena's diagonal (20 sqrt 2 m for [-10, 10]^2). theta_self and d are read from the
own-frame observation through the layout of duel2d.layout (docs/model.md §1.6: positions are
observed / 10). The critic is fitted to r' and feeds GAE (agents/learner.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from agents.config import TrainConfig
from agents.learner import Learner, Stats
from agents.rollout import Rollout
from agents.runaxis import RunAxis
from duel2d import OPP_POSITION, OWN_HEADING, OWN_POSITION
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig, param


@dataclass(frozen=True)
class PBRSConfig(TomlConfig):
    """The ``[pbrs]`` table of configs/ego.toml."""

    w_theta: float = param(0.5, "weight of theta_self / pi in the potential", low=0.0)
    w_d: float = param(0.5, "weight of d / D in the potential", low=0.0)


def attack_angle_and_distance(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """theta_self in [0, pi] and d from own-frame observations [..., 28] (docs/model.md §1.3, §1.6)."""
    delta = (obs[..., OPP_POSITION] - obs[..., OWN_POSITION]) * 10.0  # positions are observed / 10
    distance = delta.norm(dim=-1)
    cos = (obs[..., OWN_HEADING] * delta).sum(-1) / distance.clamp_min(1e-12)
    cos = torch.where(distance > 0, cos.clamp(-1.0, 1.0), torch.ones_like(cos))
    return torch.arccos(cos), distance


def potential(obs: torch.Tensor, cfg: PBRSConfig, diagonal: float) -> torch.Tensor:
    """Phi(s) = -(w_theta theta_self / pi + w_d d / D)."""
    theta, distance = attack_angle_and_distance(obs)
    return -(cfg.w_theta * theta / math.pi + cfg.w_d * distance / diagonal)


def pbrs_reward(rewards: torch.Tensor, obs: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor,
                gamma: float, cfg: PBRSConfig, diagonal: float) -> torch.Tensor:
    """r_t + gamma (1 - d_t) Phi(s_{t+1}) - Phi(s_t)."""
    return (rewards + gamma * (1.0 - terminated) * potential(next_obs, cfg, diagonal)
            - potential(obs, cfg, diagonal))


class PBRS(Learner[PBRSConfig]):
    def __init__(self, hp: TrainConfig, cfg: PBRSConfig, axis: RunAxis, duel_config: DuelConfig):
        super().__init__(hp, cfg, axis, duel_config)
        low, high = duel_config.arena
        self.diagonal = (high - low) * math.sqrt(2.0)

    def update(self, batch: Rollout) -> Stats:
        # Shape r with the fixed potential, then V on r', GAE, actor update.
        shaped = pbrs_reward(batch.rewards, batch.obs, batch.next_obs, batch.terminated, self.hp.gamma,
                             self.cfg, self.diagonal)
        stats = self.policy_step(batch, shaped)
        stats["shaping_mean"] = (shaped - batch.rewards).flatten(1).mean(dim=1)
        return stats
