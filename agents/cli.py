"""``duel2d-league train-ego``: train an ego learner against a frozen opponent (agents/train.py).

Also the argument types every subcommand shares (counts, seeds). The command line itself
is assembled in study/cli.py, which passes in the loader of opponent files (league.policy):
agents never imports the layers built on it.
"""

from __future__ import annotations

import argparse
import sys

from agents.config import ACTORS
from agents.methods import METHODS, SEED_MAX, EgoConfig, RunSpec
from agents.rundir import RunDir, RunDirError
from agents.train import OpponentLoader, TrainError, opponent_factory, train_ego
from duel2d.scripted import SCRIPTED
from tomlconfig import ConfigError

DESCRIPTION = """Train seat a with one of the learners of docs/model.md §2 against a frozen opponent in
seat b, evaluating every 50 training episodes (docs/model.md §4). Writes config.toml, eval.csv,
train.csv and checkpoint.pt into --out; rerunning the same command resumes from the checkpoint."""


def count(minimum: int):
    """An argparse type: an integer of at least ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    return parse


def seed_arg(text: str) -> int:
    """An argparse type: a seed in [0, 2^32 - 1]."""
    value = count(0)(text)
    if value > SEED_MAX:
        raise argparse.ArgumentTypeError(f"a seed must be in [0, {SEED_MAX}] (32 bits), got {value}")
    return value


def add_train_ego_parser(subparsers, load_opponent_file: OpponentLoader | None = None) -> argparse.ArgumentParser:
    """Register ``train-ego``; ``load_opponent_file(path, seed)`` reads ``--opponent PATH`` (without it,
    only scripted opponents)."""
    parser = subparsers.add_parser("train-ego", help="train an ego learner against a frozen opponent",
                                   description=DESCRIPTION)
    parser.add_argument("--method", required=True, choices=tuple(METHODS),
                        help="the learner: " + "; ".join(f"{name}: {m.description}" for name, m in METHODS.items()))
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="a scripted opponent (duel2d.scripted), an opponent file, or a train-ego run "
                             "directory (its trained actor)")
    parser.add_argument("--seed", type=seed_arg, default=0, help=f"training seed, 0 to {SEED_MAX} (default 0)")
    parser.add_argument("--episodes", type=count(1), default=20_000,
                        help="training episodes (default 20000, docs/model.md §2.6); training stops after the "
                             "rollout (16 x 256 steps) in which the count reaches this, so a run trains up to "
                             "a rollout's worth more, but evaluates only up to this count")
    parser.add_argument("--config", default=None, metavar="TOML",
                        help="hyperparameters, e.g. configs/ego.toml (default: its values, built in)")
    parser.add_argument("--out", required=True, metavar="DIR", help="run directory")
    parser.add_argument("--actor", choices=ACTORS, default=None,
                        help="actor update; overrides the config's 'actor' (default ppo)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", metavar="DIR", default=None,
                        help="also write the scalars for TensorBoard into DIR (needs tensorboard)")
    parser.set_defaults(handler=lambda args: run_train_ego(args, load_opponent_file))
    return parser


def run_train_ego(args: argparse.Namespace, load_opponent_file: OpponentLoader | None) -> int:
    try:
        config = EgoConfig.from_toml(args.config)
        hp = config.train if args.actor is None else config.train.replace(actor=args.actor)
        run = RunSpec(method=args.method, opponent=args.opponent, seed=args.seed, episodes=args.episodes)
        make_opponent = opponent_factory(args.opponent, load_file=load_opponent_file)
        trainer = train_ego(run, hp, config.method_config(args.method), args.out, quiet=args.quiet,
                            tensorboard=args.tensorboard, make_opponent=make_opponent)
        last = RunDir(args.out).read_eval()
    except (ConfigError, TrainError, RunDirError) as err:
        print(f"duel2d-league train-ego: error: {err}", file=sys.stderr)
        return 2
    print(f"train-ego: {args.method} vs {args.opponent}, seed {args.seed}: {trainer.episodes} episodes, "
          f"{trainer.env_steps} steps; last evaluation (episode {last['episode'][-1]:.0f}): win rate "
          f"{last['win_rate'][-1]:.2f}, loss {last['loss_rate'][-1]:.2f}, draw {last['draw_rate'][-1]:.2f} -> "
          f"{args.out}")
    return 0
