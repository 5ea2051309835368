"""``duel2d-league sweep``: run a study's grid (study/grid.py) with a backend (study/execute.py).

Rerunning the same command skips the runs that are done and intact (agents/rundir.py's
:meth:`RunDir.status`, the same test the report applies), resumes the others from their
checkpoints, and names the damaged ones without touching them; the sweep then exits 1.
Only one sweep at a time may use an OUT (``OUT/.sweep.lock``), and one process at a time a
run directory (its ``.run.lock``), so that a stray worker never writes beside another.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from agents.cli import count
from agents.methods import METHODS
from agents.progress import hms
from agents.rundir import DirLock, RunDirError, atomic_write, writable_dir
from agents.train import TrainError
from duel2d.scripted import SCRIPTED
from study.execute import LocalBackend, RayBackend, SweepOutcome, execute, run_state
from study.grid import (
    BETA_PREFIX,
    PRESETS,
    STUDY_FILE,
    Grid,
    SweepError,
    make_grid,
    merge_study,
    parse_seeds,
    render_study,
)
from study.report.text import plural

DESCRIPTION = """Run the multi-seed study of docs/model.md §4: one train-ego run per (method, seed), the seeds of
a method trained together as one cohort in one single-threaded process, into OUT/<method>/seedNN/ (the beta_max sweep of docs/model.md
§2.4 as OUT/vbrs-beta<value>/seedNN/; beta_max 0.01 is the plain vbrs run). Rerunning the same
command skips finished runs and resumes the others. Then: duel2d-league report OUT."""


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sweep`` on the main parser's subparsers."""
    presets = "; ".join(f"{name}: {p.about}" for name, p in PRESETS.items())
    parser = subparsers.add_parser("sweep", help="run the multi-seed study (every method x seed)",
                                   description=DESCRIPTION)
    parser.add_argument("--preset", choices=tuple(PRESETS), default="paper",
                        help=f"the grid (default paper; {presets})")
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="the frozen opponent of every run: a scripted name or an opponent file")
    parser.add_argument("--out", required=True, metavar="OUT", help="study directory")
    parser.add_argument("--methods", default=None, metavar="LIST",
                        help="comma-separated groups instead of the preset's: " + ", ".join(METHODS)
                             + f", {BETA_PREFIX}<beta_max>, or an ablation <method>-<key>=<value> (one key of the "
                               "method's table set, e.g. vbrs-l0=0.1); without any, no beta_max sweep")
    parser.add_argument("--seeds", type=parse_seeds, default=None, metavar="N|LIST",
                        help="a count (seeds 0..N-1) or a comma-separated list of seeds (default: the "
                             "preset's)")
    parser.add_argument("--episodes", type=count(1), default=None,
                        help="training episodes of every run (default: the preset's)")
    parser.add_argument("--config", default=None, metavar="TOML", help="hyperparameters (configs/ego.toml)")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default=None,
                        help="the networks' precision (default: the --config file's, else the preset's: paper and "
                             "hard bf16, quick fp32)")
    parser.add_argument("--env-config", default=None, metavar="TOML",
                        help="the arena (configs/duel2d.toml's keys; default: its values), e.g. "
                             "configs/misalignment-x5.toml for the reward-weight ablation")
    parser.add_argument("--cohort-size", type=count(1), default=None, metavar="R",
                        help="runs trained together as one computation (default: all the seeds of a method, one "
                             "cohort per method)")
    parser.add_argument("--workers", type=count(1), default=None,
                        help=f"cohorts at a time (default: the CPU count, {os.cpu_count()}; with --ray: the "
                             f"cluster's CPUs)")
    parser.add_argument("--ray", default=None, metavar="auto|local|ADDRESS",
                        help="run as Ray tasks: on the cluster at ADDRESS (auto: the running one) or on a "
                             "Ray started here (local); needs pip install 'duel2d-league[ray]'")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and their state, run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(handler=run_sweep_command)
    return parser


def opponent_line(grid: Grid) -> str:
    """The opponent of every run, an opponent file with the sha256 of its weights, which each run's
    config.toml records too (the report refuses to tabulate runs of two opponents together)."""
    if not grid.opponent_sha256:
        return f"sweep: opponent {grid.opponent}"
    return f"sweep: opponent {grid.opponent} (weights sha256 {grid.opponent_sha256})"


