"""VBRS, value-based reward shaping (docs/model.md §2.4), dynamic and fixed beta.

Iteration k, on the rollout just collected:

1. Main critic V_m is fitted to the preset reward r with the masked TD target
   y_t = r_t + gamma (1 - d_t) V_m(s_{t+1}) (agents/critic.py).
2. L_k = V_m's batch TD loss mean((y_t - V_m(s_t))^2) *after* that update.
3. The coefficient (dynamic VBRS):
       Lbar_k  = (1 - rho) Lbar_{k-1} + rho L_k,  Lbar_0 = L_1 (so Lbar_1 = L_1),
       c_k     = exp(-Lbar_k / L_0),
       beta*_k = beta_max c_k,
       beta_k  = beta_{k-1} + clip(tau (beta*_k - beta_{k-1}), -dbeta, dbeta),  beta_0 = 0,
   with rho = 0.05, L_0 = 1, beta_max = 0.01, tau = 0.1, dbeta = 0.0005.
   ``vbrs-fixed`` applies beta_k = beta_max from the first iteration on (the schedule's
   EMA and confidence are still computed and logged).
4. The shaped reward r~_t = r_t + beta_k (1 - d_t) V_m(s_{t+1}), V_m after its update,
   detached and held constant over the iteration (0 when s_{t+1} is terminal).
5. Auxiliary critic V_x: advantages by GAE over delta~_t = r~_t + gamma (1 - d_t)
   V_x(s_{t+1}) - V_x(s_t) with V_x as it stands before its update (as PPO's critic),
   truncated at each trajectory's end; then V_x is fitted to r~ with the same masked
   target; then the actor update (PPO or A2C) on those advantages (agents/learner.py).

With beta = 0 this is exactly PPO plus an unused main critic: VBRS is critic-side only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from agents.config import TrainConfig
from agents.critic import td_loss, td_update, values
from agents.gae import explained_variance, gae
from agents.learner import Learner, Stats
from agents.optim import StackedAdam
from agents.rollout import Rollout
from agents.runaxis import RunAxis, RunState
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig, param


@dataclass(frozen=True)
class VBRSConfig(TomlConfig):
    """The ``[vbrs]`` table of configs/ego.toml (also read by ``vbrs-fixed``)."""

    beta_max: float = param(0.01, "largest shaping coefficient (the fixed one of vbrs-fixed)", low=0.0)
    rho: float = param(0.05, "EMA rate of the main critic's TD loss", low=0.0, high=1.0, low_open=True)
    l0: float = param(1.0, "loss scale L_0 of the confidence exp(-Lbar / L_0)", low=0.0, low_open=True)
    tau: float = param(0.1, "rate of beta toward its target", low=0.0, high=1.0)
    dbeta: float = param(0.0005, "largest change of beta per iteration", low=0.0)
    beta0: float = param(0.0, "beta before the first iteration", low=0.0)


@dataclass
class BetaSchedule(RunState):
    """Each run's beta schedule after its iteration ``k`` (k = 0: before any); every field (R,), float64
    but for ``k``."""

    k: torch.Tensor
    lbar: torch.Tensor        # Lbar_k
    confidence: torch.Tensor  # c_k
    target: torch.Tensor      # beta*_k
    beta: torch.Tensor        # beta_k

    @classmethod
    def start(cls, runs: int, beta0: float) -> BetaSchedule:
        def nan() -> torch.Tensor:
            return torch.full((runs,), math.nan, dtype=torch.float64)
        return cls(torch.zeros(runs, dtype=torch.int64), nan(), nan(), nan(),
                   torch.full((runs,), beta0, dtype=torch.float64))


def beta_step(state: BetaSchedule, loss: torch.Tensor, cfg: VBRSConfig, fixed: bool = False) -> BetaSchedule:
    """One step of step 3 above with L_k = ``loss`` (R,); ``fixed`` holds beta at beta_max."""
    loss = loss.double()
    lbar = torch.where(state.k == 0, loss, (1.0 - cfg.rho) * state.lbar + cfg.rho * loss)
    # math.exp run by run: torch's vectorised exp and its scalar tail round differently, so a
    # run's confidence would depend on the size of its cohort.
    confidence = torch.tensor([math.exp(-x / cfg.l0) for x in lbar.tolist()], dtype=torch.float64)
    target = cfg.beta_max * confidence
    if fixed:
        beta = torch.full_like(state.beta, cfg.beta_max)
    else:
        beta = state.beta + (cfg.tau * (target - state.beta)).clamp(-cfg.dbeta, cfg.dbeta)
    return BetaSchedule(state.k + 1, lbar, confidence, target, beta)


def shaped_reward(rewards: torch.Tensor, main_next_values: torch.Tensor, terminated: torch.Tensor,
                  beta: float | torch.Tensor) -> torch.Tensor:
    """r~_t = r_t + beta (1 - d_t) V_m(s_{t+1}) (a cohort's beta: one per run, broadcast over [R, T, N])."""
    return rewards + beta * (1.0 - terminated) * main_next_values


class VBRS(Learner[VBRSConfig]):
    """``self.critic`` is the auxiliary critic V_x (it feeds the actor); ``self.main`` is V_m."""

    fixed = False  # VBRSFixed holds beta at beta_max
    losses = (*Learner.losses, "main_critic_loss")

    def __init__(self, hp: TrainConfig, cfg: VBRSConfig, axis: RunAxis, duel_config: DuelConfig):
        super().__init__(hp, cfg, axis, duel_config)
        self.main = self.new_critic()  # drawn after the actor and V_x, as a single run draws them
        self.main_opt = StackedAdam(self.main, hp.critic_lr, hp.max_grad_norm, axis)
        self.schedule = BetaSchedule.start(len(axis), cfg.beta0)

    @property
    def beta(self) -> torch.Tensor:
        """beta_k of each run, (R,)."""
        return self.schedule.beta

    def update(self, batch: Rollout) -> Stats:
        hp, cfg = self.hp, self.cfg
        # 1. Main critic V_m fitted to the preset reward r (masked TD target).
        v_m, v_m_next = values(self.main, batch)
        main_ev = explained_variance(v_m, v_m + gae(batch.rewards, v_m, v_m_next, batch.terminated, batch.dones,
                                                    hp.gamma, hp.gae_lambda))
        main_loss = td_update(self.main, self.main_opt, batch, batch.rewards, hp)
        # 2. L_k, V_m's TD loss after its update; 3. each training run's beta schedule steps.
        v_m, v_m_next = values(self.main, batch)
        loss_k = td_loss(v_m, v_m_next, batch.rewards, batch.terminated, hp.gamma)
        self.schedule = self.axis.where_active(beta_step(self.schedule, loss_k, cfg, self.fixed), self.schedule)
        # 4. Shaped reward r~ with the updated V_m, detached, 0 at terminal s'.
        shaped = shaped_reward(batch.rewards, v_m_next, batch.terminated, self.beta.float().view(-1, 1, 1))
        # 5. V_x fitted to r~ feeds GAE over delta~, then the actor update.
        stats = self.policy_step(batch, shaped)
        schedule = self.schedule
        stats.update(main_critic_loss=main_loss, main_td_loss=loss_k, main_td_loss_ema=schedule.lbar.float(),
                     main_ev=main_ev, confidence=schedule.confidence.float(), beta_target=schedule.target.float(),
                     shaping_mean=(shaped - batch.rewards).flatten(1).mean(dim=1))
        return stats


class VBRSFixed(VBRS):
    """The ablation "VBRS fixed": beta_k = beta_max throughout."""

    fixed = True
