"""``duel2d-league train-ego``: train an ego learner against a frozen opponent (agents.train.train_ego)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from agents.config import TeamTrainConfig, TrainConfig
from agents.methods import METHODS, EgoConfig, RunSpec
from agents.opponents import OpponentLoader, opponent_factory
from agents.rollout import Policy
from agents.run.record import RunRecord
from agents.run.rundir import RunDir
from agents.teams import team_method, team_opponent_factory
from agents.train import train_ego
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED
from study.cli.options import config_option, seed_option
from tomlconfig import ConfigError

DESCRIPTION = f"""Train seat a with one of the learners of docs/model.md §2 against a frozen opponent in
seat b, evaluating every {TrainConfig().eval_every} training episodes (docs/model.md §4; the config's eval_every).
Writes config.toml, eval.csv, train.csv and checkpoint.pt into --out; rerunning the same command resumes
from the checkpoint. With --env teams it trains team a of the team duels instead (docs/model.md §5.8)."""


def add_train_ego_parser(subparsers, load_opponent_file: OpponentLoader | None = None) -> argparse.ArgumentParser:
    """Register ``train-ego``; ``load_opponent_file(path, seed)`` reads ``--opponent PATH`` (without it,
    only scripted opponents)."""
    parser = subparsers.add_parser("train-ego", help="train an ego learner against a frozen opponent",
                                   description=DESCRIPTION)
    config_option(parser, RunSpec, "method", required=True,
                  help="the learner: " + "; ".join(f"{name}: {m.description}" for name, m in METHODS.items()))
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="a scripted opponent (duel2d.scripted), an opponent file, or a train-ego run "
                             "directory (its trained actor)")
    seed_option(parser)
    hp = TrainConfig()
    config_option(parser, RunSpec, "episodes", help="training episodes, docs/model.md §2.6",
                  note=f"; training stops after the rollout ({hp.num_envs} x {hp.num_steps} "
                       "steps by default) in which the count reaches this, so a run trains up to a rollout's "
                       "worth more, but evaluates only up to this count")
    parser.add_argument("--config", default=None, metavar="TOML",
                        help="hyperparameters: a TOML file, every key optional (default: the built-in values, "
                             "those of the source repository's configs/ego.toml; configs/ is not installed with "
                             "the package)")
    parser.add_argument("--out", required=True, metavar="DIR", help="run directory")
    config_option(parser, TrainConfig, "actor", override="the config's 'actor'")
    parser.add_argument("--env", choices=("duel", "teams"), default="duel",
                        help="the game: duel2d's duel, or its team duels (duel2d.teams_v0), team a trained with one "
                             "shared actor against a frozen team b: a 1v1 opponent lifted onto each member, or a "
                             "team run directory; docs/model.md §5.8 (default duel)")
    config_option(parser, TeamTrainConfig, "team_size", type=int, override=str(TeamTrainConfig().team_size),
                  show_built_in=False, note=", with --env teams")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", metavar="DIR", default=None,
                        help="also write the scalars for TensorBoard into DIR (needs tensorboard)")
    parser.set_defaults(handler=lambda args: run_train_ego(args, load_opponent_file))
    return parser


def run_train_ego(args: argparse.Namespace, load_opponent_file: OpponentLoader | None) -> int:
    teams = args.env == "teams"
    config = EgoConfig.from_toml(args.config, TeamTrainConfig if teams else TrainConfig)  # a team run's config too
    hp = config.train if args.actor is None else config.train.replace(actor=args.actor)
    run = RunSpec(method=args.method, opponent=args.opponent, seed=args.seed, episodes=args.episodes)
    arena = DuelConfig()  # train-ego trains in configs/duel2d.toml's arena (a sweep takes --env-config)
    if teams:
        team_method(args.method)
        assert isinstance(hp, TeamTrainConfig), "read with the team's keys"
        if args.team_size is not None:
            hp = hp.replace(team_size=args.team_size)
        make_opponent: Callable[[int], Policy] = team_opponent_factory(args.opponent, hp.team_size, arena,
                                                                       load_file=load_opponent_file)
    elif args.team_size is not None:
        raise ConfigError("--team-size: only with --env teams")
    else:
        make_opponent = opponent_factory(args.opponent, arena, load_file=load_opponent_file)
    trainer = train_ego(RunRecord(run, hp, config.method_config(args.method), arena), args.out, quiet=args.quiet,
                        tensorboard=args.tensorboard, make_opponent=make_opponent)
    last = RunDir(args.out).read_eval()
    print(f"train-ego: {args.method} vs {args.opponent}, seed {args.seed}: {trainer.episodes} episodes, "
          f"{trainer.env_steps} steps; last evaluation (episode {last['episode'][-1]:.0f}): win rate "
          f"{last['win_rate'][-1]:.2f}, loss {last['loss_rate'][-1]:.2f}, draw {last['draw_rate'][-1]:.2f} -> "
          f"{args.out}")
    return 0
