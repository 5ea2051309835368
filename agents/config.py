"""The hyperparameters every ego learner shares: the top level of ``configs/ego.toml``.

:class:`TrainConfig` mirrors those keys one to one (docs/model.md §2.6, Table 1). Each
method's own table is a dataclass beside the method (``agents/pbrs.py`` and so on); the
registry of methods, the whole config file and the run itself are in agents/methods.py.
This module knows no method.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from duel2d import OBS_DIM
from duel2d.teams_layout import MAX_TEAM_SIZE, TeamLayout
from tomlconfig import ConfigError, TomlConfig, param

ACTORS = ("ppo", "a2c")


@dataclass(frozen=True)
class TrainConfig(TomlConfig):
    """Hyperparameters every method shares (docs/model.md §2, §2.6 and §4)."""

    gamma: float = param(0.99, "discount factor", low=0.0, high=1.0)
    gae_lambda: float = param(0.95, "GAE lambda", low=0.0, high=1.0)
    actor_lr: float = param(3e-4, "actor learning rate (Adam)", low=0.0)
    critic_lr: float = param(1e-3, "learning rate of every critic and of RND's predictor (Adam)", low=0.0)
    actor: str = param("ppo", "actor update: PPO's clipped surrogate or A2C (one epoch, no clipping)",
                       choices=ACTORS)
    clip: float = param(0.2, "PPO clip range", low=0.0, low_open=True)
    ent_coef: float = param(0.005, "entropy coefficient", low=0.0)
    epochs: int = param(10, "epochs per iteration (PPO actor and every critic; A2C's actor takes 1)", low=1)
    minibatch: int = param(1024, "minibatch size, steps", low=1)
    num_envs: int = param(16, "parallel training arenas", low=1)
    num_steps: int = param(256, "rollout length per arena and iteration, steps", low=1)
    max_grad_norm: float = param(0.5, "gradient norm clip of every network", low=0.0, low_open=True)
    hidden_layers: int = param(5, "hidden layers of the actor and of every critic", low=1)
    hidden_units: int = param(128, "units per hidden layer", low=1)
    log_std_min: float = param(-5.0, "lower clamp of the actor's log-std")
    log_std_max: float = param(0.5, "upper clamp of the actor's log-std")
    eval_every: int = param(50, "evaluate each time the finished training episodes cross a multiple of this",
                            low=1)
    eval_episodes: int = param(50, "episodes per evaluation (one per evaluation arena)", low=1)
    eval_deterministic: bool = param(False, "evaluate the ego's sampled actions (false, docs/model.md §4) or its mean "
                                     "action (true: the greedy policy, never the study's primary figure)")
    eval_seed: int = param(1_000_000_000, "base seed of the evaluation arenas and opponents", low=0)
    precision: str = param("fp32", "the networks' matmuls: fp32, or bf16 (autocast-style: bf16 matmuls and "
                           "activations, fp32 weights, optimiser state, losses and statistics)",
                           choices=("fp32", "bf16"))
    torch_threads: int = param(1, "torch.set_num_threads for a run (1: fastest and deterministic here)",
                               low=1)

    @property
    def input_dim(self) -> int:
        """What the actor and every critic read: the duel's own-frame observation (docs/model.md §1.6). A team
        run's config (:class:`TeamTrainConfig`) reads more."""
        return OBS_DIM

    def check(self) -> None:
        if self.log_std_min > self.log_std_max:
            raise ConfigError(f"log_std_min: {self.log_std_min} must not exceed log_std_max ({self.log_std_max})")
        if self.minibatch > self.num_envs * self.num_steps:
            raise ConfigError(f"minibatch: {self.minibatch} exceeds the rollout of "
                              f"num_envs * num_steps = {self.num_envs * self.num_steps} steps")


@dataclass(frozen=True)
class TeamTrainConfig(TrainConfig):
    """The shared keys of a team run (docs/model.md §2.6, trained by agents/teams.py) and its team size."""

    team_size: int = param(2, "agents per team (docs/model.md §5)", low=1, high=MAX_TEAM_SIZE)

    @property
    def input_dim(self) -> int:
        """An observation of §5.5 and the one-hot index: 15 n + 15."""
        return team_input_dim(self.team_size)


def team_input_dim(team_size: int) -> int:
    return TeamLayout(team_size).obs_dim + team_size


def shared_keys_of(values: Mapping[str, Any]) -> type[TrainConfig]:
    """The config of a run's (or a study's) shared keys: a team run's, which hold ``team_size``, or a duel's."""
    return TeamTrainConfig if "team_size" in values else TrainConfig


def differing_keys(stored: dict[str, Any], requested: dict[str, Any], prefix: str = "") -> list[str]:
    """Keys (``table.key``) whose values differ between two parsed TOML documents."""
    keys = []
    for key in sorted(set(stored) | set(requested)):
        a, b = stored.get(key), requested.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += differing_keys(a, b, f"{prefix}{key}.")
        elif a != b:
            keys.append(f"{prefix}{key} (stored {a!r}, requested {b!r})")
    return keys
