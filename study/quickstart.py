"""``duel2d-league quickstart``: the whole pipeline at a small budget, in about a minute.

A short opponent curriculum (stages of 300, 300 and 3 x 100 episodes), a sweep of ``ppo``
and ``vbrs`` over 2 seeds x 200 episodes against the opponent it made, then the report.
The same steps at full size are ``train-opponent``, ``sweep --preset paper`` and ``report``.
Measured on an idle 2-core machine: 1 min 03 s (2 min 03 s with set-up).
"""

from __future__ import annotations

import sys
from pathlib import Path

from agents.cli import seed_arg
from agents.rundir import RunDirError
from agents.train import TrainError
from league.curriculum import LeagueConfig, train_league
from study.grid import SweepError, make_grid
from study.report import write_report
from study.report.load import StudyError
from study.sweep import run_sweep, summarize
from tomlconfig import ConfigError

QUICK_LEAGUE = {"stage1_episodes": 300, "stage2_episodes": 300, "selfplay_episodes": 100, "iterations": 3}
QUICK_SWEEP = {"methods": ["ppo", "vbrs"], "seeds": [0, 1], "episodes": 200}


def add_quickstart_parser(subparsers) -> None:
    parser = subparsers.add_parser("quickstart", help="league, sweep and report at a small budget (about a minute)",
                                   description=" ".join(__doc__.split("\n\n")[:2]))
    parser.add_argument("--out", default="runs/quickstart", help="output directory (default runs/quickstart)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of the league (default 0)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(handler=run_quickstart)


def run_quickstart(args) -> int:
    out = Path(args.out)
    defaults = LeagueConfig.from_toml(None)
    league = LeagueConfig(defaults.curriculum.replace(**QUICK_LEAGUE), defaults.train)
    try:
        print(f"quickstart: the opponent league -> {out / 'league'}", flush=True)
        opponent = train_league(league, args.seed, out / "league", quiet=args.quiet)
        print(f"quickstart: the study of {', '.join(QUICK_SWEEP['methods'])} against {opponent} -> {out / 'study'}",
              flush=True)
        grid = make_grid("quick", opponent=str(opponent), **QUICK_SWEEP)
        code = summarize(run_sweep(grid, out / "study", quiet=args.quiet), len(grid.groups) * len(grid.seeds),
                         out / "study", hint=False)   # the report is its next step, and it runs it
        if code:
            return code
        write_report(out / "study")
    except (ConfigError, TrainError, RunDirError, SweepError, StudyError) as err:
        print(f"duel2d-league quickstart: error: {err}", file=sys.stderr)
        return 2
    print(f"report: {out / 'study' / 'REPORT.md'}")
    return 0
