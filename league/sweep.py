"""``duel2d-league sweep``: the multi-seed study of SPEC §4, one train-ego run per (method, seed).

The grid is a list of *groups* and a list of seeds. A group is a learner of
``agents.config.METHODS`` or ``vbrs-beta<value>``: dynamic VBRS with ``beta_max = value``,
the Figure 5 sweep of SPEC §2.4 (beta_max in {0.002, 0.01, 0.05}). The sweep point equal
to the config's own ``[vbrs] beta_max`` (0.01 by default) *is* the plain ``vbrs`` run, so
it is not run twice: ``vbrs-beta0.01`` is read as ``vbrs``, and ``study.toml`` maps each
dynamic-VBRS group to its beta_max for the report.

Layout of ``--out`` (OUT):

- ``OUT/study.toml``: the grid (preset, groups, seeds, episodes, opponent) and the resolved
  hyperparameters. A later sweep into the same OUT may add groups and seeds (they are
  merged) but must keep the episodes, opponent and hyperparameters;
- ``OUT/<group>/seedNN/``: the files of ``agents.train.train_ego`` (config.toml, eval.csv,
  train.csv, checkpoint.pt) and, for a run that failed, ``error.txt`` with its traceback
  (removed once the run succeeds).

Each run is one process (``ProcessPoolExecutor``, forkserver context, else spawn, one task
per child), its torch single-threaded (``torch_threads = 1`` of configs/ego.toml, one interop thread).
Rerunning the same command skips the runs whose checkpoint says done and resumes the
others from their checkpoints; a run that fails is reported and does not stop the rest,
and the sweep then exits 1. ``--ray auto|local|ADDRESS`` runs the same function as Ray
tasks instead (``auto``/ADDRESS: an existing cluster; ``local``: a Ray started here with
``--workers`` CPUs); a cluster needs the study directory and the opponent file at the
same path on every node (a shared filesystem).

Only one sweep at a time may use an OUT (``OUT/.sweep.lock``), and one process at a time a
run directory (``seedNN/.run.lock``), so that a stray worker never writes beside another.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tomllib
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from agents.config import METHODS, EgoConfig, RunSpec, TrainConfig, differing_keys, resolved_toml
from agents.cli import _count
from agents.train import atomic_write
from duel2d.config import ConfigError, TomlConfig, _toml_value
from duel2d.scripted import SCRIPTED

MAIN_METHODS = ("ppo", "pbrs", "rnd", "vbrs-fixed", "vbrs", "bsrs")   # the order of the paper's tables
BETA_MAX_SWEEP = (0.002, 0.01, 0.05)                                  # SPEC §2.4, Figure 5
BETA_PREFIX = "vbrs-beta"
STUDY_FILE = "study.toml"


@dataclass(frozen=True)
class Preset:
    methods: tuple[str, ...]
    seeds: int
    episodes: int
    beta_max_sweep: tuple[float, ...]
    about: str


PRESETS = {
    "paper": Preset(MAIN_METHODS, 10, 20_000, BETA_MAX_SWEEP,
                    "SPEC §2.6 and §4: six methods x 10 seeds x 20,000 episodes, and the beta_max sweep"),
    # Sized on this project's 2-core machine: the 24 runs took 11.5 minutes against `stationary`
    # with other jobs sharing the machine (54 s per 200-episode run on average), and 7 min 47 s
    # against the default league's opponent.pt on an otherwise idle machine (38 s median).
    "quick": Preset(MAIN_METHODS, 3, 200, BETA_MAX_SWEEP,
                    "the same grid at 3 seeds x 200 episodes (about 8-12 minutes on 2 cores): a smoke test "
                    "of the pipeline, not a result"),
}


class SweepError(ValueError):
    """A sweep request that cannot run (bad grid, a study of another grid, no ray); exit code 2."""


# --- groups ----------------------------------------------------------------------------

def beta_group(beta_max: float) -> str:
    """The directory of dynamic VBRS with this beta_max, e.g. ``vbrs-beta0.002``."""
    return f"{BETA_PREFIX}{beta_max:g}"


def parse_group(name: str) -> tuple[str, float | None]:
    """``(method, beta_max)`` of a group name; beta_max is None for a plain method."""
    if name in METHODS:
        return name, None
    if name.startswith(BETA_PREFIX):
        try:
            value = float(name[len(BETA_PREFIX):])
        except ValueError:
            value = math.nan
        if math.isfinite(value) and value >= 0:
            return "vbrs", value
    raise SweepError(f"unknown method {name!r}: choose from {', '.join(METHODS)} or "
                     f"{BETA_PREFIX}<beta_max> (dynamic VBRS with that beta_max, e.g. {beta_group(0.002)})")


def canonical_groups(names: Iterable[str], vbrs_beta_max: float) -> list[str]:
    """Validated group names without repeats; ``vbrs-beta<v>`` with v = the config's beta_max
    is the plain ``vbrs`` run."""
    groups: list[str] = []
    for name in names:
        method, beta = parse_group(name)
        group = "vbrs" if beta is not None and beta == vbrs_beta_max else (
            beta_group(beta) if beta is not None else method)
        if group not in groups:
            groups.append(group)
    return groups


def seed_dir(seed: int) -> str:
    return f"seed{seed:02d}"


# --- one run ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run; plain picklable values."""

    group: str
    run: RunSpec
    hp: TrainConfig
    method_cfg: TomlConfig | None
    out: str             # absolute run directory
    opponent: str        # what the worker loads: a scripted name or an absolute path

    @property
    def name(self) -> str:
        return f"{self.group}/{seed_dir(self.run.seed)}"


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
    if os.name == "posix":
        import threading
        threading.Thread(target=_watch_sweep, args=(sweep_pid,), name="watch-sweep", daemon=True).start()


