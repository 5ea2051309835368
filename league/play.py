"""``duel2d-league play``: watch or tally duels between scripted or trained policies (opponent files, run
directories)."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from agents.cli import count, seed_arg
from agents.methods import SEED_MAX
from agents.rundir import RunDirError, writable_dir
from duel2d import duel_v0, save_gif
from duel2d.scripted import SCRIPTED, make_policy


def add_play_parser(subparsers) -> None:
    parser = subparsers.add_parser("play", help="watch or tally duels between scripted or trained policies",
                                   description=__doc__)
    parser.add_argument("--episodes", type=count(1), default=5, help="number of episodes (default 5)")
    parser.add_argument("--seed", type=seed_arg, default=0,
                        help=f"seed of the first episode and of the policies, 0 to {SEED_MAX} (default 0)")
    policies = f"{', '.join(SCRIPTED)}, an opponent file, or a train-ego run directory (its final actor)"
    parser.add_argument("--a", dest="policy_a", default="chase", metavar="POLICY",
                        help=f"seat a's policy: one of {policies} (default chase)")
    parser.add_argument("--b", dest="policy_b", default="random", metavar="POLICY",
                        help="seat b's policy, the same choices (default random)")
    parser.add_argument("--gif", type=Path, default=None, metavar="PATH.gif",
                        help="also write the episodes as an animated GIF")
    parser.set_defaults(handler=run_play)


def check_gif_path(path: Path) -> None:
    """Refuse a GIF path that could not be written, before any episode is played."""
    if path.suffix.lower() != ".gif":
        raise ValueError(f"--gif {path}: the file name must end in .gif")
    if path.is_dir():
        raise ValueError(f"--gif {path}: is a directory; give a file name ending in .gif")
    try:
        writable_dir(path.parent)
    except RunDirError as err:
        raise ValueError(f"--gif {path}: {err}") from None


def _policy(name: str, seed: int):
    """A scripted policy by name, an opponent file or a run directory (league.load_policy)."""
    if name in SCRIPTED:
        return make_policy(name, seed)
    if not Path(name).exists():
        raise ValueError(f"unknown policy {name!r}: neither one of {', '.join(SCRIPTED)} nor a file or run directory")
    from league.policy import load_policy
    return load_policy(name, seed=seed)


def run_play(args: argparse.Namespace) -> int:
    try:
        if args.gif is not None:
            check_gif_path(args.gif)
        policies = {"a": _policy(args.policy_a, args.seed), "b": _policy(args.policy_b, args.seed + 1)}
    except ValueError as err:
        print(f"duel2d-league play: error: {err}", file=sys.stderr)
        return 2
    env = duel_v0.parallel_env(render_mode="rgb_array" if args.gif else None)
    outcomes, frames = Counter(), []
    for episode in range(args.episodes):
        observations, _ = env.reset(seed=args.seed + episode)
        for policy in policies.values():
            policy.reset(np.ones(1, dtype=bool))
        steps = 0
        while env.agents:
            if args.gif:
                frames.append(env.render())
            actions = {agent: policies[agent](observations[agent][None])[0] for agent in env.agents}
            observations, *_ = env.step(actions)
            steps += 1
        if args.gif:
            frames.append(env.render())
        outcome = env.last_outcome["a"]  # seat a's "win" / "lose" / "draw" (infos hold the Outcome code)
        outcomes[outcome] += 1
        print(f"episode {episode}: seat a ({args.policy_a}) {outcome} after {steps} steps")
    print(f"seat a ({args.policy_a}) vs seat b ({args.policy_b}): "
          f"{outcomes['win']} wins, {outcomes['lose']} losses, {outcomes['draw']} draws")
    if args.gif:
        print(f"wrote {save_gif(frames, args.gif, fps=env.metadata['render_fps'])}")
    env.close()
    return 0
