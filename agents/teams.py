"""Training a team (docs/model.md §5.8): team a of duel2d.teams_v0 with one shared actor, PPO or VBRS.

Every member of team a acts with one actor (parameter sharing) that reads its observation and its
index within the team, one-hot (:func:`with_index`); the learners of §2 train it unchanged, each
(arena, member) pair being one column of their rollout (:class:`TeamRolloutCollector`), eliminated
members held in an absorbing state until their arena's episode ends (black death). The frozen
team b is a 1v1 policy lifted onto each member, playing its nearest opponent, or a team run's
actor (:class:`TeamOpponent`, :func:`team_opponent_factory`). :class:`TeamCohort` is the cohort of
agents/cohort.py over :class:`duel2d.TeamVectorEnv`, so that cohorts, checkpoints, resume and
``actor.pt`` are those of a 1v1 run; a run's config is a :class:`agents.config.TeamTrainConfig` (``team_size``
among the shared keys of its ``config.toml``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.cohort import Cohort, Row
from agents.config import TeamTrainConfig, TrainConfig, team_input_dim
from agents.learner import Learner
from agents.methods import RunSpec, TrainError
from agents.networks import Actor, ActorPolicy
from agents.opponents import OpponentLoader, network_inputs, opponent_factory
from agents.ppo import PPO
from agents.rollout import Policy, PolicyBlocks, Rollout, RolloutBuffer, RolloutCollector
from agents.run.rundir import ACTOR_FILE, RunDir
from agents.runaxis import RunAxis, derive_seed
from agents.stacked import StackedActor
from agents.vbrs import VBRS, VBRSFixed
from duel2d import ACT_DIM, OBS_DIM, TeamVectorEnv
from duel2d.match import MatchResult, reset_policy
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED
from duel2d.teams_layout import TeamLayout
from tomlconfig import TomlConfig

View = Callable[[np.ndarray], np.ndarray]  # a team's observations (m, n, obs_dim) -> its policy's rows (m, n, d)


def with_index(obs: np.ndarray) -> np.ndarray:
    """The shared actor's input (m, n, obs_dim + n): each member's observation, then its index one-hot (§5.8)."""
    m, n = obs.shape[:2]
    index = np.broadcast_to(np.eye(n, dtype=np.float32), (m, n, n))
    return np.concatenate([obs, index], axis=2)


# --- the frozen opponent team -------------------------------------------------------------------

def team_size_of_run(path: str | Path) -> int | None:
    """The team size of a team run's directory ``path`` (its record's shared keys are a team's); None for
    anything else."""
    run = RunDir(path)
    train = run.read_record().train if run.config_path.is_file() else None
    return train.team_size if isinstance(train, TeamTrainConfig) else None


@dataclass(frozen=True)
class TeamOpponent:
    """``seed -> policy`` for team b, as :func:`agents.opponents.opponent_factory` gives for a duel, with the
    ``view`` that turns team b's observations into the policy's rows: a 1v1 policy's lifted
    (``TeamLayout.duel_observation``: each member against its nearest opponent) or a team actor's
    (:func:`with_index`)."""

    make: Callable[[int], Policy]
    view: View

    def __call__(self, seed: int) -> Policy:
        return self.make(seed)


def team_opponent_factory(spec: str, team_size: int, duel_config: DuelConfig,
                          load_file: OpponentLoader | None = None) -> TeamOpponent:
    """Team b for ``spec``: a scripted name, an opponent file or a 1v1 run directory (lifted), or a team run
    directory of the same team size (its ``actor.pt``); TrainError for any other, before anything trains."""
    layout = TeamLayout(team_size)
    if spec in SCRIPTED:
        return TeamOpponent(opponent_factory(spec, duel_config), layout.duel_observation)
    if team_size_of_run(spec) is not None and not RunDir(spec).actor_path.is_file():
        raise TrainError(f"opponent {spec!r}: a team run that has not finished (no {ACTOR_FILE})")
    team_dim = team_input_dim(team_size)
    make = opponent_factory(spec, duel_config, load_file, inputs={
        OBS_DIM: "a 1v1 policy's, lifted onto each member", team_dim: f"a team run's of team size {team_size}"})
    lifted = network_inputs(make(0)) != {team_dim}
    return TeamOpponent(make, layout.duel_observation if lifted else with_index)


# --- the learners ---------------------------------------------------------------------------------

# The learners of §2, unchanged: each reads ``hp.input_dim``, the index included (docs/model.md §5.8).
TEAM_METHODS: dict[str, type[Learner[Any]]] = {"ppo": PPO, "vbrs": VBRS, "vbrs-fixed": VBRSFixed}


def team_method(method: str) -> type[Learner[Any]]:
    """The learner of ``method`` for a team; TrainError for a method not built for teams yet."""
    if method not in TEAM_METHODS:
        raise TrainError(f"method {method!r} does not train teams yet; team duels train {', '.join(TEAM_METHODS)}")
    return TEAM_METHODS[method]


# --- the rollout ----------------------------------------------------------------------------------

class TeamRolloutCollector(RolloutCollector):
    """Plays each run's shared actor as team a against its frozen team b, ``num_steps`` at a time.

    Run r's arenas are ``num_envs / R`` consecutive ones of ``env`` and its rollout columns are their
    members, arena-major (column n i + k is member k of its arena i). The members of every run act in
    one stacked forward and every opponent member in one batch (:class:`agents.rollout.PolicyBlocks`
    over the rows of ``view``); a member out of play gets the absorbing rows of docs/model.md §5.8.
    """

    env: TeamVectorEnv

    def __init__(self, env: TeamVectorEnv, opponents: list[Policy], view: View, num_steps: int):
        if env.num_envs % len(opponents):
            raise ValueError(f"{env.num_envs} arenas do not split evenly between {len(opponents)} runs")
        self.runs, self.arenas, self.team_size = len(opponents), env.num_envs // len(opponents), env.team_size
        self.env, self.view, self.num_steps = env, view, num_steps
        self.opponents = PolicyBlocks(opponents, self.arenas * self.team_size)
        self.seat, self.other = 0, 1
        self.obs = env.reset()[0]
        self.opponents.reset(np.ones(env.num_envs * self.team_size, dtype=bool))

    @torch.no_grad()
    def collect(self, actor: StackedActor, axis: RunAxis) -> Rollout:
        """A rollout of every run that ``axis`` holds active, as :meth:`RolloutCollector.collect`."""
        R, T, N, n = self.runs, self.num_steps, self.arenas, self.team_size
        C, dim = N * n, actor.net.in_dim
        buffer = RolloutBuffer(R, T, C, dim, actor.act_dim)
        episodes = np.zeros((R, T), dtype=np.int64)
        joint = np.zeros((R * N, 2 * n, actor.act_dim), dtype=np.float32)
        team_actions = joint.reshape(R, N, 2 * n, -1)
        runs = np.flatnonzero(axis.active.numpy())
        for t in range(T):
            buffer.obs[runs, t] = with_index(self.obs[:, :n]).reshape(R, C, dim)[runs]
            action, logprob = actor.sample(torch.from_numpy(buffer.obs[:, t]), axis.generators)
            buffer.actions[:, t], buffer.logprobs[:, t] = action, logprob
            team_actions[runs, :, :n] = action.numpy().reshape(R, N, n, -1)[runs]
            opponent_rows = self.view(self.obs[:, n:]).reshape(R * C, -1)
            joint[:, n:] = self.opponents(opponent_rows, runs).reshape(R * N, n, -1)
            self.obs, reward, ended_by_hit, timed_out, info = self.env.step(joint)
            absorbed = ~info["active"][:, :n]  # out of play since an earlier step: docs/model.md §5.8
            buffer.rewards[runs, t] = reward[:, :n].reshape(R, C)[runs]
            buffer.terminated[runs, t] = (ended_by_hit[:, :n] | absorbed).reshape(R, C)[runs]
            buffer.truncated[runs, t] = timed_out[:, :n].reshape(R, C)[runs]
            buffer.next_obs[runs, t] = with_index(info["final_observation"][:, :n]).reshape(R, C, dim)[runs]
            done = info["episode_end"]
            episodes[runs, t] = done.reshape(R, N)[runs].sum(axis=1)
            if done.any():
                buffer.add_episodes(runs, done.reshape(R, N), info["outcome"][:, 0].reshape(R, N),
                                    info["episode_length"].reshape(R, N))
                self.opponents.reset(np.repeat(done, n))
        return buffer.rollout(episodes, columns_per_arena=n)


# --- evaluation -----------------------------------------------------------------------------------

class TeamPolicy:
    """A policy over rows playing a whole team: team observations (m, n, obs_dim) -> actions (m, n, ACT_DIM),
    member k of arena i on row n i + k of ``view``'s output; ``reset(done)`` per arena (m,)."""

    def __init__(self, policy: Policy, view: View, team_size: int):
        self.policy, self.view, self.team_size = policy, view, team_size

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        rows = self.view(obs)
        return self.policy(rows.reshape(-1, rows.shape[-1])).reshape(*obs.shape[:2], ACT_DIM)

    def reset(self, done: np.ndarray) -> None:
        reset_policy(self.policy, np.repeat(done, self.team_size))


