"""``duel2d-league quickstart``: the whole pipeline at a small budget, in about 1.5 minutes.

A short opponent curriculum (stages of 300, 300 and 3 x 100 episodes), a sweep of ``ppo``
and ``vbrs`` over 2 seeds x 200 episodes against the opponent it made, then the report.
The same steps at full size are ``train-opponent``, ``sweep --preset paper`` and ``report``.
About 1.5 minutes on an idle 2-core machine, measured as CPU time on a busy one (two training
jobs on its 2 cores): 2 min 05 s in all its processes, 1 min 37 s of it one after the other (the
league and the report in the command's own process, then the longer of the sweep's two cohorts,
which run side by side).
"""

from __future__ import annotations

from pathlib import Path

from duel2d.physics import DuelConfig
from league.config import LeagueConfig
from league.curriculum import train_league
from study.grid import make_grid
from study.report import write_report
from study.sweep import run_sweep, summarize

QUICK_LEAGUE = {"stage1_episodes": 300, "stage2_episodes": 300, "selfplay_episodes": 100, "iterations": 3}
QUICK_METHODS, QUICK_SEEDS, QUICK_EPISODES = ["ppo", "vbrs"], [0, 1], 200


def quickstart(out: Path, seed: int, *, quiet: bool = False) -> int:
    """The league (seed ``seed``), the sweep and the report into ``out``, each step named on stdout; returns
    the sweep's exit status (study.sweep.summarize), and writes the report only where it is 0. ConfigError,
    TrainError, RunDirError, SweepError or StudyError for a step that cannot run."""
    defaults = LeagueConfig.from_toml(None)
    league = LeagueConfig(defaults.curriculum.replace(**QUICK_LEAGUE), defaults.train)
    print(f"quickstart: the opponent league -> {out / 'league'}", flush=True)
    opponent = train_league(league, seed, out / "league", duel_config=DuelConfig(), quiet=quiet)
    print(f"quickstart: the study of {', '.join(QUICK_METHODS)} against {opponent} -> {out / 'study'}", flush=True)
    grid = make_grid("quick", opponent=str(opponent), methods=QUICK_METHODS, seeds=QUICK_SEEDS,
                     episodes=QUICK_EPISODES)
    code = summarize(run_sweep(grid, out / "study", quiet=quiet), len(grid.groups) * len(grid.seeds),
                     out / "study", hint=False)   # the report is its next step, and it runs it
    if code:
        return code
    write_report(out / "study")
    print(f"report: {out / 'study' / 'REPORT.md'}")
    return 0
