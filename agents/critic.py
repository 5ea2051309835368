"""Critic training on the masked TD target of docs/model.md §2.4, shared by every method.

Every critic (PPO's, PBRS's, RND's, BSRS's, and both of VBRS's) minimises the mean
squared TD error (y_t - V(s_t))^2 with y_t = r_t + gamma (1 - d_t) V(s_{t+1}): the
bootstrap V(s_{t+1}) is computed by the critic itself, detached (semi-gradient TD),
afresh for each minibatch, over ``epochs`` passes of ``minibatch`` steps. So the
methods differ only in the reward that a critic is fitted to (docs/model.md §2 preamble).
A critic is a cohort's stack of critics (agents/stacked.py): every tensor has a leading
run axis, and each run's loss, gradient clip and minibatches (drawn by its optimiser's run
axis, agents/runaxis.py) are its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from agents.config import TrainConfig
from agents.gae import td_target
from agents.optim import StackedAdam
from agents.rollout import Rollout
from agents.runaxis import gather
from agents.stacked import StackedCritic


@torch.no_grad()
def values(critic: StackedCritic, batch: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
    """V(s_t) and V(s_{t+1}) over the rollout, each [R, T, N], detached."""
    return batch.unflat(critic(batch.flat(batch.obs))), batch.unflat(critic(batch.flat(batch.next_obs)))


def td_update(critic: StackedCritic, optimizer: StackedAdam, batch: Rollout, reward: torch.Tensor,
              hp: TrainConfig) -> torch.Tensor:
    """Fit each run's critic to the masked TD target of ``reward`` [R, T, N]; the mean minibatch loss (R,)."""
    flat = batch.flat
    obs, rewards, next_obs, terminated = flat(batch.obs), flat(reward), flat(batch.next_obs), flat(batch.terminated)
    losses = []
    for idx in optimizer.axis.minibatches(batch.num_steps, hp.minibatch, hp.epochs):
        with torch.no_grad():
            target = td_target(gather(rewards, idx), critic(gather(next_obs, idx)), gather(terminated, idx), hp.gamma)
        loss = (critic(gather(obs, idx)) - target).square().mean(dim=1)
        optimizer.step(loss)
        losses.append(loss.detach())
    return mean_over_minibatches(losses)


def mean_over_minibatches(losses: Sequence[torch.Tensor]) -> torch.Tensor:
    """The mean of per-minibatch losses, each (R,), added one after another: a reduction over a
    stacked (n, R) tensor adds in an order that depends on R, and a run's log must not depend on its cohort."""
    total = losses[0].clone()
    for loss in losses[1:]:
        total += loss
    return total / len(losses)


@torch.no_grad()
def td_loss(v: torch.Tensor, v_next: torch.Tensor, rewards: torch.Tensor, terminated: torch.Tensor,
            gamma: float) -> torch.Tensor:
    """Per run, the batch TD loss mean((y_t - V(s_t))^2) from given values [R, T, N] (L_k of docs/model.md §2.4)."""
    return (td_target(rewards, v_next, terminated, gamma) - v).square().flatten(1).mean(dim=1)
