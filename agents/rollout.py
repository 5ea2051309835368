"""Rollout buffer over :class:`duel2d.DuelVectorEnv` (docs/model.md §2, §2.6: 16 arenas x 256 steps).

A cohort's learners sit in one seat, the frozen opponents in the other: an ego run's learner in
seat ``a`` (index 0), the league's B in seat ``b`` (index 1; ``RunSpec.seat``), each seat acting
and rewarded in its own frame. For every run, step t and arena i the buffer keeps the learner's
observation s_t, its raw unclipped action and log-probability, its preset reward r_t,
``terminated`` and ``truncated``, and its true next observation s_{t+1}: the env's
``final_observation``, the observation the step reached before any auto-reset (on an episode's
last step it is not the next episode's first observation, which the env already returns in its
place). Critics can therefore evaluate V(s_{t+1}) in one batch, and a time-limit truncation
bootstraps from V(final observation) (docs/model.md §2.4). A team's collector (agents/teams.py) fills
the same buffer (:class:`RolloutBuffer`), one column per member of each arena.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from agents.networks import ActorPolicy, act_together, copies_of_one_actor
from agents.policystate import arrays, load_policy_state, policy_state, tensors
from agents.runaxis import RunAxis
from agents.stacked import StackedActor
from duel2d import ACT_DIM, DuelVectorEnv, TeamVectorEnv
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
    columns_per_arena: int = 1     # learners per arena: N = arenas x this (a team's members, agents/teams.py)

    @property
    def dones(self) -> torch.Tensor:
        """1.0 where a trajectory ends at t, by termination or truncation."""
        return torch.maximum(self.terminated, self.truncated)

    @property
    def num_steps(self) -> int:
        """Steps per run."""
        return self.obs.shape[1] * self.obs.shape[2]

    @property
    def env_steps(self) -> int:
        """Arena steps per run: its steps over the learners of an arena (one, but for a team's members)."""
        return self.num_steps // self.columns_per_arena

    def flat(self, x: torch.Tensor) -> torch.Tensor:
        """[R, T, N, ...] -> [R, T * N, ...]."""
        return x.reshape(x.shape[0], self.num_steps, *x.shape[3:])

    def unflat(self, x: torch.Tensor) -> torch.Tensor:
        """[R, T * N, ...] -> [R, T, N, ...]."""
        return x.reshape(x.shape[0], *self.obs.shape[1:3], *x.shape[2:])


class RolloutBuffer:
    """What a collector fills while it plays: the tensors of a :class:`Rollout`, [run, step, column, ...], as
    arrays, and each run's finished episodes."""

    def __init__(self, runs: int, steps: int, columns: int, obs_dim: int, act_dim: int):
        self.obs = np.zeros((runs, steps, columns, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((runs, steps, columns, obs_dim), dtype=np.float32)
        self.actions = torch.zeros((runs, steps, columns, act_dim))
        self.logprobs = torch.zeros((runs, steps, columns))
        self.rewards = np.zeros((runs, steps, columns), dtype=np.float32)
        self.terminated = np.zeros((runs, steps, columns), dtype=bool)
        self.truncated = np.zeros((runs, steps, columns), dtype=bool)
        self.outcomes: list[list[np.ndarray]] = [[] for _ in range(runs)]
        self.lengths: list[list[np.ndarray]] = [[] for _ in range(runs)]

    def add_episodes(self, runs: np.ndarray, done: np.ndarray, outcome: np.ndarray, length: np.ndarray) -> None:
        """The learners' outcomes and the lengths of the episodes that ended (``done``: [run, arena]) in ``runs``."""
        for r in runs:
            if done[r].any():
                self.outcomes[r].append(outcome[r, done[r]])
                self.lengths[r].append(length[r, done[r]])

    def rollout(self, episodes_per_step: np.ndarray, columns_per_arena: int = 1) -> Rollout:
        return Rollout(torch.from_numpy(self.obs), self.actions, self.logprobs, torch.from_numpy(self.rewards),
                       torch.from_numpy(self.terminated).float(), torch.from_numpy(self.truncated).float(),
                       torch.from_numpy(self.next_obs), episodes_per_step,
                       [np.concatenate(o) if o else np.zeros(0, np.int8) for o in self.outcomes],
                       [np.concatenate(n) if n else np.zeros(0, np.int64) for n in self.lengths], columns_per_arena)


class PolicyBlocks:
    """Policies acting on consecutive blocks of one batch of rows, policy j on rows
    ``j * block`` to ``(j + 1) * block``: a cohort's opponents, one per run's arenas, or an
    evaluation's egos and opponents, one per evaluation's arenas.

    Copies of one network (an opponent file, loaded once per run with a sampling seed of its
    own) act in one forward over every block and sample with their own generators, so each
    block gets exactly the actions its policy gives it alone; other policies (scripted ones,
    different networks) act block by block. Itself a batch policy of :mod:`duel2d.match`.
    """

    def __init__(self, policies: list[Policy], block: int):
        self.policies, self.block = policies, block
        self.copies: list[ActorPolicy] | None = policies if copies_of_one_actor(policies) else None

    @property
    def batched(self) -> bool:
        """Whether the policies act in one forward (copies of one network)."""
        return self.copies is not None

    def __call__(self, obs: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
        """Actions (k * block, act_dim) for own-frame observations (k * block, obs_dim), zero in the
        blocks not listed in ``blocks`` (default: all)."""
        k = len(self.policies)
        obs = obs.reshape(k, self.block, -1)
        blocks = np.arange(k) if blocks is None else blocks
        actions = np.zeros((k, self.block, ACT_DIM), dtype=np.float32)
        if self.copies is not None and len(blocks):
            actions[blocks] = act_together([self.copies[j] for j in blocks], obs[blocks])
        else:
            for j in blocks:
                actions[j] = self.policies[j](obs[j])
        return actions.reshape(k * self.block, ACT_DIM)

    def reset(self, done: np.ndarray) -> None:
        """``done`` (k * block,): the rows that start a new episode."""
        for policy, block_done in zip(self.policies, done.reshape(len(self.policies), self.block)):
            if block_done.any():
                reset_policy(policy, block_done)


class RolloutCollector:
    """Plays each run's actor against its frozen opponent, ``num_steps`` at a time.

    ``env`` holds the arenas of every run, run r's being ``num_envs / R`` consecutive ones
    (their seeds are the run's own), and ``opponents[r]`` is run r's opponent, so what a run
    collects never depends on the other runs of its cohort. The learners sit in seat ``seat``
    (0 = a, the ego's; 1 = b, the league's opponent B) and the opponents in the other; both
    act in their own frames. The actors of all runs act in one stacked forward, the
    opponents in one batch (:class:`PolicyBlocks`), and one ``env.step`` moves every arena.
    """

    def __init__(self, env: DuelVectorEnv | TeamVectorEnv, opponents: list[Policy], num_steps: int, seat: int = 0):
        if env.num_envs % len(opponents):
            raise ValueError(f"{env.num_envs} arenas do not split evenly between {len(opponents)} runs")
        self.runs, self.arenas = len(opponents), env.num_envs // len(opponents)
        self.env, self.opponents, self.num_steps = env, PolicyBlocks(opponents, self.arenas), num_steps
        self.seat, self.other = seat, 1 - seat
        self.obs = env.reset()[0]
        self.opponents.reset(np.ones(env.num_envs, dtype=bool))

    def arenas_of(self, r: int) -> slice:
        return slice(r * self.arenas, (r + 1) * self.arenas)

    @torch.no_grad()
    def collect(self, actor: StackedActor, axis: RunAxis) -> Rollout:
        """A rollout of every run, run r's actions sampled with its generator; runs that ``axis`` holds
        stopped (finished or failed) stand still, their rows zero.

        (Their arenas go on stepping with zero actions in the shared env: nothing of them is
        recorded, and a run never becomes active again in its cohort.)
        """
        R, T, N = self.runs, self.num_steps, self.arenas
        obs_dim = self.obs.shape[-1]
        buffer = RolloutBuffer(R, T, N, obs_dim, actor.act_dim)
        joint = np.zeros((R * N, 2, actor.act_dim), dtype=np.float32)
        ego_actions = joint.reshape(R, N, 2, -1)[:, :, self.seat]
        runs = np.flatnonzero(axis.active.numpy())
        for t in range(T):
            current = self.obs.reshape(R, N, 2, obs_dim)
            buffer.obs[runs, t] = current[runs, :, self.seat]
            action, logprob = actor.sample(torch.from_numpy(buffer.obs[:, t]), axis.generators)
            buffer.actions[:, t], buffer.logprobs[:, t] = action, logprob
            ego_actions[runs] = action.numpy()[runs]
            joint[:, self.other] = self.opponents(self.obs[:, self.other], runs)
            self.obs, reward, ended_by_win, timed_out, info = self.env.step(joint)
            buffer.rewards[runs, t] = reward.reshape(R, N, 2)[runs, :, self.seat]
            buffer.terminated[runs, t] = ended_by_win.reshape(R, N)[runs]
            buffer.truncated[runs, t] = timed_out.reshape(R, N)[runs]
            buffer.next_obs[runs, t] = info["final_observation"].reshape(R, N, 2, obs_dim)[runs, :, self.seat]
            done = ended_by_win | timed_out
            if done.any():
                buffer.add_episodes(runs, done.reshape(R, N), info["outcome"].reshape(R, N, 2)[..., self.seat],
                                    info["episode_length"].reshape(R, N))
                self.opponents.reset(done)
        return buffer.rollout((buffer.terminated | buffer.truncated).sum(axis=2))

    def run_state(self, r: int) -> dict[str, Any]:
        """Run r's arenas (RNGs included), current observation and opponent's state: enough to go on
        exactly, as plain data (agents/policystate.py)."""
        arenas = self.arenas_of(r)
        return {"arenas": tensors(self.env.arena_state(arenas)), "obs": tensors(self.obs[arenas]),
                "opponent": policy_state(self.opponents.policies[r])}

    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        """Set run r from :meth:`run_state`'s output; its opponent must be built as the one that state
        was read from (ValueError for another kind of policy)."""
        arenas = self.arenas_of(r)
        self.env.set_arena_state(arenas, arrays(state["arenas"]))
        self.obs[arenas] = arrays(state["obs"])
        load_policy_state(self.opponents.policies[r], state["opponent"])