class RunBusy(RuntimeError):
    """Another process holds the run directory."""


class _RunLock:
    """An exclusive, non-blocking flock on ``path`` (released by the kernel when the holder dies)."""

    def __init__(self, path: Path, what: str):
        self.path, self.what, self.fh = path, what, None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no locking
            return self
        self.fh = self.path.open("a")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            self.fh = None
            raise RunBusy(f"{self.what} is in use by another process ({self.path} is locked)") from None
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()


def run_one(task: RunTask) -> RunResult:
    """Train (or resume, or confirm done) one run; never raises for the run's own errors."""
    start = time.perf_counter()
    out = Path(task.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with _RunLock(out / ".run.lock", f"run {task.name}"):
            import torch
            try:
                torch.set_num_interop_threads(1)
            except RuntimeError:  # already set in this process
                pass
            from agents.train import opponent_factory, train_ego
            trainer = train_ego(task.run, task.hp, task.method_cfg, out, quiet=True,
                                make_opponent=opponent_factory(task.opponent))
            (out / "error.txt").unlink(missing_ok=True)
            return RunResult(task.name, "done", time.perf_counter() - start, int(trainer.episodes))
    except (Exception, SystemExit) as err:
        text = traceback.format_exc()
        _write_error(out, text)
        return RunResult(task.name, "failed", time.perf_counter() - start, 0, _one_line(err), text)


def _one_line(err: BaseException) -> str:
    message = str(err).strip().splitlines()
    return f"{type(err).__name__}: {message[0]}" if message else type(err).__name__


def _write_error(out: Path, text: str) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "error.txt").write_text(text)
    except OSError:  # e.g. the run's path is a file: the error is still printed
        pass


@dataclass(frozen=True)
class RunState:
    """What the run directory holds before the sweep starts it."""

    kind: str        # "done", "partial" (a checkpoint to resume), "new", or "unknown" (the worker decides)
    episodes: int = 0
    note: str = ""


def run_state(task: RunTask) -> RunState:
    """Read the run's checkpoint: done (and of this config), half done, or nothing yet.

    Anything odd (an unreadable checkpoint, another config) is left to the worker, where
    train_ego raises its own error into the run's error.txt.
    """
    checkpoint = Path(task.out) / "checkpoint.pt"
    if not checkpoint.is_file():
        return RunState("new")
    try:
        import torch
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        stored = tomllib.loads(state["config"])
        wanted = tomllib.loads(resolved_toml(task.run, task.hp, task.method_cfg))
        differences = differing_keys(stored, wanted)
        episodes = int(state["trainer"]["counters"]["episodes"])
    except Exception as err:
        return RunState("unknown", note=f"checkpoint not readable here ({_one_line(err)})")
    if differences:
        return RunState("unknown", note="checkpoint of another config: " + "; ".join(differences))
    return RunState("done" if state.get("done") else "partial", episodes)


# --- the grid --------------------------------------------------------------------------