def run_sweep(grid: Grid, out: Path, *, workers: int | None = None, ray: str | None = None,
              quiet: bool = False, cohort_size: int | None = None) -> SweepOutcome:
    """Run ``grid`` into the study directory ``out``: lock it, merge and write ``study.toml``, then
    execute every run that is not done; SweepError (or RunDirError) for a request that cannot run."""
    tasks = grid.tasks(out)
    writable_dir(out)
    with DirLock(out / ".sweep.lock", f"study {out}"):
        study = merge_study(out, grid)
        states = {t.name: run_state(t) for t in tasks}
        todo = sum(s.kind in ("new", "partial") for s in states.values())
        local = workers or os.cpu_count() or 1   # a cluster (ray auto or ADDRESS) offers its own CPUs
        backend = None
        if todo and ray is not None:
            backend = RayBackend(ray, local if ray == "local" else workers)
        elif any(s.kind != "done" for s in states.values()):
            backend = LocalBackend(max(1, min(local, todo)))  # starts processes only for runs to do
        atomic_write(out / STUDY_FILE, render_study(study).encode())
        if backend is None:
            return SweepOutcome({}, [t.name for t in tasks], 0.0)
        return _with_sigterm(lambda: execute(tasks, backend, quiet=quiet, states=states, cohort_size=cohort_size))


def run_sweep_command(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
        grid = make_grid(args.preset, methods=methods, seeds=args.seeds, episodes=args.episodes,
                         opponent=args.opponent, config_path=args.config, env_config_path=args.env_config,
                         precision=args.precision)
        print(opponent_line(grid), flush=True)
        if args.dry_run:
            merge_study(out, grid)  # refuse a study of another grid here too
            tasks = grid.tasks(out)
            for task in tasks:
                state = run_state(task)
                detail = {"done": "done: skipped", "partial": f"resume at episode {state.episodes}",
                          "new": "new", "damaged": f"not run: {state.note}",
                          "other": f"refused by its worker: {state.note}"}[state.kind]
                print(f"{task.name}: {task.run.method}, {task.run.episodes} episodes, {detail}")
            print(f"sweep: {plural(len(tasks), 'run')} ({plural(len(grid.groups), 'method')} x "
                  f"{plural(len(grid.seeds), 'seed')}) -> {out}")
            return 0
        outcome = run_sweep(grid, out, workers=args.workers, ray=args.ray, quiet=args.quiet,
                            cohort_size=args.cohort_size)
    except (SweepError, RunDirError, TrainError) as err:
        print(f"duel2d-league sweep: error: {err}", file=sys.stderr)
        return 2
    return summarize(outcome, len(grid.seeds) * len(grid.groups), out)


def _with_sigterm(fn):
    """Run ``fn`` with SIGTERM turned into KeyboardInterrupt, so a terminated sweep stops its workers."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread
        return fn()
    try:
        return fn()
    finally:
        signal.signal(signal.SIGTERM, previous)


def summarize(outcome: SweepOutcome, total: int, out: Path, *, hint: bool = True) -> int:
    """Print the sweep's last line (with ``hint``, the report as the next step); its exit code."""
    trained = sum(r.status == "done" for r in outcome.results.values())
    failed = outcome.failed
    if failed:
        print(f"sweep: failed runs: {', '.join(r.name for r in failed)} (each run's traceback: its error.txt)",
              file=sys.stderr)
    line = (f"sweep: {plural(total, 'run')} in {hms(outcome.wall_s)}: {trained} trained, {len(outcome.skipped)} "
            f"skipped (already done), {len(failed)} failed")
    if outcome.interrupted:
        line += f", {total - trained - len(outcome.skipped) - len(failed)} not finished: interrupted; rerun " \
                f"the same command to resume"
        print(line, flush=True)
        return 130
    line += f" -> {out}" + ("" if failed or not hint else f" (next: duel2d-league report {out})")
    print(line, flush=True)
    return 1 if failed else 0
