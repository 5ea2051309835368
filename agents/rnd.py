"""RND + PPO (docs/model.md §2.3): random network distillation as an exploration bonus.

A fixed random target network f and a trained predictor f_hat (each 3 x 128 ReLU, output
64) read the observation normalised by a running mean and std (clipped to +-5). For each
step, with s_{t+1} the true next state,

    e_t     = ||f(s_{t+1}) - f_hat(s_{t+1})||^2,
    r_int_t = e_t / std(R_int),   R_int,t = gamma_int R_int,t-1 + e_t  (per arena),
    r'_t    = r_t + c_int r_int_t,   c_int = 0.1,

where std(R_int) is a running std of the intrinsic returns R_int, which run across
episode ends (non-episodic, as in Burda et al., 2018). The observation statistics and
std(R_int) are updated with each rollout before its rewards are computed. The predictor
is trained on the same epochs and minibatches as a critic (mean squared error, the
critic learning rate); one critic is fitted to r' and feeds GAE (agents/learner.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from agents.config import TrainConfig
from agents.critic import mean_over_minibatches
from agents.learner import Learner, Stats
from agents.networks import mlp
from agents.optim import gather, minibatches
from agents.rollout import Rollout
from agents.stacked import adam, clipped_step
from duel2d import OBS_DIM
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig, param


@dataclass(frozen=True)
class RNDConfig(TomlConfig):
    """The ``[rnd]`` table of configs/ego.toml."""

    c_int: float = param(0.1, "weight of the intrinsic reward", low=0.0)
    hidden_layers: int = param(3, "hidden layers of the target and the predictor", low=1)
    hidden_units: int = param(128, "units per hidden layer of the target and the predictor", low=1)
    out_dim: int = param(64, "output size of the target and the predictor", low=1)
    gamma_int: float = param(0.99, "discount of the intrinsic returns that normalise r_int", low=0.0, high=1.0)
    obs_clip: float = param(5.0, "clip of the normalised observation", low=0.0, low_open=True)


class RunningMeanStd:
    """Running mean and variance over batches (Chan et al.'s parallel update), float64, one per run:
    ``mean`` and ``var`` are (R, *shape); every run sees batches of the same size, so one count."""

    def __init__(self, runs: int, shape: tuple[int, ...] = ()):
        self.mean = torch.zeros((runs, *shape), dtype=torch.float64)
        self.var = torch.ones((runs, *shape), dtype=torch.float64)
        self.count = 1e-4

    def update(self, x: torch.Tensor) -> None:
        """Fold in a batch per run, x (R, B, *shape)."""
        x = x.double()
        batch_mean, batch_var, n = x.mean(1), x.var(1, unbiased=False), x.shape[1]
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta.square() * self.count * n / total) / total
        self.count = total

    def run_state(self, r: int) -> dict[str, Any]:
        return {"mean": self.mean[r].clone(), "var": self.var[r].clone(), "count": self.count}

    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        self.mean[r], self.var[r], self.count = state["mean"], state["var"], state["count"]


class RND(Learner):
    def __init__(self, hp: TrainConfig, cfg: RNDConfig, seeds, generators, duel_config: DuelConfig):
        super().__init__(hp, cfg, seeds, generators, duel_config)
        self.target.requires_grad_(False)
        self.predictor_opt = adam(self.predictor, hp.critic_lr)
        self.obs_rms = RunningMeanStd(self.runs, (OBS_DIM,))
        self.return_rms = RunningMeanStd(self.runs)
        self.int_return = torch.zeros((self.runs, hp.num_envs), dtype=torch.float64)

    def networks(self) -> dict[str, nn.Module]:
        cfg = self.cfg
        return {**super().networks(), "target": mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers),
                "predictor": mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers)}

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations [R, B, obs_dim] normalised by each run's statistics, clipped."""
        x = (obs - self.obs_rms.mean.unsqueeze(1)) / torch.sqrt(self.obs_rms.var.unsqueeze(1) + 1e-8)
        return x.clamp(-self.cfg.obs_clip, self.cfg.obs_clip).float()

    def prediction_error(self, x: torch.Tensor) -> torch.Tensor:
        """e = ||f(x) - f_hat(x)||^2 over the output, for normalised observations x [R, B, obs_dim]."""
        return (self.target(x) - self.predictor(x)).square().sum(-1)

    def fit_predictor(self, x: torch.Tensor) -> torch.Tensor:
        """Train f_hat toward f on normalised observations x [R, B, obs_dim]; the mean minibatch loss (R,)."""
        losses = []
        for idx in minibatches(x.shape[1], self.hp.minibatch, self.hp.epochs, self.generators):
            xb = gather(x, idx)
            loss = (self.target(xb) - self.predictor(xb)).square().flatten(1).mean(dim=1)
            clipped_step(self.predictor_opt, self.predictor, loss, self.hp.max_grad_norm, self.active)
            losses.append(loss.detach())
        return mean_over_minibatches(losses)

    def update(self, batch: Rollout) -> Stats:
        # 1. Observation statistics, then the normalised s_{t+1}.
        next_obs = batch.flat(batch.next_obs)
        self.obs_rms.update(next_obs)
        x = self.normalise(next_obs)
        # 2. Intrinsic reward: prediction error over the running std of intrinsic returns.
        with torch.no_grad():
            error = batch.unflat(self.prediction_error(x))
        returns = torch.empty_like(error, dtype=torch.float64)
        for t in range(error.shape[1]):
            self.int_return = self.cfg.gamma_int * self.int_return + error[:, t]
            returns[:, t] = self.int_return
        self.return_rms.update(returns.flatten(1))
        r_int = (error / torch.sqrt(self.return_rms.var.view(-1, 1, 1) + 1e-8)).float()
        reward = batch.rewards + self.cfg.c_int * r_int
        # 3. The predictor learns this rollout's states.
        rnd_loss = self.fit_predictor(x)
        # 4. V on r', GAE, actor update.
        stats = self.policy_step(batch, reward)
        stats.update(rnd_loss=rnd_loss, intrinsic_mean=r_int.flatten(1).mean(dim=1))
        return stats

    def components(self) -> dict[str, Any]:
        return {**super().components(), "target": self.target, "predictor": self.predictor,
                "predictor_opt": self.predictor_opt}

    def extra_run_state(self, r: int) -> dict[str, Any]:
        return {"obs_rms": self.obs_rms.run_state(r), "return_rms": self.return_rms.run_state(r),
                "int_return": self.int_return[r].clone()}

    def load_extra_run_state(self, r: int, state: dict[str, Any]) -> None:
        self.obs_rms.load_run_state(r, state["obs_rms"])
        self.return_rms.load_run_state(r, state["return_rms"])
        self.int_return[r] = state["int_return"]