@dataclass
class Grid:
    preset: str
    groups: list[str]
    seeds: list[int]
    episodes: int
    opponent: str
    config_path: str | None
    config: EgoConfig
    beta_max: dict[str, float] = field(default_factory=dict)   # dynamic-VBRS group -> beta_max

    def tasks(self, out: Path) -> list[RunTask]:
        opponent = self.opponent if self.opponent in SCRIPTED else str(Path(self.opponent).resolve())
        tasks = []
        for group in self.groups:
            method, beta = parse_group(group)
            method_cfg = self.config.method_config(method)
            if beta is not None:
                method_cfg = method_cfg.replace(beta_max=beta)
            for seed in self.seeds:
                run = RunSpec(method=method, opponent=self.opponent, seed=seed, episodes=self.episodes)
                tasks.append(RunTask(group, run, self.config.train, method_cfg,
                                     str((out / group / seed_dir(seed)).resolve()), opponent))
        return tasks


def make_grid(preset: str, *, methods: list[str] | None = None, seeds: list[int] | None = None,
              episodes: int | None = None, opponent: str, config_path: str | None = None) -> Grid:
    """The groups and seeds of a preset, with the command line's overrides."""
    if preset not in PRESETS:
        raise SweepError(f"unknown preset {preset!r}: choose from {', '.join(PRESETS)}")
    spec = PRESETS[preset]
    try:
        config = EgoConfig.from_toml(config_path)
    except ConfigError as err:
        raise SweepError(str(err)) from None
    vbrs_beta = config.methods["vbrs"].beta_max
    if methods is None:
        names = list(spec.methods) + [beta_group(b) for b in spec.beta_max_sweep]
    else:
        names = methods
    groups = canonical_groups(names, vbrs_beta)
    if not groups:
        raise SweepError("no methods to run")
    seeds = list(range(spec.seeds)) if seeds is None else seeds
    if not seeds:
        raise SweepError("no seeds to run")
    grid = Grid(preset, groups, seeds, spec.episodes if episodes is None else episodes, opponent, config_path,
                config)
    for group in groups:
        method, beta = parse_group(group)
        if method == "vbrs":
            grid.beta_max[group] = vbrs_beta if beta is None else beta
    try:
        grid.tasks(Path("."))  # every method table accepts its beta_max, every RunSpec its values
    except ConfigError as err:
        raise SweepError(str(err)) from None
    return grid


def parse_seeds(text: str) -> list[int]:
    """``10`` is a count (seeds 0..9); ``0,3,7`` (any comma) is a list of seeds."""
    try:
        if "," in text:
            seeds = [int(part) for part in text.split(",") if part.strip()]
        else:
            count = int(text)
            if count < 1:
                raise argparse.ArgumentTypeError(f"a seed count must be at least 1, got {count}")
            seeds = list(range(count))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a count or a comma-separated list of seeds, got {text!r}"
                                         ) from None
    if any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"seeds must be non-negative, got {text!r}")
    return sorted(set(seeds))


# --- study.toml ------------------------------------------------------------------------

def _toml(value: Any) -> str:
    """A TOML value (duel2d.config's writer; lists as it writes tuples)."""
    def tuples(v):
        return tuple(tuples(x) for x in v) if isinstance(v, (list, tuple)) else v
    return _toml_value(tuples(value))


def _hyperparameters(config: EgoConfig) -> dict[str, Any]:
    """The resolved hyperparameters as TOML would read them back (tuples as lists)."""
    text = "\n".join([config.train.to_toml()] + [f"[{name}]\n{cfg.to_toml()}" for name, cfg in config.methods.items()])
    return tomllib.loads(text)


def study_document(grid: Grid) -> dict[str, Any]:
    return {"preset": grid.preset, "methods": grid.groups, "seeds": grid.seeds, "episodes": grid.episodes,
            "opponent": grid.opponent, "config": grid.config_path or "", "beta_max": dict(grid.beta_max),
            "hyperparameters": _hyperparameters(grid.config)}


