"""Rollout buffer over :class:`duel2d.DuelVectorEnv` (docs/model.md §2, §2.6: 16 arenas x 256 steps).

A cohort's learners sit in seat ``a`` (index 0), the frozen opponents in seat ``b`` (index 1).
For every run, step t and arena i the buffer keeps the observation s_t, the raw unclipped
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
    """One iteration's data for a cohort of R runs; every tensor is indexed [run, step, arena, ...]."""

    obs: torch.Tensor          # (R, T, N, obs_dim) float32, s_t
    actions: torch.Tensor      # (R, T, N, act_dim) raw actions
    logprobs: torch.Tensor     # (R, T, N) log pi_old(a_t | s_t)
    rewards: torch.Tensor      # (R, T, N) preset reward r_t (docs/model.md §1.5)
    terminated: torch.Tensor   # (R, T, N) 1.0 where the episode terminated at t (d_t = 1)
    truncated: torch.Tensor    # (R, T, N) 1.0 where it hit the time limit at t
    next_obs: torch.Tensor     # (R, T, N, obs_dim) s_{t+1} (the final observation on episode ends)
    episodes_per_step: np.ndarray  # (R, T) episodes that ended at step t, over the run's arenas
    outcomes: list[np.ndarray]     # per run, (episodes,) the learner's +1 / -1 / 0 of each finished episode
    lengths: list[np.ndarray]      # per run, (episodes,) their lengths

    @property
    def dones(self) -> torch.Tensor:
        """1.0 where a trajectory ends at t, by termination or truncation."""
        return torch.maximum(self.terminated, self.truncated)

    @property
    def num_steps(self) -> int:
        """Steps per run."""
        return self.obs.shape[1] * self.obs.shape[2]

    def flat(self, x: torch.Tensor) -> torch.Tensor:
        """[R, T, N, ...] -> [R, T * N, ...]."""
        return x.reshape(x.shape[0], self.num_steps, *x.shape[3:])

    def unflat(self, x: torch.Tensor) -> torch.Tensor:
        """[R, T * N, ...] -> [R, T, N, ...]."""
        return x.reshape(x.shape[0], *self.obs.shape[1:3], *x.shape[2:])


class RolloutCollector:
    """Plays each run's actor against its frozen opponent, ``num_steps`` at a time.

    Run r has arenas of its own (``envs[r]``) and an opponent of its own (``opponents[r]``),
    so what it collects never depends on the other runs of its cohort. The learners sit in
    seat ``seat`` (0 = a, the ego's; 1 = b, the league's opponent B) and the opponents in the
    other; both act in their own frames. The actors of all runs act in one stacked forward.
    """

    def __init__(self, envs: list[DuelVectorEnv], opponents: list[Policy], num_steps: int, seat: int = 0):
        self.envs, self.opponents, self.num_steps = envs, opponents, num_steps
        self.seat, self.other = seat, 1 - seat
        self.obs = [env.reset()[0] for env in envs]
        for env, opponent in zip(envs, opponents):
            reset_policy(opponent, np.ones(env.num_envs, dtype=bool))

    @torch.no_grad()
    def collect(self, actor, generators: list[torch.Generator], active: np.ndarray) -> Rollout:
        """A rollout of every run; runs not ``active`` (finished or failed) stand still, their rows zero."""
        R, T, N = len(self.envs), self.num_steps, self.envs[0].num_envs
        obs_dim = self.obs[0].shape[-1]
        obs = np.zeros((R, T, N, obs_dim), dtype=np.float32)
        next_obs = np.zeros((R, T, N, obs_dim), dtype=np.float32)
        actions = torch.zeros((R, T, N, actor.act_dim))
        logprobs = torch.zeros((R, T, N))
        rewards = np.zeros((R, T, N), dtype=np.float32)
        terminated = np.zeros((R, T, N), dtype=bool)
        truncated = np.zeros((R, T, N), dtype=bool)
        joint = np.empty((N, 2, actor.act_dim), dtype=np.float32)
        outcomes, lengths = [[] for _ in range(R)], [[] for _ in range(R)]
        runs = np.flatnonzero(active)
        for t in range(T):
            for r in runs:
                obs[r, t] = self.obs[r][:, self.seat]
            action, logprob = actor.sample(torch.from_numpy(obs[:, t]), generators)
            actions[:, t], logprobs[:, t] = action, logprob
            for r in runs:
                joint[:, self.seat] = action[r].numpy()
                joint[:, self.other] = self.opponents[r](self.obs[r][:, self.other])
                self.obs[r], reward, terminated[r, t], truncated[r, t], info = self.envs[r].step(joint)
                rewards[r, t] = reward[:, self.seat]
                next_obs[r, t] = info["final_observation"][:, self.seat]  # the observation reached, before any reset
                done = terminated[r, t] | truncated[r, t]
                if done.any():
                    outcomes[r].append(info["outcome"][done, self.seat])
                    lengths[r].append(info["episode_length"][done])
                    reset_policy(self.opponents[r], done)
        ended = terminated | truncated
        return Rollout(torch.from_numpy(obs), actions, logprobs, torch.from_numpy(rewards),
                       torch.from_numpy(terminated).float(), torch.from_numpy(truncated).float(),
                       torch.from_numpy(next_obs), ended.sum(axis=2),
                       [np.concatenate(o) if o else np.zeros(0, np.int8) for o in outcomes],
                       [np.concatenate(n) if n else np.zeros(0, np.int64) for n in lengths])

    def run_state(self, r: int) -> dict[str, Any]:
        """Run r's arenas (RNGs included), current observation and opponent, pickled: enough to go on exactly."""
        return {"env": pickle.dumps(self.envs[r]), "obs": self.obs[r].copy(),
                "opponent": pickle.dumps(self.opponents[r])}

    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        self.envs[r] = pickle.loads(state["env"])
        self.obs[r] = state["obs"].copy()
        self.opponents[r] = pickle.loads(state["opponent"])
