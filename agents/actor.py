"""The swappable actor update (docs/model.md §2.5, §2.6): PPO's clipped surrogate, or A2C.

Both take the same arguments, ``(actor, optimizer, batch, advantages, hp)`` (a cohort's
rollout and advantages [R, T, N]), and return the same per-run statistics ((R,) tensors), so
a method never knows which one it drives (VBRS is critic-side only). Each run's minibatches
(drawn by its optimiser's run axis, agents/runaxis.py), normalisation and gradient clip are
its own.

- PPO: ``hp.epochs`` epochs of minibatches of ``hp.minibatch`` steps; loss
  ``-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)) - c_ent mean(H)`` with the ratio
  rho = pi(a|s) / pi_old(a|s) of the stored raw action.
- A2C: one epoch over the same minibatches, no ratio and no clipping:
  ``-mean(A log pi(a|s)) - c_ent mean(H)``.

In both, advantages are normalised per run and minibatch (mean 0, std 1) and the gradient norm
is clipped to ``hp.max_grad_norm``. The approximate KL is the k3 estimator
``mean((rho - 1) - log rho)``; the clip fraction is the share of |rho - 1| > eps
(for A2C a diagnostic only).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from agents.config import TrainConfig
from agents.optim import StackedAdam
from agents.rollout import Rollout
from agents.runaxis import gather
from agents.stacked import StackedActor

ActorUpdate = Callable[[StackedActor, StackedAdam, Rollout, torch.Tensor, TrainConfig], dict[str, torch.Tensor]]


def ppo_update(actor: StackedActor, optimizer: StackedAdam, batch: Rollout, advantages: torch.Tensor,
               hp: TrainConfig) -> dict[str, torch.Tensor]:
    """PPO's clipped surrogate with entropy bonus, ``hp.epochs`` epochs."""
    return _policy_gradient(actor, optimizer, batch, advantages, hp, epochs=hp.epochs, clipped=True)


def a2c_update(actor: StackedActor, optimizer: StackedAdam, batch: Rollout, advantages: torch.Tensor,
               hp: TrainConfig) -> dict[str, torch.Tensor]:
    """A2C: one epoch of the plain policy gradient with entropy bonus, no clipping."""
    return _policy_gradient(actor, optimizer, batch, advantages, hp, epochs=1, clipped=False)


ACTOR_UPDATES: dict[str, ActorUpdate] = {"ppo": ppo_update, "a2c": a2c_update}


def _policy_gradient(actor: StackedActor, optimizer: StackedAdam, batch: Rollout, advantages: torch.Tensor,
                     hp: TrainConfig, *, epochs: int, clipped: bool) -> dict[str, torch.Tensor]:
    flat = batch.flat
    obs, actions, logprobs, advantages = flat(batch.obs), flat(batch.actions), flat(batch.logprobs), flat(advantages)
    sums = torch.zeros(4, obs.shape[0])
    count = 0
    for idx in optimizer.axis.minibatches(batch.num_steps, hp.minibatch, epochs):
        newlogp, entropy = actor.log_prob_entropy(gather(obs, idx), gather(actions, idx))
        logratio = newlogp - gather(logprobs, idx)
        ratio = logratio.exp()
        adv = gather(advantages, idx)
        adv = (adv - adv.mean(dim=1, keepdim=True)) / (adv.std(dim=1, keepdim=True) + 1e-8)
        if clipped:
            pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - hp.clip, 1.0 + hp.clip)).mean(dim=1)
        else:
            pg_loss = -(adv * newlogp).mean(dim=1)
        entropy = entropy.mean(dim=1)
        optimizer.step(pg_loss - hp.ent_coef * entropy)
        with torch.no_grad():
            approx_kl = ((ratio - 1.0) - logratio).mean(dim=1)
            clip_frac = ((ratio - 1.0).abs() > hp.clip).float().mean(dim=1)
            sums += torch.stack([pg_loss.detach(), entropy.detach(), approx_kl, clip_frac])
        count += 1
    pg_loss, entropy, approx_kl, clip_frac = sums / count
    return {"pg_loss": pg_loss, "entropy": entropy, "approx_kl": approx_kl, "clip_frac": clip_frac}