def render_study(doc: dict[str, Any]) -> str:
    lines = ["# The grid of a `duel2d-league sweep` (league/sweep.py); `duel2d-league report` reads it.",
             "# methods: directories OUT/<method>/seedNN; vbrs-beta<v> is dynamic VBRS with beta_max = v.",
             f"preset = {_toml(doc['preset'])}",
             f"methods = {_toml(doc['methods'])}",
             f"seeds = {_toml(doc['seeds'])}",
             f"episodes = {_toml(doc['episodes'])}",
             f"opponent = {_toml(doc['opponent'])}",
             f"config = {_toml(doc['config'])}  # the --config file ('': the built-in defaults of configs/ego.toml)",
             "",
             "# beta_max of each dynamic-VBRS group (the beta_max sweep of SPEC §2.4; the plain `vbrs`",
             "# run is the sweep's point at the config's own beta_max and is not run twice)",
             "[beta_max]"]
    lines += [f"{_toml(group)} = {_toml(value)}" for group, value in doc["beta_max"].items()]
    lines += ["", "# the resolved hyperparameters every run of this study uses", "[hyperparameters]"]
    hyper = doc["hyperparameters"]
    lines += [f"{key} = {_toml(value)}" for key, value in hyper.items() if not isinstance(value, dict)]
    for table, values in hyper.items():
        if isinstance(values, dict):
            lines += ["", f"[hyperparameters.{table}]"] + [f"{k} = {_toml(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def merge_study(out: Path, grid: Grid) -> dict[str, Any]:
    """The study document to write: this grid, merged with the groups and seeds of an existing
    study.toml of the same episodes, opponent and hyperparameters (else SweepError)."""
    doc = study_document(grid)
    path = out / STUDY_FILE
    if not path.exists():
        return doc
    try:
        old = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise SweepError(f"{path} is not readable as a study file ({err}); move it away to start a new study"
                         ) from None
    conflicts = [f"{key} (stored {old.get(key)!r}, requested {doc[key]!r})" for key in ("episodes", "opponent")
                 if old.get(key) != doc[key]]
    conflicts += ["hyperparameters." + d for d in differing_keys(old.get("hyperparameters", {}),
                                                                  doc["hyperparameters"])]
    conflicts += [f"beta_max of {g} (stored {old['beta_max'][g]!r}, requested {v!r})"
                  for g, v in doc["beta_max"].items() if g in old.get("beta_max", {}) and old["beta_max"][g] != v]
    if conflicts:
        raise SweepError(f"{out} holds a study of another grid; refusing to mix them. Differences: "
                         + "; ".join(conflicts) + ". Use another --out.")
    doc["methods"] = list(old.get("methods", [])) + [g for g in doc["methods"] if g not in old.get("methods", [])]
    doc["seeds"] = sorted(set(old.get("seeds", [])) | set(doc["seeds"]))
    doc["beta_max"] = {**old.get("beta_max", {}), **doc["beta_max"]}
    if old.get("preset") != doc["preset"]:
        doc["preset"] = "mixed"
    if old.get("config", "") != doc["config"]:
        doc["config"] = old.get("config", "") or doc["config"]
    return doc


# --- backends --------------------------------------------------------------------------

def _worker_context():
    """forkserver where there is one: a server process imports torch and the trainer once and
    forks a fresh process for every run in milliseconds (spawn pays those imports, seconds,
    per run); spawn elsewhere. Neither shares the sweep's own state with a run."""
    import multiprocessing
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["league.sweep", "torch", "torch._dynamo", "agents.train"])
    return context


class LocalBackend:
    """``workers`` processes on this machine, a fresh process for every run."""

    name = "local"

    def __init__(self, workers: int):
        self.slots = workers
        self._pool = None

    def _executor(self):
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(self.slots, mp_context=_worker_context(),
                                             initializer=_init_worker, initargs=(os.getpid(),),
                                             max_tasks_per_child=1)
        return self._pool

    def submit(self, task: RunTask):
        return self._executor().submit(run_one, task)

    def wait(self, handles, timeout: float) -> list[tuple[Any, RunResult | BaseException]]:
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

    def close(self, cancel: bool = False) -> None:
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
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_one)

    def submit(self, task: RunTask):
        return self.remote.remote(task)

    def wait(self, handles, timeout: float) -> list[tuple[Any, RunResult | BaseException]]:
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

