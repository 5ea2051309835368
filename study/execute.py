"""Running a study's runs: one process per run, on this machine or as Ray tasks.

Each run is one process (``ProcessPoolExecutor``, forkserver context, else spawn, one task
per child), its torch single-threaded (``torch_threads = 1`` of configs/ego.toml, one
interop thread). A run that fails is reported and does not stop the rest. The Ray backend
runs the same function as Ray tasks (``auto``/ADDRESS: an existing cluster; ``local``: a
Ray started here); a cluster needs the study directory and the opponent file at the same
path on every node (a shared filesystem). Both backends offer the same small interface,
:class:`Backend`.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from tqdm import tqdm

from agents.opponents import opponent_factory
from agents.run.progress import StatusLine, hms
from agents.run.rundir import RunDir, RunStatus
from agents.run.storage import DamagedFileError
from agents.train import train_cohort
from league.policy import load_opponent
from study.grid import RunTask, SweepError

if TYPE_CHECKING:
    from concurrent.futures import ProcessPoolExecutor


@dataclass
class RunResult:
    name: str
    status: str                   # "done" or "failed"
    wall_s: float = 0.0
    episodes: int = 0             # the run's episode count at the end
    error: str | None = None      # one line
    traceback: str | None = None


def _sweep_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's (a reused pid)
        return True
    try:  # Linux: a killed sweep its own parent has not reaped yet is a zombie, not alive
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _watch_sweep(pid: int) -> None:
    """Stop this worker (as SIGTERM would) once the sweep process is gone, so that a killed
    sweep leaves no run writing behind it. (A worker's parent is the forkserver, which lives
    as long as any worker does, so the kernel's parent-death signal would not do.)"""
    while _sweep_alive(pid):
        time.sleep(0.5)
    os._exit(143)


def _init_worker(sweep_pid: int) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    # tqdm's default lock is a multiprocessing semaphore, which a worker stopped by Ctrl-C never removes (the
    # resource tracker then warns of a leak); a worker's bars are off and it writes from one thread.
    tqdm.set_lock(threading.RLock())
    if os.name == "posix":
        threading.Thread(target=_watch_sweep, args=(sweep_pid,), name="watch-sweep", daemon=True).start()


def run_cohort(tasks: list[RunTask]) -> list[RunResult]:
    """Train (or resume, or confirm done) the runs of one cohort together (agents.train.train_cohort);
    never raises for the runs' own errors. Each run's wall time is its share of the cohort's."""
    start = time.perf_counter()
    try:
        import torch
        try:
            torch.set_num_interop_threads(1)
        except RuntimeError:  # already set in this process
            pass
        first = tasks[0]
        trained = train_cohort([t.record for t in tasks], [t.out for t in tasks], quiet=True,
                               make_opponent=opponent_factory(first.opponent, first.record.duel,
                                                              load_file=load_opponent))
    except (Exception, SystemExit) as err:
        text = traceback.format_exc()
        for task in tasks:
            _write_error(Path(task.out), text)
        share = (time.perf_counter() - start) / len(tasks)
        return [RunResult(t.name, "failed", share, 0, _one_line(err), text) for t in tasks]
    share = (time.perf_counter() - start) / len(tasks)
    results = []
    for task, run in zip(tasks, trained):
        if run.error is None:
            RunDir(task.out).error_path.unlink(missing_ok=True)
        results.append(RunResult(task.name, run.status, share, run.episodes, run.error))
    return results


def cohorts(tasks: list[RunTask], size: int | None) -> list[list[RunTask]]:
    """The tasks of each group, in cohorts of at most ``size`` runs (None: one cohort per group)."""
    groups: dict[str, list[RunTask]] = {}
    for task in tasks:
        groups.setdefault(task.group, []).append(task)
    step = size or max((len(g) for g in groups.values()), default=1)
    return [g[i:i + step] for g in groups.values() for i in range(0, len(g), step)]


def _one_line(err: BaseException) -> str:
    message = str(err).strip().splitlines()
    return f"{type(err).__name__}: {message[0]}" if message else type(err).__name__


def _write_error(out: Path, text: str) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        RunDir(out).error_path.write_text(text)
    except OSError:  # e.g. the run's path is a file: the error is still printed
        pass


def run_state(task: RunTask) -> RunStatus:
    """What the run directory holds before the sweep starts it (agents/run/rundir.py decides)."""
    return RunDir(task.out).status(task.record.to_toml())


# --- backends --------------------------------------------------------------------------

class Backend(Protocol):
    """Where runs execute: at most ``slots`` at a time."""

    name: str
    slots: int

    def submit(self, cohort: list[RunTask]) -> Any:
        """Start a cohort's runs (:func:`run_cohort`); returns a handle."""

    def wait(self, handles, timeout: float) -> list[tuple[Any, list[RunResult] | BaseException]]:
        """The handles that finished within ``timeout`` seconds, with their results or errors."""

    def close(self, cancel: bool = False, handles=()) -> None:
        """Release the workers; with ``cancel``, stop the runs in flight (they resume later)."""


def _worker_context():
    """forkserver where there is one: a server process imports torch and the trainer once and
    forks a fresh process for every run in milliseconds (spawn pays those imports, seconds,
    per run); spawn elsewhere. Neither shares the sweep's own state with a run."""
    import multiprocessing
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["study.execute", "torch", "torch._dynamo", "agents.train"])
    return context


