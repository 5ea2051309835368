"""duel2d-league: train duel agents, build the opponent league and run the VBRS study."""

from __future__ import annotations

import argparse
import sys

from agents.cli import add_train_ego_parser
from league.curriculum import add_train_opponent_parser
from league.play import add_play_parser
from league.quickstart import add_quickstart_parser
from league.report import add_report_parser
from league.sweep import add_sweep_parser
from league.tournament import add_tournament_parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="duel2d-league", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_quickstart_parser(subparsers)
    add_play_parser(subparsers)
    add_train_ego_parser(subparsers)
    add_train_opponent_parser(subparsers)
    add_tournament_parser(subparsers)
    add_sweep_parser(subparsers)
    add_report_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
