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

from agents.config import TrainConfig
from agents.learner import Learner
from agents.networks import mlp
from agents.optim import adam, clipped_step, minibatches
from agents.rollout import Rollout
from duel2d import OBS_DIM
from duel2d.config import TomlConfig, param
from duel2d.physics import DuelConfig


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
    """Running mean and variance over batches (Chan et al.'s parallel update), float64."""

    def __init__(self, shape: tuple[int, ...] = ()):
        self.mean = torch.zeros(shape, dtype=torch.float64)
        self.var = torch.ones(shape, dtype=torch.float64)
        self.count = 1e-4

    def update(self, x: torch.Tensor) -> None:
        x = x.double()
        batch_mean, batch_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta.square() * self.count * n / total) / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]


class RND(Learner):
    def __init__(self, hp: TrainConfig, cfg: RNDConfig, generator: torch.Generator, duel_config: DuelConfig):
        super().__init__(hp, cfg, generator, duel_config)
        self.target = mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers).requires_grad_(False)
        self.predictor = mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers)
        self.predictor_opt = adam(self.predictor, hp.critic_lr)
        self.obs_rms = RunningMeanStd((OBS_DIM,))
        self.return_rms = RunningMeanStd()
        self.int_return = torch.zeros(hp.num_envs, dtype=torch.float64)

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        x = (obs - self.obs_rms.mean) / torch.sqrt(self.obs_rms.var + 1e-8)
        return x.clamp(-self.cfg.obs_clip, self.cfg.obs_clip).float()

    def prediction_error(self, x: torch.Tensor) -> torch.Tensor:
        """e = ||f(x) - f_hat(x)||^2 over the output, for normalised observations x [..., obs_dim]."""
        return (self.target(x) - self.predictor(x)).square().sum(-1)

    def fit_predictor(self, x: torch.Tensor) -> float:
        """Train f_hat toward f on normalised observations x [B, obs_dim]; the mean minibatch loss."""
        losses = []
        for idx in minibatches(len(x), self.hp.minibatch, self.hp.epochs, self.generator):
            loss = (self.target(x[idx]) - self.predictor(x[idx])).square().mean()
            clipped_step(self.predictor_opt, self.predictor, loss, self.hp.max_grad_norm)
            losses.append(loss.detach())
        return float(torch.stack(losses).mean())

    def update(self, batch: Rollout) -> dict[str, float]:
        # 1. Observation statistics, then the normalised s_{t+1}.
        self.obs_rms.update(batch.flat(batch.next_obs))
        x = self.normalise(batch.next_obs)
        # 2. Intrinsic reward: prediction error over the running std of intrinsic returns.
        with torch.no_grad():
            error = self.prediction_error(x)
        returns = torch.empty_like(error, dtype=torch.float64)
        for t in range(error.shape[0]):
            self.int_return = self.cfg.gamma_int * self.int_return + error[t]
            returns[t] = self.int_return
        self.return_rms.update(returns.reshape(-1))
        r_int = (error / torch.sqrt(self.return_rms.var + 1e-8)).float()
        reward = batch.rewards + self.cfg.c_int * r_int
        # 3. The predictor learns this rollout's states.
        rnd_loss = self.fit_predictor(batch.flat(x))
        # 4. V on r', GAE, actor update.
        stats = self.policy_step(batch, reward)
        stats.update(rnd_loss=rnd_loss, intrinsic_mean=float(r_int.mean()))
        return stats

    def components(self) -> dict[str, Any]:
        return {**super().components(), "target": self.target, "predictor": self.predictor,
                "predictor_opt": self.predictor_opt}

    def extra_state(self) -> dict[str, Any]:
        return {**super().extra_state(), "obs_rms": self.obs_rms.state_dict(),
                "return_rms": self.return_rms.state_dict(), "int_return": self.int_return}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        super().load_extra_state(state)
        self.obs_rms.load_state_dict(state["obs_rms"])
        self.return_rms.load_state_dict(state["return_rms"])
        self.int_return = state["int_return"]
