"""duel2d-league: train duel agents, build the opponent league and run the VBRS study.

The command line sits at the top of the layers, duel2d <- agents <- league <- study, and is the
one place that parses arguments: the modules below it expose plain functions and configs, and
each subcommand group here (study.cli.ego, study.cli.league, study.cli.study, study.cli.report)
registers its parsers with an ``add_*_parser(subparsers)`` function. Options that set a config
field are made from it (study.cli.options). This module knows them all, hands
the trainer the one thing the lower layer must not import: the loader of opponent files
(league.policy), and is the one error boundary (:func:`run_command`): a handler raises, and an
error of :func:`user_errors` (input a command cannot use) becomes one line on stderr and exit
code 2, while any other exception keeps its traceback (a bug, not the user's input). A Ctrl-C
becomes one line and exit code 130, from the first second on: this module imports the layers
(torch among them, seconds of start-up) only inside :func:`main`'s boundary, never when the
``duel2d-league`` script imports it.
"""

from __future__ import annotations

import argparse
import sys

PROG = "duel2d-league"


def build_parser() -> argparse.ArgumentParser:
    from league.policy import load_opponent
    from study.cli.ego import add_train_ego_parser
    from study.cli.league import add_mix_parser, add_play_parser, add_tournament_parser, add_train_opponent_parser
    from study.cli.report import add_gifs_parser, add_report_parser
    from study.cli.study import (
        add_compare_parser,
        add_crossplay_parser,
        add_paired_parser,
        add_quickstart_parser,
        add_sweep_parser,
    )

    parser = argparse.ArgumentParser(prog=PROG, description=(__doc__ or "").split("\n\n")[0])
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
    add_paired_parser(subparsers)
    add_crossplay_parser(subparsers)
    return parser


def user_errors() -> tuple[type[Exception], ...]:
    """What the layers below refuse as input they cannot use: a config, run, opponent file, grid, study or
    field (FileNotFoundError: a path given that is not there)."""
    from agents.methods import TrainError
    from agents.run.storage import RunDirError
    from league.play import PlayError
    from league.policy import OpponentFileError
    from study.crossplay import CrossplayError
    from study.grid import SweepError
    from study.studydir import StudyError
    from tomlconfig import ConfigError

    return (ConfigError, TrainError, RunDirError, OpponentFileError, PlayError, SweepError, StudyError,
            CrossplayError, FileNotFoundError)


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    try:
        parser = build_parser()  # imports every layer: the seconds of start-up in which a Ctrl-C is likeliest
    except KeyboardInterrupt:
        return interrupted(next((word for word in words if not word.startswith("-")), None))
    return run_command(parser.parse_args(argv))


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed subcommand (its ``handler``) inside the error boundary; its exit code."""
    errors = user_errors()
    try:
        return args.handler(args)
    except errors as err:
        print(f"{PROG} {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(args.command)


def interrupted(command: str | None) -> int:
    """Ctrl-C's one line, and its exit code. Every long command checkpoints, so that stopping loses at most
    the step under way; ``command`` is None where it was not yet known."""
    print(f"{PROG}{'' if command is None else ' ' + command}: interrupted; rerun the same command to resume",
          file=sys.stderr)
    return 130
