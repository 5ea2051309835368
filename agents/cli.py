"""``duel2d-league train-ego``: train an ego learner against a frozen opponent (agents/train.py)."""

from __future__ import annotations

import argparse
import sys

from agents.config import ACTORS, METHODS, EgoConfig, RunSpec
from duel2d.config import ConfigError
from duel2d.scripted import SCRIPTED

DESCRIPTION = """Train seat a with one of the learners of SPEC §2 against a frozen opponent in seat b,
evaluating every 50 training episodes (SPEC §4). Writes config.toml, eval.csv, train.csv and
checkpoint.pt into --out; rerunning the same command resumes from the checkpoint."""


def _count(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    return parse


def add_train_ego_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``train-ego`` on the main parser's subparsers."""
    parser = subparsers.add_parser("train-ego", help="train an ego learner against a frozen opponent",
                                   description=DESCRIPTION)
    parser.add_argument("--method", required=True, choices=METHODS, help="the learner")
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="a scripted opponent (duel2d.scripted) or an opponent policy file")
    parser.add_argument("--seed", type=_count(0), default=0, help="training seed (default 0)")
    parser.add_argument("--episodes", type=_count(1), default=20_000,
                        help="training episodes (default 20000, SPEC §2.6)")
    parser.add_argument("--config", default=None, metavar="TOML",
                        help="hyperparameters, e.g. configs/ego.toml (default: its values, built in)")
    parser.add_argument("--out", required=True, metavar="DIR", help="run directory")
    parser.add_argument("--actor", choices=ACTORS, default=None,
                        help="actor update; overrides the config's 'actor' (default ppo)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", metavar="DIR", default=None,
                        help="also write the scalars for TensorBoard into DIR (needs tensorboard)")
    parser.set_defaults(handler=run_train_ego)
    return parser


def run_train_ego(args: argparse.Namespace) -> int:
    from agents.train import TrainError, opponent_factory, train_ego
    try:
        config = EgoConfig.from_toml(args.config)
        hp = config.train if args.actor is None else config.train.replace(actor=args.actor)
        run = RunSpec(method=args.method, opponent=args.opponent, seed=args.seed, episodes=args.episodes)
        make_opponent = opponent_factory(args.opponent)
        train_ego(run, hp, config.method_config(args.method), args.out, quiet=args.quiet,
                  tensorboard=args.tensorboard, make_opponent=make_opponent)
    except (ConfigError, TrainError) as err:
        print(f"duel2d-league train-ego: error: {err}", file=sys.stderr)
        return 2
    return 0

