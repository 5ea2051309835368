"""``duel2d-league report STUDY``: Tables 2 and 3 and the figures of docs/model.md §4, from a sweep's runs;
``duel2d-league gifs STUDY``: a GIF of each method's final policy, which the report links.

The report's subcommands (study.report and study.watch do the work): ``report`` writes REPORT.md and
its figures into the study directory and says what it wrote and which damaged runs ``--skip-damaged`` left out.
"""

from __future__ import annotations

import argparse
import sys

from study import stats, watch
from study.cli.options import count, seed_arg, seed_option
from study.report.markdown import REPORT_FILE, write_report
from study.studydir import damaged_runs
from study.text import plural


def add_report_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``report`` on the main parser's subparsers."""
    parser = subparsers.add_parser("report", help="write REPORT.md (Tables 2, 3) and figures of a study",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("study", metavar="STUDY", help="the study directory (the --out of duel2d-league sweep)")
    parser.add_argument("--last", type=count(1), default=stats.FINAL_POINTS,
                        help=f"evaluation points averaged into a run's final win rate (default "
                             f"{stats.FINAL_POINTS}, docs/model.md §4)")
    parser.add_argument("--skip-damaged", action="store_true",
                        help="leave damaged runs out of the report, which names them (default: refuse the study)")
    parser.set_defaults(handler=run_report_command)
    return parser


def run_report_command(args: argparse.Namespace) -> int:
    data = write_report(args.study, args.last, args.skip_damaged)
    study = data["study"]
    for name, note in damaged_runs(study):
        print(f"duel2d-league report: left out, damaged: {name}: {note}", file=sys.stderr)
    finished = sum(len(study.finished(g)) for g in study.groups)
    print(f"report: wrote {study.root / REPORT_FILE} and {plural(len(data['figures']), 'figure')} "
          f"({plural(finished, 'finished run')} of {plural(len(study.groups), 'method')})")
    return 0


def add_gifs_parser(subparsers) -> None:
    """Register ``gifs`` on the main parser's subparsers."""
    parser = subparsers.add_parser("gifs", help="a GIF of each method's final policy against the study's opponent",
                                   description=(watch.__doc__ or "").split("\n\n")[0])
    parser.add_argument("study", metavar="STUDY", help="the study directory (the --out of duel2d-league sweep)")
    seed_option(parser, "whose run of each method plays: its seed")
    parser.add_argument("--episodes", type=count(1), default=2,
                        help="episodes per GIF (default 2; one is about 0.8 MB)")
    parser.add_argument("--env-seed", type=seed_arg, default=0, help="env seed of the first episode (default 0)")
    parser.set_defaults(handler=run_gifs_command)


def run_gifs_command(args: argparse.Namespace) -> int:
    def tell(group: str, result) -> None:
        tally = f"{result.tally['win']} won, {result.tally['lose']} lost, {result.tally['draw']} drawn"
        print(f"gifs: {group}: {tally} -> {result.gif}", flush=True)

    written = watch.write_gifs(args.study, seed=args.seed, episodes=args.episodes, env_seed=args.env_seed,
                               on_gif=tell)
    print(f"gifs: wrote {plural(len(written), 'GIF')}; duel2d-league report {args.study} links them")
    return 0