class LocalBackend:
    """``workers`` processes on this machine, a fresh process for every run."""

    name = "local"

    def __init__(self, workers: int):
        self.slots = workers
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self):
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(self.slots, mp_context=_worker_context(),
                                             initializer=_init_worker, initargs=(os.getpid(),),
                                             max_tasks_per_child=1)
        return self._pool

    def submit(self, cohort: list[RunTask]):
        return self._executor().submit(run_cohort, cohort)

    def wait(self, handles, timeout: float) -> list[tuple[Any, list[RunResult] | BaseException]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool
        done, _ = wait(list(handles), timeout=timeout, return_when=FIRST_COMPLETED)
        results, broken = [], False
        for future in done:
            try:
                results.append((future, future.result()))
            except BrokenProcessPool as err:  # a worker died (killed, out of memory): the pool is gone
                broken = True
                results.append((future, err))
            except BaseException as err:
                results.append((future, err))
        if broken and self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None  # the next submit starts a new pool
        return results

    def close(self, cancel: bool = False, handles=()) -> None:
        if self._pool is None:
            return
        if cancel:
            # Stop the runs in flight now; their checkpoints are written atomically, so they resume.
            for process in list(getattr(self._pool, "_processes", {}).values()):
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=cancel)
        self._pool = None


class RayBackend:
    """The same runs as Ray tasks (one CPU each), on a cluster or a Ray started here."""

    name = "ray"

    def __init__(self, address: str, workers: int | None):
        try:
            import ray
        except ImportError:
            raise SweepError("--ray needs the ray package: pip install 'duel2d-league[ray]'") from None
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            try:
                if address == "local":
                    ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(address=address, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise SweepError(f"--ray {address}: cannot connect to a Ray cluster ({_one_line(err)}); "
                                 f"use --ray local to start one here") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = max(1, min(workers, cpus) if workers else cpus)
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_cohort)

    def submit(self, cohort: list[RunTask]):
        return self.remote.remote(cohort)

    def wait(self, handles, timeout: float) -> list[tuple[Any, list[RunResult] | BaseException]]:
        refs = list(handles)
        ready, _ = self.ray.wait(refs, num_returns=1, timeout=timeout)
        if ready:
            ready, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        results = []
        for ref in ready:
            try:
                results.append((ref, self.ray.get(ref)))
            except Exception as err:  # the task's worker died, or Ray could not run it
                results.append((ref, err))
        return results

    def close(self, cancel: bool = False, handles=()) -> None:
        if cancel:
            for ref in handles:
                try:
                    self.ray.cancel(ref, force=True)
                except Exception:
                    pass
        if self.owned:
            self.ray.shutdown()


# --- progress --------------------------------------------------------------------------

def _last_episode(run_dir: str) -> int:
    """The episode of a run's last evaluation point (0 if none or unreadable yet): for the ETA."""
    try:
        episodes = RunDir(run_dir).read_eval()["episode"]
    except (OSError, DamagedFileError):
        return 0
    return int(episodes[-1]) if episodes.size else 0


