"""The swappable actor update (docs/model.md §2.5, §2.6): PPO's clipped surrogate, or A2C.

Both take the same arguments, ``(actor, optimizer, obs, actions, logprobs, advantages,
hp, generators, active)`` on a cohort's flat [R, B, ...] tensors, and return the same
per-run statistics ((R,) tensors), so a method never knows which one it drives (VBRS is
critic-side only). Each run's minibatches, normalisation and gradient clip are its own.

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
from agents.optim import gather, minibatches
from agents.stacked import StackedActor, clipped_step

ActorUpdate = Callable[..., dict[str, torch.Tensor]]


def ppo_update(actor: StackedActor, optimizer: torch.optim.Optimizer, obs: torch.Tensor, actions: torch.Tensor,
               logprobs: torch.Tensor, advantages: torch.Tensor, hp: TrainConfig, generators,
               active: torch.Tensor) -> dict[str, torch.Tensor]:
    """PPO's clipped surrogate with entropy bonus, ``hp.epochs`` epochs."""
    return _policy_gradient(actor, optimizer, obs, actions, logprobs, advantages, hp, generators, active,
                            epochs=hp.epochs, clipped=True)


def a2c_update(actor: StackedActor, optimizer: torch.optim.Optimizer, obs: torch.Tensor, actions: torch.Tensor,
               logprobs: torch.Tensor, advantages: torch.Tensor, hp: TrainConfig, generators,
               active: torch.Tensor) -> dict[str, torch.Tensor]:
    """A2C: one epoch of the plain policy gradient with entropy bonus, no clipping."""
    return _policy_gradient(actor, optimizer, obs, actions, logprobs, advantages, hp, generators, active,
                            epochs=1, clipped=False)


ACTOR_UPDATES: dict[str, ActorUpdate] = {"ppo": ppo_update, "a2c": a2c_update}


def _policy_gradient(actor, optimizer, obs, actions, logprobs, advantages, hp, generators, active, *, epochs,
                     clipped):
    sums = torch.zeros(4, obs.shape[0])
    count = 0
    for idx in minibatches(obs.shape[1], hp.minibatch, epochs, generators):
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
        clipped_step(optimizer, actor, pg_loss - hp.ent_coef * entropy, hp.max_grad_norm, active)
        with torch.no_grad():
            approx_kl = ((ratio - 1.0) - logratio).mean(dim=1)
            clip_frac = ((ratio - 1.0).abs() > hp.clip).float().mean(dim=1)
            sums += torch.stack([pg_loss.detach(), entropy.detach(), approx_kl, clip_frac])
        count += 1
    pg_loss, entropy, approx_kl, clip_frac = sums / count
    return {"pg_loss": pg_loss, "entropy": entropy, "approx_kl": approx_kl, "clip_frac": clip_frac}
