"""duel2d-league: train duel agents, build the opponent league and run the VBRS study.

The command line sits at the top of the layers, duel2d <- agents <- league <- study: every
subcommand lives beside what it runs and registers itself with an ``add_*_parser(subparsers)``
function, and only this module knows them all. It hands the trainer the one thing the
lower layer must not import: the loader of opponent files (league.policy).
"""

from __future__ import annotations

import argparse
import sys

from agents.cli import add_train_ego_parser
from league.curriculum import add_train_opponent_parser
from league.play import add_play_parser
from league.policy import load_opponent
from league.tournament import add_tournament_parser
from study.compare import add_compare_parser
from study.crossplay import add_crossplay_parser
from study.quickstart import add_quickstart_parser
from study.report import add_report_parser
from study.sweep import add_sweep_parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="duel2d-league", description=__doc__.split("\n\n")[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_quickstart_parser(subparsers)
    add_play_parser(subparsers)
    add_train_ego_parser(subparsers, load_opponent)
    add_train_opponent_parser(subparsers)
    add_tournament_parser(subparsers)
    add_sweep_parser(subparsers)
    add_report_parser(subparsers)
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


if __name__ == "__main__":
    sys.exit(main())
