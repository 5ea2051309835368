"""BSRS, bootstrapped reward shaping (docs/model.md §2.5): PBRS with the agent's own critic as Phi.

    r'_t = r_t + eta_b (gamma (1 - d_t) V(s_{t+1}) - V(s_t)),   eta_b = 0.5,

with V the critic as it stands *before* this iteration's update, detached and held
constant over the iteration (as VBRS's term), and V(s_T) = 0 at a terminal state
(d_t = 1; a truncated step keeps V of its final observation). As in BSRS (Adamczyk et
al., 2025) the same critic is then fitted to r' and feeds GAE: its values before the
update serve both as the potential and as GAE's baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.critic import values
from agents.learner import Learner, Stats
from agents.rollout import Rollout
from tomlconfig import TomlConfig, param


@dataclass(frozen=True)
class BSRSConfig(TomlConfig):
    """The ``[bsrs]`` table of configs/ego.toml."""

    eta_b: float = param(0.5, "weight of the bootstrapped potential difference", low=0.0)


def bsrs_reward(rewards: torch.Tensor, v: torch.Tensor, v_next: torch.Tensor, terminated: torch.Tensor,
                gamma: float, eta_b: float) -> torch.Tensor:
    """r_t + eta_b (gamma (1 - d_t) V(s_{t+1}) - V(s_t))."""
    return rewards + eta_b * (gamma * (1.0 - terminated) * v_next - v)


class BSRS(Learner[BSRSConfig]):
    def update(self, batch: Rollout) -> Stats:
        # The potential is the critic before its update, detached (also GAE's baseline).
        v, v_next = values(self.critic, batch)
        shaped = bsrs_reward(batch.rewards, v, v_next, batch.terminated, self.hp.gamma, self.cfg.eta_b)
        stats = self.policy_step(batch, shaped, critic_values=(v, v_next))
        stats["shaping_mean"] = (shaped - batch.rewards).flatten(1).mean(dim=1)
        return stats