def hms(seconds: float) -> str:
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _last_episode(run_dir: str) -> int:
    """The episode of the last evaluation row of a run's eval.csv (0 if none): for the ETA."""
    try:
        with open(Path(run_dir) / "eval.csv", "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(fh.tell() - 4096, 0))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        head = line.split(",", 1)[0]
        if head.isdigit():
            return int(head)
    return 0


class SweepProgress:
    """One status line on stderr for the whole sweep; off with --quiet, off stderr a TTY, in CI."""

    def __init__(self, total: int, skipped: int, slots: int, quiet: bool):
        self.enabled = not quiet and sys.stderr.isatty() and not os.environ.get("CI")
        self.total, self.skipped, self.slots = total, skipped, slots
        self.start = time.perf_counter()
        self.done = self.failed = 0
        self.trained_s = 0.0       # wall seconds of runs that trained in this sweep
        self.trained_episodes = 0  # and the episodes they trained
        self.width = 0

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
        if not self.enabled:
            return
        line = (f"sweep: {self.done + self.skipped}/{self.total} done"
                + (f" ({self.skipped} skipped)" if self.skipped else "")
                + f" | {running} running | {self.failed} failed | {hms(time.perf_counter() - self.start)} elapsed"
                + f" | {self.time_left(remaining_episodes, runs_left)}")
        self.width = max(self.width, len(line))
        sys.stderr.write("\r" + line.ljust(self.width))
        sys.stderr.flush()

    def message(self, text: str) -> None:
        """A line of its own (a failure), above the status line."""
        if self.enabled:
            sys.stderr.write("\r" + " " * self.width + "\r")
        print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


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


def execute(tasks: list[RunTask], backend, *, quiet: bool = True, states: dict[str, RunState] | None = None
            ) -> SweepOutcome:
    """Run every task not already done, at most ``backend.slots`` at a time."""
    start = time.perf_counter()
    states = states if states is not None else {t.name: run_state(t) for t in tasks}
    skipped = [t.name for t in tasks if states[t.name].kind == "done"]
    pending = deque(t for t in tasks if states[t.name].kind != "done")
    progress = SweepProgress(len(tasks), len(skipped), backend.slots, quiet)
    results: dict[str, RunResult] = {}
    in_flight: dict[Any, RunTask] = {}
    outcome = SweepOutcome(results, skipped, 0.0)
    try:
        while pending or in_flight:
            while pending and len(in_flight) < backend.slots:
                task = pending.popleft()
                in_flight[backend.submit(task)] = task
            for handle, result in backend.wait(in_flight, 1.0):
                task = in_flight.pop(handle)
                if not isinstance(result, RunResult):
                    text = "".join(traceback.format_exception(result))
                    _write_error(Path(task.out), f"the worker process of this run died or could not run it "
                                                 f"({backend.name} backend):\n{text}")
                    result = RunResult(task.name, "failed", error=f"worker died: {_one_line(result)}",
                                       traceback=text)
                results[task.name] = result
                progress.finished(result, states[task.name].episodes)
                if result.status == "failed":
                    progress.message(f"sweep: FAILED {task.name}: {result.error} "
                                     f"(traceback: {Path(task.out) / 'error.txt'})")
            remaining = sum(t.run.episodes - states[t.name].episodes for t in pending)
            remaining += sum(max(t.run.episodes - _last_episode(t.out), 0) for t in in_flight.values())
            progress.show(len(in_flight), remaining, len(pending) + len(in_flight))
    except KeyboardInterrupt:
        outcome.interrupted = True
        progress.close()
        if isinstance(backend, RayBackend):
            backend.close(cancel=True, handles=list(in_flight))
        else:
            backend.close(cancel=True)
        outcome.wall_s = time.perf_counter() - start
        return outcome
    progress.close()
    backend.close()
    outcome.wall_s = time.perf_counter() - start
    return outcome


# --- command line ----------------------------------------------------------------------

DESCRIPTION = """Run the multi-seed study of SPEC §4: one train-ego run per (method, seed), each in its
own single-threaded process, into OUT/<method>/seedNN/ (the beta_max sweep of SPEC §2.4 as
OUT/vbrs-beta<value>/seedNN/; beta_max 0.01 is the plain vbrs run). Rerunning the same
command skips finished runs and resumes the others. Then: duel2d-league report OUT."""


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sweep`` on the main parser's subparsers."""
    presets = "; ".join(f"{name}: {p.about}" for name, p in PRESETS.items())
    parser = subparsers.add_parser("sweep", help="run the multi-seed study (every method x seed)",
                                   description=DESCRIPTION)
    parser.add_argument("--preset", choices=tuple(PRESETS), default="paper", help=f"the grid ({presets})")
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="the frozen opponent of every run: a scripted name or an opponent file")
    parser.add_argument("--out", required=True, metavar="OUT", help="study directory")
    parser.add_argument("--methods", default=None, metavar="LIST",
                        help="comma-separated groups instead of the preset's: " + ", ".join(METHODS)
                             + f", {BETA_PREFIX}<beta_max> (without any, no beta_max sweep)")
    parser.add_argument("--seeds", type=parse_seeds, default=None, metavar="N|LIST",
                        help="a count (seeds 0..N-1) or a comma-separated list of seeds")
    parser.add_argument("--episodes", type=_count(1), default=None, help="training episodes of every run")
    parser.add_argument("--config", default=None, metavar="TOML", help="hyperparameters (configs/ego.toml)")
    parser.add_argument("--workers", type=_count(1), default=None,
                        help=f"runs at a time (default: the CPU count, {os.cpu_count()}; with --ray: the "
                             f"cluster's CPUs)")
    parser.add_argument("--ray", default=None, metavar="auto|local|ADDRESS",
                        help="run as Ray tasks: on the cluster at ADDRESS (auto: the running one) or on a "
                             "Ray started here (local); needs pip install 'duel2d-league[ray]'")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and their state, run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(handler=run_sweep_command)
    return parser


