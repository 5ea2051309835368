"""Rollout buffer over :class:`duel2d.DuelVectorEnv` (docs/model.md §2, §2.6: 16 arenas x 256 steps).

The learner sits in seat ``a`` (index 0), the frozen opponent in seat ``b`` (index 1).
For every step t and arena i the buffer keeps the observation s_t, the raw unclipped
action and its log-probability, the preset reward r_t, ``terminated`` and ``truncated``,
and the true next observation s_{t+1}: the env's ``final_observation``, the observation the
step reached before any auto-reset (on an episode's last step it is not the next episode's
first observation, which the env already returns in its place). Critics
can therefore evaluate V(s_{t+1}) in one batch, and a time-limit truncation bootstraps
from V(final observation) (docs/model.md §2.4).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from duel2d import DuelVectorEnv
from duel2d.match import reset_policy

Policy = Callable[[np.ndarray], np.ndarray]  # own-frame observations (m, 28) -> actions (m, 2)


@dataclass
class Rollout:
    """One iteration's data; every tensor is indexed [step, arena, ...]."""

    obs: torch.Tensor          # (T, N, obs_dim) float32, s_t
    actions: torch.Tensor      # (T, N, act_dim) raw actions
    logprobs: torch.Tensor     # (T, N) log pi_old(a_t | s_t)
    rewards: torch.Tensor      # (T, N) preset reward r_t (docs/model.md §1.5)
    terminated: torch.Tensor   # (T, N) 1.0 where the episode terminated at t (d_t = 1)
    truncated: torch.Tensor    # (T, N) 1.0 where it hit the time limit at t
    next_obs: torch.Tensor     # (T, N, obs_dim) s_{t+1} (the final observation on episode ends)
    episodes_per_step: np.ndarray  # (T,) episodes that ended at step t, over all arenas
    outcomes: np.ndarray       # (episodes,) the ego's +1 / -1 / 0 of each finished episode
    lengths: np.ndarray        # (episodes,) their lengths

    @property
    def dones(self) -> torch.Tensor:
        """1.0 where a trajectory ends at t, by termination or truncation."""
        return torch.maximum(self.terminated, self.truncated)

    @property
    def num_steps(self) -> int:
        return self.obs.shape[0] * self.obs.shape[1]

    def flat(self, x: torch.Tensor) -> torch.Tensor:
        """[T, N, ...] -> [T * N, ...]."""
        return x.reshape(self.num_steps, *x.shape[2:])


class RolloutCollector:
    """Plays ``actor`` against the frozen ``opponent``, ``num_steps`` at a time.

    The actor sits in seat ``seat`` (0 = a, the ego's; 1 = b, the league's opponent B) and
    the opponent in the other; both act in their own frames, so nothing else changes.
    """

    def __init__(self, env: DuelVectorEnv, opponent: Policy, num_steps: int, seat: int = 0):
        self.env, self.opponent, self.num_steps = env, opponent, num_steps
        self.seat, self.other = seat, 1 - seat
        self.obs, _ = env.reset()
        reset_policy(opponent, np.ones(env.num_envs, dtype=bool))

    @torch.no_grad()
    def collect(self, actor: torch.nn.Module, generator: torch.Generator) -> Rollout:
        env, T, N = self.env, self.num_steps, self.env.num_envs
        obs_dim = self.obs.shape[-1]
        obs = np.empty((T, N, obs_dim), dtype=np.float32)
        next_obs = np.empty((T, N, obs_dim), dtype=np.float32)
        actions = torch.empty((T, N, actor.act_dim))
        logprobs = torch.empty((T, N))
        rewards = np.empty((T, N), dtype=np.float32)
        terminated = np.empty((T, N), dtype=bool)
        truncated = np.empty((T, N), dtype=bool)
        joint = np.empty((N, 2, actor.act_dim), dtype=np.float32)
        outcomes, lengths = [], []
        for t in range(T):
            obs[t] = self.obs[:, self.seat]
            action, logprob = actor.sample(torch.from_numpy(obs[t]), generator)
            actions[t], logprobs[t] = action, logprob
            joint[:, self.seat] = action.numpy()
            joint[:, self.other] = self.opponent(self.obs[:, self.other])
            self.obs, reward, terminated[t], truncated[t], info = env.step(joint)
            rewards[t] = reward[:, self.seat]
            next_obs[t] = info["final_observation"][:, self.seat]  # the observation reached, before any reset
            done = terminated[t] | truncated[t]
            if done.any():
                outcomes.append(info["outcome"][done, self.seat])
                lengths.append(info["episode_length"][done])
                reset_policy(self.opponent, done)
        ended = terminated | truncated
        return Rollout(torch.from_numpy(obs), actions, logprobs, torch.from_numpy(rewards),
                       torch.from_numpy(terminated).float(), torch.from_numpy(truncated).float(),
                       torch.from_numpy(next_obs), ended.sum(axis=1),
                       np.concatenate(outcomes) if outcomes else np.zeros(0, np.int8),
                       np.concatenate(lengths) if lengths else np.zeros(0, np.int64))

    def state_dict(self) -> dict[str, Any]:
        """The env (arenas, RNGs), the current observation and the opponent, pickled: enough to go on exactly."""
        return {"env": pickle.dumps(self.env), "obs": self.obs.copy(), "opponent": pickle.dumps(self.opponent)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.env = pickle.loads(state["env"])
        self.obs = state["obs"].copy()
        self.opponent = pickle.loads(state["opponent"])
