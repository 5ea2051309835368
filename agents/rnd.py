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

import torch

from agents.config import TrainConfig
from agents.critic import mean_over_minibatches
from agents.learner import Learner, Stats
from agents.networks import mlp
from agents.optim import StackedAdam
from agents.rollout import Rollout
from agents.runaxis import RunAxis, RunState, gather
from agents.stacked import StackedMLP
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


@dataclass
class RunningMeanStd(RunState):
    """Running mean and variance over batches (Chan et al.'s parallel update), float64, per run:
    ``mean`` and ``var`` (R, *shape), ``count`` (R,)."""

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    @classmethod
    def start(cls, runs: int, shape: tuple[int, ...] = ()) -> RunningMeanStd:
        return cls(torch.zeros((runs, *shape), dtype=torch.float64), torch.ones((runs, *shape), dtype=torch.float64),
                   torch.full((runs,), 1e-4, dtype=torch.float64))

    def updated(self, x: torch.Tensor) -> RunningMeanStd:
        """The statistics with a batch per run folded in, x (R, B, *shape)."""
        x = x.double()
        batch_mean, batch_var, n = x.mean(1), x.var(1, unbiased=False), x.shape[1]
        count = self.count.view(-1, *[1] * (self.mean.dim() - 1))
        total = count + n
        delta = batch_mean - self.mean
        mean = self.mean + delta * n / total
        var = (self.var * count + batch_var * n + delta.square() * count * n / total) / total
        return RunningMeanStd(mean, var, total.view(-1))


@dataclass
class IntrinsicReturns(RunState):
    """Each arena's running intrinsic return R_int,t (R, N), across episode ends, and its statistics."""

    running: torch.Tensor
    rms: RunningMeanStd

    def updated(self, error: torch.Tensor, gamma_int: float) -> IntrinsicReturns:
        """With a rollout's prediction errors [R, T, N] folded in, step by step."""
        running = self.running
        returns = torch.empty_like(error, dtype=torch.float64)
        for t in range(error.shape[1]):
            running = gamma_int * running + error[:, t]
            returns[:, t] = running
        return IntrinsicReturns(running, self.rms.updated(returns.flatten(1)))


class RND(Learner[RNDConfig]):
    losses = (*Learner.losses, "rnd_loss")

    def __init__(self, hp: TrainConfig, cfg: RNDConfig, axis: RunAxis, duel_config: DuelConfig):
        super().__init__(hp, cfg, axis, duel_config)
        # f and f_hat, drawn after the actor and the critic, as a single run draws them
        self.target = StackedMLP.from_modules(
            axis.each(lambda: mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers)), hp.precision)
        self.predictor = StackedMLP.from_modules(
            axis.each(lambda: mlp(OBS_DIM, cfg.out_dim, cfg.hidden_units, cfg.hidden_layers)), hp.precision)
        self.target.requires_grad_(False)
        self.predictor_opt = StackedAdam(self.predictor, hp.critic_lr, hp.max_grad_norm, axis)
        self.obs_rms = RunningMeanStd.start(len(axis), (OBS_DIM,))
        self.int_returns = IntrinsicReturns(torch.zeros((len(axis), hp.num_envs), dtype=torch.float64),
                                            RunningMeanStd.start(len(axis)))

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations [R, B, obs_dim] normalised by each run's statistics, clipped."""
        x = (obs - self.obs_rms.mean.unsqueeze(1)) / torch.sqrt(self.obs_rms.var.unsqueeze(1) + 1e-8)
        return x.clamp(-self.cfg.obs_clip, self.cfg.obs_clip).float()

    def prediction_error(self, x: torch.Tensor) -> torch.Tensor:
        """e = ||f(x) - f_hat(x)||^2 over the output, for normalised observations x [R, B, obs_dim]."""
        error: torch.Tensor = (self.target(x) - self.predictor(x)).square().sum(-1)
        return error

    def fit_predictor(self, x: torch.Tensor) -> torch.Tensor:
        """Train f_hat toward f on normalised observations x [R, B, obs_dim]; the mean minibatch loss (R,)."""
        losses = []
        for idx in self.axis.minibatches(x.shape[1], self.hp.minibatch, self.hp.epochs):
            xb = gather(x, idx)
            loss = (self.target(xb) - self.predictor(xb)).square().flatten(1).mean(dim=1)
            self.predictor_opt.step(loss)
            losses.append(loss.detach())
        return mean_over_minibatches(losses)

    def update(self, batch: Rollout) -> Stats:
        cfg = self.cfg
        # 1. Observation statistics, then the normalised s_{t+1}.
        next_obs = batch.flat(batch.next_obs)
        self.obs_rms = self.axis.where_active(self.obs_rms.updated(next_obs), self.obs_rms)
        x = self.normalise(next_obs)
        # 2. Intrinsic reward: prediction error over the running std of intrinsic returns.
        with torch.no_grad():
            error = batch.unflat(self.prediction_error(x))
        self.int_returns = self.axis.where_active(self.int_returns.updated(error, cfg.gamma_int), self.int_returns)
        r_int = (error / torch.sqrt(self.int_returns.rms.var.view(-1, 1, 1) + 1e-8)).float()
        reward = batch.rewards + cfg.c_int * r_int
        # 3. The predictor learns this rollout's states.
        rnd_loss = self.fit_predictor(x)
        # 4. V on r', GAE, actor update.
        stats = self.policy_step(batch, reward)
        stats.update(rnd_loss=rnd_loss, intrinsic_mean=r_int.flatten(1).mean(dim=1))
        return stats
