"""Networks of docs/model.md §2: a 5 x 128 ReLU MLP, the Gaussian actor and the critic.

Initialisation follows CleanRL's PPO: orthogonal weights (gain sqrt 2 on hidden
layers), zero biases, and a small output layer (gain 0.01 for the actor, 1 for a
critic). The actor's mean and log-std both come from one output layer on one trunk
(state-dependent, docs/model.md §2); the log-std is clamped to [log_std_min, log_std_max]
= [-5, 0.5]. Actions are sampled raw and unclipped; the environment clips (§1.1).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from agents.config import TrainConfig
from duel2d import ACT_DIM

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_log_prob(z: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log N(a; mean, exp(log_std)^2) summed over the action, from the standardised z = (a - mean) / std."""
    return (-0.5 * z.square() - log_std - LOG_SQRT_2PI).sum(-1)


def gaussian_log_prob_entropy(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor
                              ) -> tuple[torch.Tensor, torch.Tensor]:
    """log pi(a|s) of raw actions and the Gaussian's entropy, each summed over the action."""
    z = (actions - mean) * torch.exp(-log_std)
    return gaussian_log_prob(z, log_std), (0.5 + LOG_SQRT_2PI + log_std).sum(-1)


def weights_digest(module: nn.Module) -> str:
    """The sha256 of a network's weights (names, dtypes, shapes and bytes, in state-dict order): an
    identity for "the same opponent" that does not depend on the file that carried it."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        value = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{value.dtype}:{tuple(value.shape)}:".encode())
        digest.update(value.view(torch.uint8).numpy().tobytes() if value.numel() else b"")
    return digest.hexdigest()


def mlp(in_dim: int, out_dim: int, hidden_units: int = 128, hidden_layers: int = 5,
        out_gain: float = 1.0) -> nn.Sequential:
    """``hidden_layers`` fully connected ReLU layers of ``hidden_units``, then a linear output."""
    layers: list[nn.Module] = []
    width = in_dim
    for _ in range(hidden_layers):
        layers += [_init(nn.Linear(width, hidden_units), math.sqrt(2.0)), nn.ReLU()]
        width = hidden_units
    layers.append(_init(nn.Linear(width, out_dim), out_gain))
    return nn.Sequential(*layers)


def _init(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class Critic(nn.Module):
    """A state-value network V(s): the MLP with one output."""

    def __init__(self, obs_dim: int, hidden_units: int = 128, hidden_layers: int = 5):
        super().__init__()
        self.net = mlp(obs_dim, 1, hidden_units, hidden_layers, out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        value: torch.Tensor = self.net(obs).squeeze(-1)
        return value


class Actor(nn.Module):
    """Gaussian policy N(mu(s), exp(log_std(s))^2) over raw, unclipped actions (docs/model.md §2)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_units: int = 128, hidden_layers: int = 5,
                 log_std_min: float = -5.0, log_std_max: float = 0.5):
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.hidden_units, self.hidden_layers = hidden_units, hidden_layers
        self.log_std_min, self.log_std_max = log_std_min, log_std_max
        self.net = mlp(obs_dim, 2 * act_dim, hidden_units, hidden_layers, out_gain=0.01)

    @classmethod
    def from_config(cls, hp: TrainConfig) -> Actor:
        """The actor a run of ``hp`` trains: its input (``hp.input_dim``) and this env's action sizes, the config's
        layers."""
        return cls(hp.input_dim, ACT_DIM, hp.hidden_units, hp.hidden_layers, hp.log_std_min, hp.log_std_max)

    def layout(self) -> dict[str, int | float]:
        """The constructor's arguments: ``Actor(**actor.layout())`` builds the same network."""
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden_units": self.hidden_units,
                "hidden_layers": self.hidden_layers, "log_std_min": self.log_std_min,
                "log_std_max": self.log_std_max}

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and clamped log-std, each (..., act_dim)."""
        mean, log_std = self.net(obs).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """A raw action and its log-probability (the rollout stores both)."""
        mean, log_std = self(obs)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + log_std.exp() * noise, gaussian_log_prob(noise, log_std)

    def log_prob_entropy(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a|s) of stored raw actions and the policy's entropy at s, each (...,)."""
        mean, log_std = self(obs)
        return gaussian_log_prob_entropy(mean, log_std, actions)


class ActorPolicy:
    """An actor as a policy: own-frame observations (m, 28) to actions (m, 2), no gradients.

    ``deterministic=True`` plays the Gaussian's mean; otherwise actions are sampled with a
    torch generator seeded by ``seed``, so that a run replays exactly.
    """

    def __init__(self, actor: Actor, *, deterministic: bool = False, seed: int | None = 0,
                 info: dict[str, Any] | None = None):
        self.actor = actor
        self.deterministic = deterministic
        self.generator = torch.Generator()
        if seed is not None:
            self.generator.manual_seed(seed)
        else:
            self.generator.seed()
        self.info = info or {}

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> npt.NDArray[np.float32]:
        batch = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        single = batch.ndim == 1
        if single:
            batch = batch[None]
        if self.deterministic:
            action, _ = self.actor(batch)
        else:
            action, _ = self.actor.sample(batch, generator=self.generator)
        actions: npt.NDArray[np.float32] = action.numpy()
        return actions[0] if single else actions

    def reset(self, done: np.ndarray) -> None:
        """An actor keeps no per-episode state."""


def copies_of_one_actor(policies: Sequence[object]) -> TypeGuard[list[ActorPolicy]]:
    """Whether ``policies`` are all :class:`ActorPolicy` of one network (the same layout and weights)
    playing the same way, so that :func:`act_together` may act for them in one forward."""
    actors = [p for p in policies if isinstance(p, ActorPolicy)]
    if not actors or len(actors) != len(policies):
        return False
    first = actors[0]
    weights = first.actor.state_dict()
    return all(p.deterministic == first.deterministic and p.actor.layout() == first.actor.layout()
               and all(torch.equal(weights[k], v) for k, v in p.actor.state_dict().items()) for p in actors[1:])


@torch.no_grad()
def act_together(policies: list[ActorPolicy], obs: np.ndarray) -> npt.NDArray[np.float32]:
    """Actions (k, m, act_dim) of copies of one actor, policy j on rows ``obs[j]`` (k, m, obs_dim),
    in one forward; each samples with its own generator, so its rows are those of ``policies[j](obs[j])``
    (a row's outputs do not depend on the rows beside it once a block has 4 rows or more: on an AMD EPYC
    with AVX2, sgemm rounds a product of 1-3 rows differently; tests/test_cohort_batching.py)."""
    k, m = obs.shape[:2]
    mean: torch.Tensor
    log_std: torch.Tensor
    mean, log_std = policies[0].actor(torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(k * m, -1))
    if policies[0].deterministic:
        return mean.reshape(k, m, -1).numpy()
    noise = torch.cat([torch.randn((m, mean.shape[-1]), generator=p.generator, dtype=mean.dtype) for p in policies])
    return (mean + log_std.exp() * noise).reshape(k, m, -1).numpy()
