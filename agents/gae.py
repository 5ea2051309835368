"""Masked TD targets and GAE (docs/model.md §2.4).

With d_t = 1 when the episode terminated at step t (0 on time-limit truncation and
mid-episode), the TD error is

    delta_t = r_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t),

where s_{t+1} is the true next state (the final observation on an episode's last
step), so a truncated step bootstraps from V(final observation) and a terminated one
does not. GAE sums

    A_t = delta_t + gamma lambda (1 - e_t) A_{t+1},

with e_t = 1 when the trajectory ends at t (terminated or truncated): the sum is
truncated at each trajectory's end. At the rollout's last step A_{T-1} = delta_{T-1}
(the bootstrap V(s_T) is inside delta). Tensors are [..., step, arena]: a cohort's runs lead.
"""

from __future__ import annotations

import torch


def td_target(rewards: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor,
              gamma: float) -> torch.Tensor:
    """y_t = r_t + gamma (1 - d_t) V(s_{t+1})."""
    return rewards + gamma * (1.0 - terminated) * next_values


def gae(rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor,
        dones: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Advantages A_t (same shape as ``rewards``, [..., T, N]) by the backward recursion above."""
    deltas = td_target(rewards, next_values, terminated, gamma) - values
    carry = gamma * lam * (1.0 - dones)
    advantages = torch.empty_like(deltas)
    last = torch.zeros_like(deltas[..., 0, :])
    for t in range(deltas.shape[-2] - 1, -1, -1):
        last = deltas[..., t, :] + carry[..., t, :] * last
        advantages[..., t, :] = last
    return advantages


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per run, 1 - Var(target - predicted) / Var(target) over all its other axes; NaN where the
    target is constant. (R, ...) -> (R,)."""
    target, predicted = target.flatten(1), predicted.flatten(1)
    var = target.var(dim=1)
    ev = 1.0 - (target - predicted).var(dim=1) / var
    return torch.where(var == 0, torch.full_like(ev, float("nan")), ev)
