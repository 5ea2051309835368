"""Duels between scripted or trained policies (opponent files, run directories): played, tallied, and
recorded as a GIF (``duel2d-league play``); with a team run on either side, team duels (duel2d.teams_v0)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import torch

from agents.methods import SEED_MAX, TrainError
from agents.rollout import Policy
from agents.run.storage import RunDirError, writable_file
from agents.teams import TeamPolicy, team_opponent_factory, team_size_of_run
from duel2d import duel_v0, save_gif, teams_v0
from duel2d.duel_v0 import DuelEnv
from duel2d.match import reset_policy
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy
from league.policy import OpponentFileError, load_opponent, load_opponent_policy


class PlayError(ValueError):
    """A policy, count, seed or GIF path that :func:`play` cannot use."""


@dataclass(frozen=True)
class PlayResult:
    tally: Counter[str]   # seat a's outcomes: "win", "lose" and "draw"
    gif: Path | None      # the GIF written, if one was asked for


def check_gif_path(path: Path) -> None:
    """Refuse a GIF path that could not be written, before any episode is played."""
    if path.suffix.lower() != ".gif":
        raise PlayError(f"--gif {path}: the file name must end in .gif")
    try:
        writable_file(path)
    except RunDirError as err:
        raise PlayError(f"--gif {path}: {err}") from None


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """torch on ``count`` threads for the block, the count it had restored after. Playing runs on one, as a
    training run does (TrainConfig.torch_threads): a policy's small network on a batch of a few observations
    runs fastest so, and on a busy machine further threads only wait for a core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def seat_policy(name: str, seed: int, arena: DuelConfig):
    """A scripted policy by name, an opponent file (a mixture too) or a run directory (league.policy), in ``arena``."""
    if name in SCRIPTED:
        return make_policy(name, seed, arena)
    if not Path(name).exists():
        raise PlayError(f"unknown policy {name!r}: neither one of {', '.join(SCRIPTED)} nor a file or run directory")
    try:
        return load_opponent_policy(name, seed=seed, env_config=arena)
    except OpponentFileError as err:
        raise PlayError(str(err)) from None


def team_size_of(policy_a: str, policy_b: str) -> int | None:
    """The team size of the team runs among the two policies (None: a duel); PlayError for two sizes."""
    sizes = {size for name in (policy_a, policy_b) if Path(name).is_dir() and (size := team_size_of_run(name))}
    if len(sizes) > 1:
        raise PlayError(f"{policy_a} and {policy_b}: team runs of different team sizes "
                        f"({', '.join(map(str, sorted(sizes)))})")
    return sizes.pop() if sizes else None


def team_seat_policy(name: str, seed: int, team_size: int, arena: DuelConfig) -> TeamPolicy:
    """A whole team's policy: a team run's actor, or any policy of :func:`seat_policy` lifted onto each member
    (agents.teams.team_opponent_factory, as training lifts its opponent)."""
    if name not in SCRIPTED and not Path(name).exists():
        seat_policy(name, seed, arena)  # the duel's refusal of an unknown name
    try:
        team = team_opponent_factory(name, team_size, arena, load_file=load_opponent)
        return TeamPolicy(team(seed), team.view, team_size)
    except TrainError as err:
        raise PlayError(str(err)) from None


def play(policy_a: str, policy_b: str, *, arena: DuelConfig, episodes: int, seed: int, gif: Path | None = None,
         on_episode: Callable[[int, str, int], None] | None = None) -> PlayResult:
    """Play ``episodes`` episodes of ``policy_a`` in seat a against ``policy_b`` in seat b (each a name of
    :func:`seat_policy`) in ``arena``, episode i from env seed ``seed + i``, the policies seeded ``seed`` and
    ``seed + 1``; ``on_episode(i, outcome, steps)`` after each, with seat a's outcome. With ``gif``, also write the
    episodes there. PlayError, before any episode, for input it cannot use."""
    if episodes < 1:
        raise PlayError(f"episodes: must be at least 1, got {episodes}")
    if not 0 <= seed <= SEED_MAX:
        raise PlayError(f"seed: a seed must be in [0, {SEED_MAX}] (32 bits), got {seed}")
    if gif is not None:
        check_gif_path(gif)
    render_mode = "rgb_array" if gif else None
    team_size = team_size_of(policy_a, policy_b)
    if team_size is None:
        policies = {"a": seat_policy(policy_a, seed, arena), "b": seat_policy(policy_b, seed + 1, arena)}
        env = duel_v0.parallel_env(render_mode=render_mode, config=arena)

        def act(observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {agent: policies[agent](observations[agent][None])[0] for agent in env.agents}
        return tally_episodes(env, list(policies.values()), act, "a", episodes=episodes, seed=seed, gif=gif,
                             on_episode=on_episode)
    teams = {side: team_seat_policy(name, seed + k, team_size, arena)
             for k, (side, name) in enumerate((("a", policy_a), ("b", policy_b)))}
    env = teams_v0.parallel_env(team_size=team_size, render_mode=render_mode, config=arena)
    members = {side: [f"{side}_{k}" for k in range(team_size)] for side in teams}
    blank = np.zeros(env.observation_space("a_0").shape, dtype=np.float32)

    def act_teams(observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Each team's rows in member order, an eliminated member's zeros (its action is not asked for)."""
        actions: dict[str, np.ndarray] = {}
        for side, team in teams.items():
            rows = np.stack([observations.get(agent, blank) for agent in members[side]])[None]
            actions.update(zip(members[side], team(rows)[0]))
        return {agent: actions[agent] for agent in env.agents}
    return tally_episodes(env, list(teams.values()), act_teams, "a_0", episodes=episodes, seed=seed, gif=gif,
                         on_episode=on_episode)


def tally_episodes(env: DuelEnv, policies: list[Policy],
                  act: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]], seat_a: str, *, episodes: int,
                  seed: int, gif: Path | None, on_episode: Callable[[int, str, int], None] | None) -> PlayResult:
    """The episode loop of :func:`play`: ``act`` maps the observations to the actions of the agents in play;
    the outcome tallied is ``seat_a``'s (a duel's seat a, a member of team a)."""
    tally: Counter[str] = Counter()
    frames = []
    with torch_threads(1):
        for episode in range(episodes):
            observations, _ = env.reset(seed=seed + episode)
            for policy in policies:
                reset_policy(policy, np.ones(1, dtype=bool))
            steps = 0
            while env.agents:
                if gif:
                    frames.append(env.render())
                observations, *_ = env.step(act(observations))
                steps += 1
            if gif:
                frames.append(env.render())
            assert env.last_outcome is not None, "an episode that ended has an outcome"
            outcome = env.last_outcome[seat_a]  # "win" / "lose" / "draw" (infos hold the Outcome code)
            tally[outcome] += 1
            if on_episode is not None:
                on_episode(episode, outcome, steps)
    fps = cast(int, env.metadata["render_fps"])  # the metadata dict holds values of several types
    written = None if gif is None else save_gif(frames, gif, fps=fps)
    env.close()
    return PlayResult(tally, written)
