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
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from agents.config import TrainConfig
from agents.critic import td_loss, td_update, values
from agents.gae import explained_variance, gae
from agents.learner import Learner, Stats
from agents.networks import Critic
from agents.rollout import Rollout
from agents.stacked import adam
from duel2d import OBS_DIM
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


@dataclass(frozen=True)
class BetaSchedule:
    """State of the beta schedule after iteration ``k`` (k = 0: before any)."""

    k: int = 0
    lbar: float = math.nan        # Lbar_k
    confidence: float = math.nan  # c_k
    target: float = math.nan      # beta*_k
    beta: float = 0.0             # beta_k


def beta_step(state: BetaSchedule, loss: float, cfg: VBRSConfig, fixed: bool = False) -> BetaSchedule:
    """One step of step 3 above with L_k = ``loss``; ``fixed`` holds beta at beta_max."""
    lbar = loss if state.k == 0 else (1.0 - cfg.rho) * state.lbar + cfg.rho * loss
    confidence = math.exp(-lbar / cfg.l0)
    target = cfg.beta_max * confidence
    if fixed:
        beta = cfg.beta_max
    else:
        beta = state.beta + min(max(cfg.tau * (target - state.beta), -cfg.dbeta), cfg.dbeta)
    return BetaSchedule(state.k + 1, lbar, confidence, target, beta)


def shaped_reward(rewards: torch.Tensor, main_next_values: torch.Tensor, terminated: torch.Tensor,
                  beta: float | torch.Tensor) -> torch.Tensor:
    """r~_t = r_t + beta (1 - d_t) V_m(s_{t+1}) (a cohort's beta: one per run, broadcast over [R, T, N])."""
    return rewards + beta * (1.0 - terminated) * main_next_values


class VBRS(Learner):
    """``self.critic`` is the auxiliary critic V_x (it feeds the actor); ``self.main`` is V_m."""

    fixed = False  # VBRSFixed holds beta at beta_max

    def __init__(self, hp: TrainConfig, cfg: VBRSConfig, seeds, generators, duel_config: DuelConfig):
        super().__init__(hp, cfg, seeds, generators, duel_config)
        self.main_opt = adam(self.main, hp.critic_lr)
        self.schedules = [BetaSchedule(beta=cfg.beta0) for _ in seeds]

    def networks(self) -> dict[str, nn.Module]:
        return {**super().networks(), "main": Critic(OBS_DIM, self.hp.hidden_units, self.hp.hidden_layers)}

    @property
    def beta(self) -> torch.Tensor:
        """beta_k of each run, (R,)."""
        return torch.tensor([schedule.beta for schedule in self.schedules], dtype=torch.float64)

    def update(self, batch: Rollout) -> Stats:
        hp, flat = self.hp, batch.flat
        # 1. Main critic V_m on the preset reward r (masked TD target).
        v_m, v_m_next = values(self.main, batch)
        main_ev = explained_variance(v_m, v_m + gae(batch.rewards, v_m, v_m_next, batch.terminated, batch.dones,
                                                    hp.gamma, hp.gae_lambda))
        main_loss = td_update(self.main, self.main_opt, flat(batch.obs), flat(batch.rewards),
                              flat(batch.next_obs), flat(batch.terminated), hp, self.generators, self.active)
        # 2. L_k after the update; 3. each run's beta schedule.
        v_m, v_m_next = values(self.main, batch)
        loss_k = td_loss(v_m, v_m_next, batch.rewards, batch.terminated, hp.gamma)
        self.schedules = [beta_step(schedule, float(loss), self.cfg, self.fixed) if active else schedule
                          for schedule, loss, active in zip(self.schedules, loss_k, self.active)]
        # 4. Shaped reward with the updated V_m, detached, 0 at terminal s'.
        beta = self.beta.float().view(-1, 1, 1)
        shaped = shaped_reward(batch.rewards, v_m_next, batch.terminated, beta)
        # 5. V_x on r~ feeds GAE over delta~, then the actor update.
        stats = self.policy_step(batch, shaped)
        column = lambda name: torch.tensor([getattr(s, name) for s in self.schedules])  # noqa: E731
        stats.update(main_critic_loss=main_loss, main_td_loss=loss_k, main_td_loss_ema=column("lbar"),
                     main_ev=main_ev, confidence=column("confidence"), beta_target=column("target"),
                     shaping_mean=(shaped - batch.rewards).flatten(1).mean(dim=1))
        return stats

    def components(self) -> dict[str, Any]:
        return {**super().components(), "main": self.main, "main_opt": self.main_opt}

    def extra_run_state(self, r: int) -> dict[str, Any]:
        return {"schedule": asdict(self.schedules[r])}

    def load_extra_run_state(self, r: int, state: dict[str, Any]) -> None:
        self.schedules[r] = BetaSchedule(**state["schedule"])


class VBRSFixed(VBRS):
    """The ablation "VBRS fixed": beta_k = beta_max throughout."""

    fixed = True
