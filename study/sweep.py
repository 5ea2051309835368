"""``duel2d-league sweep``: run a study's grid (study/grid.py) with a backend (study/execute.py).

Rerunning the same command skips the runs that are done and intact (agents/run/rundir.py's
:meth:`RunDir.status`, the same test the report applies), resumes the others from their
checkpoints, and names the damaged ones without touching them; the sweep then exits 1.
Only one sweep at a time may use an OUT (``OUT/.sweep.lock``), and one process at a time a
run directory (its ``.run.lock``), so that a stray worker never writes beside another.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from agents.run.progress import hms
from agents.run.storage import DirLock, atomic_write, writable_dir
from study.execute import Backend, LocalBackend, RayBackend, SweepOutcome, execute, run_state
from study.grid import STUDY_FILE, Grid, merge_study, render_study
from study.text import plural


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
        backend: Backend | None = None
        if todo and ray is not None:
            backend = RayBackend(ray, local if ray == "local" else workers)
        elif any(s.kind != "done" for s in states.values()):
            backend = LocalBackend(max(1, min(local, todo)))  # starts processes only for runs to do
        atomic_write(out / STUDY_FILE, render_study(study).encode())
        if backend is None:
            return SweepOutcome({}, [t.name for t in tasks], 0.0)
        return _with_sigterm(lambda: execute(tasks, backend, quiet=quiet, states=states, cohort_size=cohort_size))


def dry_run(grid: Grid, out: Path) -> list[str]:
    """What ``sweep --dry-run`` prints: each run of ``grid`` in ``out`` and what a sweep would do with it, then
    their count; SweepError for a study of another grid, as the sweep would refuse it."""
    merge_study(out, grid)
    tasks = grid.tasks(out)
    lines = []
    for task in tasks:
        state = run_state(task)
        detail = {"done": "done: skipped", "partial": f"resume at episode {state.episodes}",
                  "new": "new", "damaged": f"not run: {state.note}",
                  "other": f"refused by its worker: {state.note}"}[state.kind]
        lines.append(f"{task.name}: {task.run.method}, {task.run.episodes} episodes, {detail}")
    lines.append(f"sweep: {plural(len(tasks), 'run')} ({plural(len(grid.groups), 'method')} x "
                 f"{plural(len(grid.seeds), 'seed')}) -> {out}")
    return lines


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
