"""``duel2d-league play``: watch or tally duels between scripted (or trained) policies."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from duel2d import duel_v0, save_gif
from duel2d.scripted import SCRIPTED, make_policy


def add_play_parser(subparsers) -> None:
    parser = subparsers.add_parser("play", help="play duels between scripted policies and print the outcomes",
                                   description=__doc__)
    parser.add_argument("--episodes", type=int, default=5, help="number of episodes (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode and the policies")
    parser.add_argument("--a", dest="policy_a", default="chase", metavar="POLICY",
                        help=f"seat a's policy: one of {', '.join(SCRIPTED)} or an opponent file (default chase)")
    parser.add_argument("--b", dest="policy_b", default="random", metavar="POLICY",
                        help="seat b's policy, the same choices (default random)")
    parser.add_argument("--gif", type=Path, default=None, help="also write the episodes as an animated GIF")
    parser.set_defaults(handler=run_play)


def _policy(name: str, seed: int):
    """A scripted policy by name, or an opponent file (league.load_policy)."""
    if name in SCRIPTED:
        return make_policy(name, seed)
    if not Path(name).exists():
        raise ValueError(f"unknown policy {name!r}: neither one of {', '.join(SCRIPTED)} nor a file")
    from league.policy import load_policy
    return load_policy(name, seed=seed)


def run_play(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        print("duel2d-league play: error: --episodes must be at least 1", file=sys.stderr)
        return 2
    try:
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