def play_team_episodes(team_a: TeamPolicy, team_b: TeamPolicy, episodes: int, seed: list[int], team_size: int,
                       config: DuelConfig, gamma: float = 1.0) -> MatchResult:
    """One episode in each of ``episodes`` team arenas, arena i seeded ``seed[i]``, team a against team b, as
    :func:`duel2d.match.play_episodes` plays duels; ``outcome`` is team a's and ``discounted_return`` the mean
    over its members of ``sum_t gamma^t r_t`` (docs/model.md §5.8)."""
    n = team_size
    env = TeamVectorEnv(episodes, n, config, seed=seed)
    obs, _ = env.reset()
    running = np.ones(episodes, dtype=bool)
    team_a.reset(running)
    team_b.reset(running)
    joint = np.empty((episodes, 2 * n, ACT_DIM), dtype=np.float32)
    outcome = np.zeros(episodes, dtype=np.int8)
    length = np.zeros(episodes, dtype=np.int64)
    returns, discount = np.zeros(episodes), np.ones(episodes)
    while running.any():
        joint[:, :n], joint[:, n:] = team_a(obs[:, :n]), team_b(obs[:, n:])
        obs, reward, _, _, info = env.step(joint)
        returns += np.where(running, discount * reward[:, :n].mean(axis=1), 0.0)
        discount *= gamma
        done = info["episode_end"]
        finished = done & running
        outcome[finished] = info["outcome"][finished, 0]
        length[finished] = info["episode_length"][finished]
        running &= ~done
        team_a.reset(done)
        team_b.reset(done)
    return MatchResult(outcome, length, returns)