class SweepProgress(StatusLine):
    """One status line on stderr for the whole sweep (agents.run.progress's rule for when)."""

    def __init__(self, total: int, skipped: int, slots: int, quiet: bool):
        super().__init__(quiet)
        self.total, self.skipped, self.slots = total, skipped, slots
        self.start = time.perf_counter()
        self.done = self.failed = 0
        self.trained_s = 0.0       # wall seconds of runs that trained in this sweep
        self.trained_episodes = 0  # and the episodes they trained

    def finished(self, result: RunResult, start_episodes: int) -> None:
        if result.status == "done":
            self.done += 1
            trained = result.episodes - start_episodes
            if trained > 0:
                self.trained_s += result.wall_s
                self.trained_episodes += trained
        else:
            self.failed += 1

    def time_left(self, remaining_episodes: int, runs_left: int) -> str:
        if not self.trained_episodes:
            return "time left: after the first run"
        per_episode = self.trained_s / self.trained_episodes
        parallel = max(1, min(self.slots, runs_left))
        return f"~{hms(per_episode * remaining_episodes / parallel)} left"

    def show(self, running: int, remaining_episodes: int, runs_left: int) -> None:
        if not self.shown:
            return
        self.write(f"sweep: {self.done + self.skipped}/{self.total} done"
                   + (f" ({self.skipped} skipped)" if self.skipped else "")
                   + f" | {running} running | {self.failed} failed | {hms(time.perf_counter() - self.start)} "
                   f"elapsed | {self.time_left(remaining_episodes, runs_left)}")


# --- the sweep -------------------------------------------------------------------------

@dataclass
class SweepOutcome:
    results: dict[str, RunResult]        # by run name, for the runs this sweep started
    skipped: list[str]                   # runs already done
    wall_s: float
    interrupted: bool = False

    @property
    def failed(self) -> list[RunResult]:
        return [r for r in self.results.values() if r.status == "failed"]


UNRUNNABLE = ("damaged",)  # run directories the sweep names and leaves as they are


def execute(tasks: list[RunTask], backend: Backend, *, quiet: bool = True,
            states: dict[str, RunStatus] | None = None, cohort_size: int | None = None) -> SweepOutcome:
    """Run every task not already done, in cohorts (one per group, or of ``cohort_size`` runs), at
    most ``backend.slots`` cohorts at a time.

    A damaged run is not run: it is reported as failed, with what is wrong, and its files
    stay as they are. A run of another config goes to its worker, which refuses it into the
    run's error.txt.
    """
    start = time.perf_counter()
    states = states if states is not None else {t.name: run_state(t) for t in tasks}
    skipped = [t.name for t in tasks if states[t.name].kind == "done"]
    pending = deque(cohorts([t for t in tasks if states[t.name].kind not in ("done", *UNRUNNABLE)], cohort_size))
    progress = SweepProgress(len(tasks), len(skipped), backend.slots, quiet)
    results: dict[str, RunResult] = {}
    for task in tasks:
        state = states[task.name]
        if state.kind in UNRUNNABLE:
            results[task.name] = RunResult(task.name, "failed", error=f"{state.note}; left as it is (delete "
                                           f"{task.out} to train it again)")
            progress.finished(results[task.name], 0)
            progress.message(f"sweep: NOT RUN {task.name}: {results[task.name].error}")
    in_flight: dict[Any, list[RunTask]] = {}
    outcome = SweepOutcome(results, skipped, 0.0)
    try:
        while pending or in_flight:
            while pending and len(in_flight) < backend.slots:
                cohort = pending.popleft()
                in_flight[backend.submit(cohort)] = cohort
            for handle, returned in backend.wait(in_flight, 1.0):
                cohort = in_flight.pop(handle)
                if not isinstance(returned, list):
                    text = "".join(traceback.format_exception(returned))
                    for task in cohort:
                        _write_error(Path(task.out), f"the worker process of this run's cohort died or could not "
                                                     f"run it ({backend.name} backend):\n{text}")
                    returned = [RunResult(t.name, "failed", error=f"worker died: {_one_line(returned)}",
                                          traceback=text) for t in cohort]
                for task, result in zip(cohort, returned):
                    results[task.name] = result
                    progress.finished(result, states[task.name].episodes)
                    if result.status == "failed":
                        progress.message(f"sweep: FAILED {task.name}: {result.error} "
                                         f"(traceback: {Path(task.out) / 'error.txt'})")
            waiting = [t for cohort in pending for t in cohort]
            running = [t for cohort in in_flight.values() for t in cohort]
            remaining = sum(t.run.episodes - states[t.name].episodes for t in waiting)
            remaining += sum(max(t.run.episodes - _last_episode(t.out), 0) for t in running)
            progress.show(len(running), remaining, len(waiting) + len(running))
    except KeyboardInterrupt:
        outcome.interrupted = True
        progress.close()
        backend.close(cancel=True, handles=list(in_flight))
        outcome.wall_s = time.perf_counter() - start
        return outcome
    progress.close()
    backend.close()
    outcome.wall_s = time.perf_counter() - start
    return outcome


