"""``duel2d-league report STUDY``: Tables 2 and 3 and the figures of docs/model.md §4, from a sweep's runs.

The report's subcommand (study.report makes it): it writes REPORT.md and its figures into the study directory
and says what it wrote and which damaged runs ``--skip-damaged`` left out.
"""

from __future__ import annotations

import argparse
import sys

from study import stats
from study.report.load import StudyError, damaged_runs
from study.report.markdown import REPORT_FILE, write_report
from study.report.text import plural


def add_report_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``report`` on the main parser's subparsers."""
    parser = subparsers.add_parser("report", help="write REPORT.md (Tables 2, 3) and figures of a study",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("study", metavar="STUDY", help="the study directory (the --out of duel2d-league sweep)")
    parser.add_argument("--last", type=int, default=stats.FINAL_POINTS,
                        help=f"evaluation points averaged into a run's final win rate (default "
                             f"{stats.FINAL_POINTS}, docs/model.md §4)")
    parser.add_argument("--skip-damaged", action="store_true",
                        help="leave damaged runs out of the report, which names them (default: refuse the study)")
    parser.set_defaults(handler=run_report_command)
    return parser


def run_report_command(args: argparse.Namespace) -> int:
    if args.last < 1:
        print("duel2d-league report: error: --last must be at least 1", file=sys.stderr)
        return 2
    try:
        data = write_report(args.study, args.last, args.skip_damaged)
    except StudyError as err:
        print(f"duel2d-league report: error: {err}", file=sys.stderr)
        return 2
    study = data["study"]
    for name, note in damaged_runs(study):
        print(f"duel2d-league report: left out, damaged: {name}: {note}", file=sys.stderr)
    finished = sum(len(study.finished(g)) for g in study.groups)
    print(f"report: wrote {study.root / REPORT_FILE} and {plural(len(data['figures']), 'figure')} "
          f"({plural(finished, 'finished run')} of {plural(len(study.groups), 'method')})")
    return 0
