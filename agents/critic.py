"""Critic training on the masked TD target of docs/model.md §2.4, shared by every method.

Every critic (PPO's, PBRS's, RND's, BSRS's, and both of VBRS's) minimises the mean
squared TD error (y_t - V(s_t))^2 with y_t = r_t + gamma (1 - d_t) V(s_{t+1}): the
bootstrap V(s_{t+1}) is computed by the critic itself, detached (semi-gradient TD),
afresh for each minibatch, over ``epochs`` passes of ``minibatch`` steps. So the
methods differ only in the reward that a critic is fitted to (docs/model.md §2 preamble).
"""

from __future__ import annotations

import torch

from agents.config import TrainConfig
from agents.gae import td_target
from agents.networks import Critic
from agents.optim import clipped_step, minibatches
from agents.rollout import Rollout


@torch.no_grad()
def values(critic: Critic, batch: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
    """V(s_t) and V(s_{t+1}) over the rollout, each [T, N], detached."""
    return critic(batch.obs), critic(batch.next_obs)


def td_update(critic: Critic, optimizer: torch.optim.Optimizer, obs: torch.Tensor, rewards: torch.Tensor,
              next_obs: torch.Tensor, terminated: torch.Tensor, hp: TrainConfig,
              generator: torch.Generator) -> float:
    """Fit ``critic`` to the masked TD target on flat [B, ...] data; returns the mean minibatch loss."""
    losses = []
    for idx in minibatches(len(obs), hp.minibatch, hp.epochs, generator):
        with torch.no_grad():
            target = td_target(rewards[idx], critic(next_obs[idx]), terminated[idx], hp.gamma)
        loss = (critic(obs[idx]) - target).square().mean()
        clipped_step(optimizer, critic, loss, hp.max_grad_norm)
        losses.append(loss.detach())
    return float(torch.stack(losses).mean())


@torch.no_grad()
def td_loss(v: torch.Tensor, v_next: torch.Tensor, rewards: torch.Tensor, terminated: torch.Tensor,
            gamma: float) -> float:
    """The batch TD loss mean((y_t - V(s_t))^2) from given values (L_k of docs/model.md §2.4 after an update)."""
    return float((td_target(rewards, v_next, terminated, gamma) - v).square().mean())
