"""duel2d-league: train duel agents, build the opponent league and run the VBRS study.

The command line sits at the top of the layers, duel2d <- agents <- league <- study, and is the
one place that parses arguments: the modules below it expose plain functions and configs, and
each subcommand group here (study.cli.ego, study.cli.league, study.cli.study, study.cli.report)
registers its parsers with an ``add_*_parser(subparsers)`` function. Options that set a config
field are made from it (study.cli.options). This module knows them all, and hands
the trainer the one thing the lower layer must not import: the loader of opponent files
(league.policy).
"""

from __future__ import annotations

import argparse
import sys

from league.policy import load_opponent
from study.cli.ego import add_train_ego_parser
from study.cli.league import add_mix_parser, add_play_parser, add_tournament_parser, add_train_opponent_parser
from study.cli.report import add_gifs_parser, add_report_parser
from study.cli.study import add_compare_parser, add_crossplay_parser, add_quickstart_parser, add_sweep_parser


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
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt:  # every long command checkpoints: stopping loses at most the step under way
        print(f"duel2d-league {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
