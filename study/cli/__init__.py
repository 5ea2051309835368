"""duel2d-league: train duel agents, build the opponent league and run the VBRS study.

The command line sits at the top of the layers, duel2d <- agents <- league <- study, and is the
one place that parses arguments: the modules below it expose plain functions and configs, and
each subcommand group here (study.cli.ego, study.cli.league, study.cli.study, study.cli.report)
registers its parsers with an ``add_*_parser(subparsers)`` function. Options that set a config
field are made from it (study.cli.options). This module knows them all, hands
the trainer the one thing the lower layer must not import: the loader of opponent files
(league.policy), and is the one error boundary (:func:`run_command`): a handler raises, and an
error of :data:`USER_ERRORS` (input a command cannot use) becomes one line on stderr and exit
code 2, while any other exception keeps its traceback (a bug, not the user's input).
"""

from __future__ import annotations

import argparse
import sys

from agents.methods import TrainError
from agents.run.storage import RunDirError
from league.play import PlayError
from league.policy import OpponentFileError, load_opponent
from study.cli.ego import add_train_ego_parser
from study.cli.league import add_mix_parser, add_play_parser, add_tournament_parser, add_train_opponent_parser
from study.cli.report import add_gifs_parser, add_report_parser
from study.cli.study import add_compare_parser, add_crossplay_parser, add_quickstart_parser, add_sweep_parser
from study.crossplay import CrossplayError
from study.grid import SweepError
from study.studydir import StudyError
from tomlconfig import ConfigError

# What the layers below refuse as input they cannot use: a config, run, opponent file, grid, study or field
# (FileNotFoundError: a path given that is not there).
USER_ERRORS = (ConfigError, TrainError, RunDirError, OpponentFileError, PlayError, SweepError, StudyError,
               CrossplayError, FileNotFoundError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="duel2d-league", description=(__doc__ or "").split("\n\n")[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_quickstart_parser(subparsers)
    add_play_parser(subparsers)
    add_train_ego_parser(subparsers, load_opponent)
    add_train_opponent_parser(subparsers)
    add_tournament_parser(subparsers)
    add_mix_parser(subparsers)
    add_sweep_parser(subparsers)
    add_report_parser(subparsers)
    add_gifs_parser(subparsers)
    add_compare_parser(subparsers)
    add_crossplay_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser().parse_args(argv))


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed subcommand (its ``handler``) inside the error boundary; its exit code."""
    try:
        return args.handler(args)
    except USER_ERRORS as err:
        print(f"duel2d-league {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # every long command checkpoints: stopping loses at most the step under way
        print(f"duel2d-league {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