def check_opponent(spec: str) -> None:
    """Refuse a missing or wrong opponent now, before anything is written (agents.train's rules)."""
    from agents.train import TrainError, opponent_factory
    try:
        opponent_factory(spec)
    except TrainError as err:
        raise SweepError(str(err)) from None


def run_sweep_command(args: argparse.Namespace) -> int:
    def fail(message: str) -> int:
        print(f"duel2d-league sweep: error: {message}", file=sys.stderr)
        return 2

    out = Path(args.out)
    try:
        methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
        grid = make_grid(args.preset, methods=methods, seeds=args.seeds, episodes=args.episodes,
                         opponent=args.opponent, config_path=args.config)
        check_opponent(args.opponent)
        if out.exists() and not out.is_dir():
            raise SweepError(f"--out {out} exists and is not a directory")
        tasks = grid.tasks(out)
        if args.dry_run:
            merge_study(out, grid)  # refuse a study of another grid here too
            for task in tasks:
                state = run_state(task)
                detail = {"done": "done: skipped", "partial": f"resume at episode {state.episodes}",
                          "new": "new", "unknown": f"left to the worker: {state.note}"}[state.kind]
                print(f"{task.name}: {task.run.method}, {task.run.episodes} episodes, {detail}")
            print(f"sweep: {len(tasks)} runs ({len(grid.groups)} methods x {len(grid.seeds)} seeds) -> {out}")
            return 0
        out.mkdir(parents=True, exist_ok=True)
        with _RunLock(out / ".sweep.lock", f"study {out}"):
            study = merge_study(out, grid)
            states = {t.name: run_state(t) for t in tasks}
            todo = sum(s.kind != "done" for s in states.values())
            workers = args.workers or os.cpu_count() or 1
            backend = None
            if todo and args.ray is not None:
                backend = RayBackend(args.ray, workers if args.ray == "local" else args.workers)
            elif todo:
                backend = LocalBackend(min(workers, todo))
            atomic_write(out / STUDY_FILE, render_study(study).encode())
            if backend is None:
                outcome = SweepOutcome({}, [t.name for t in tasks], 0.0)
            else:
                outcome = _with_sigterm(lambda: execute(tasks, backend, quiet=args.quiet, states=states))
    except (SweepError, RunBusy) as err:
        return fail(str(err))
    return _summarize(outcome, len(tasks), out)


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


def _summarize(outcome: SweepOutcome, total: int, out: Path) -> int:
    trained = sum(r.status == "done" for r in outcome.results.values())
    failed = outcome.failed
    if failed:
        print(f"sweep: failed runs: {', '.join(r.name for r in failed)} (each run's traceback: its error.txt)",
              file=sys.stderr)
    line = (f"sweep: {total} run{'s' if total != 1 else ''} in {hms(outcome.wall_s)}: {trained} trained, {len(outcome.skipped)} skipped "
            f"(already done), {len(failed)} failed")
    if outcome.interrupted:
        line += f", {total - trained - len(outcome.skipped) - len(failed)} not finished: interrupted; rerun " \
                f"the same command to resume"
        print(line, flush=True)
        return 130
    line += f" -> {out}" + ("" if failed else f" (next: duel2d-league report {out})")
    print(line, flush=True)
    return 1 if failed else 0
