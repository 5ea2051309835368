"""``duel2d-league compare A B``: two studies of the same grid, run against each other seed by seed.

For every method that both studies finished, and each seed that both have: the final win
rate (mean of the last 10 evaluation points, docs/model.md §4), the mean win rate over the
whole run (the area under the win-rate curve), the final draw rate and the final J_hat
(the preset reward's discounted return, comparable only between studies of one reward),
with the mean difference B - A, a two-sided Wilcoxon signed-rank test and Cohen's d_z
(study/stats.py).
``--episodes N`` compares the evaluations up to episode N only, so that a long study can
be set against a shorter one over the shorter one's span (a run's first N episodes do not
depend on how long it goes on). It answers questions such as "does bf16 change the
results?" (README, "Precision"), and prints a markdown table.
"""

from __future__ import annotations

import sys

import numpy as np

from agents.cli import count
from study import stats
from study.report import StudyError, load_study

MEASURES = (("final win rate", "win_rate", stats.final_value), ("mean win rate over the run", "win_rate", np.mean),
            ("final draw rate", "draw_rate", stats.final_value), ("final J_hat", "j_hat", stats.final_value))


def compare(a: str, b: str, episodes: int | None = None) -> str:
    """The markdown table of :mod:`study.compare` for studies ``a`` and ``b``, up to ``episodes``."""
    first, second = load_study(a), load_study(b)
    span = "" if episodes is None else f"; evaluations up to episode {episodes:,}"
    lines = [f"Paired by seed: A = `{a}`, B = `{b}`; difference B - A; Wilcoxon two-sided{span}.", "",
             "| method | measure | pairs | mean A | mean B | mean difference | p | d_z |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for group in [g for g in first.groups if g in second.groups]:
        runs_a, runs_b = first.finished(group), second.finished(group)
        seeds = sorted(set(runs_a) & set(runs_b))
        if not seeds:
            continue
        for name, column, measure in MEASURES:
            va = [float(measure(_upto(runs_a[s].columns, column, episodes))) for s in seeds]
            vb = [float(measure(_upto(runs_b[s].columns, column, episodes))) for s in seeds]
            test = stats.paired_test(vb, va)
            p = f"{test.p_value:.4g}" if test.reason is None else f"n/a ({test.reason})"
            lines.append(f"| `{group}` | {name} | {len(seeds)} | {np.mean(va):.3f} | {np.mean(vb):.3f} | "
                         f"{test.mean_diff:+.3f} | {p} | {stats.format_dz(test)} |")
    return "\n".join(lines)


def _upto(columns: dict[str, np.ndarray], column: str, episodes: int | None) -> np.ndarray:
    values = columns[column]
    return values if episodes is None else values[columns["episode"] <= episodes]


def add_compare_parser(subparsers) -> None:
    parser = subparsers.add_parser("compare", help="two studies of one grid against each other, seed by seed",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("a", metavar="STUDY_A", help="a study directory (the baseline)")
    parser.add_argument("b", metavar="STUDY_B", help="a study directory of the same methods and seeds")
    parser.add_argument("--episodes", type=count(1), default=None, metavar="N",
                        help="compare the evaluations up to episode N only (default: all)")
    parser.set_defaults(handler=run_compare)


def run_compare(args) -> int:
    try:
        print(compare(args.a, args.b, args.episodes))
    except StudyError as err:
        print(f"duel2d-league compare: error: {err}", file=sys.stderr)
        return 2
    return 0