def evaluate_team_together(requests: list[tuple[Actor, int]], make_opponent: TeamOpponent, hp: TrainConfig,
                           team_size: int, duel_config: DuelConfig) -> list[dict[str, float]]:
    """Team evaluations ``(actor, index)`` in one batch, each exactly as alone (docs/model.md §5.8; the duel's are
    agents/evaluation.py's)."""
    m, n = hp.eval_episodes, team_size
    egos = PolicyBlocks([ActorPolicy(actor, deterministic=hp.eval_deterministic,
                                     seed=derive_seed(hp.eval_seed, index, 2)) for actor, index in requests], m * n)
    opponents = PolicyBlocks([make_opponent(derive_seed(hp.eval_seed, index, 1)) for _, index in requests], m * n)
    seeds = [hp.eval_seed + m * index + i for _, index in requests for i in range(m)]
    played = play_team_episodes(TeamPolicy(egos, with_index, n), TeamPolicy(opponents, make_opponent.view, n),
                                len(seeds), seeds, n, duel_config, hp.gamma)
    rows = []
    for j in range(len(requests)):
        block = slice(j * m, (j + 1) * m)
        result = MatchResult(played.outcome[block], played.length[block], played.discounted_return[block])
        rows.append({"win_rate": result.win_rate, "loss_rate": result.loss_rate, "draw_rate": result.draw_rate,
                     "j_hat": float(result.discounted_return.mean())})
    return rows


# --- the cohort -----------------------------------------------------------------------------------

class TeamCohort(Cohort):
    """R team runs of one method and config, as :class:`agents.cohort.Cohort` trains duels (team a learns)."""

    hp: TeamTrainConfig
    make_opponent: TeamOpponent

    def __init__(self, runs: list[RunSpec], hp: TrainConfig, method_cfg: TomlConfig | None, duel_config: DuelConfig,
                 make_opponent: Callable[[int], Policy] | None = None):
        if not isinstance(hp, TeamTrainConfig):
            raise TypeError("a team cohort trains under a TeamTrainConfig")
        if make_opponent is not None and not isinstance(make_opponent, TeamOpponent):
            raise TypeError("a team cohort's opponent is a TeamOpponent (agents.teams.team_opponent_factory)")
        if any(run.seat != "a" for run in runs):
            raise TrainError("a team run trains team a")
        team_method(runs[0].method)
        super().__init__(runs, hp, method_cfg, duel_config, make_opponent)

    @staticmethod
    def opponent_factory(spec: str, hp: TrainConfig, duel_config: DuelConfig) -> TeamOpponent:
        assert isinstance(hp, TeamTrainConfig)
        return team_opponent_factory(spec, hp.team_size, duel_config)

    def new_learner(self, method: str, method_cfg: TomlConfig | None) -> Learner[Any]:
        return team_method(method)(self.hp, method_cfg, self.axis, self.duel_config)

    def new_collector(self) -> TeamRolloutCollector:
        hp = self.hp
        env = TeamVectorEnv(len(self.runs) * hp.num_envs, hp.team_size, self.duel_config, seed=self.arena_seeds())
        opponents = [self.make_opponent(derive_seed(run.seed, 1)) for run in self.runs]
        return TeamRolloutCollector(env, opponents, self.make_opponent.view, hp.num_steps)

    def evaluate(self, requests: list[tuple[Actor, int]]) -> list[Row]:
        return evaluate_team_together(requests, self.make_opponent, self.hp, self.hp.team_size, self.duel_config)
