"""Ego training's driver: train (or resume, or extend) runs into their directories, in cohorts.

:func:`train_cohort` trains runs of one method and config against a frozen opponent (seat a
against seat b, docs/model.md §2, §4) as one computation (agents/cohort.py), each writing into
its ``out`` exactly the files it would write trained alone (agents/run/runfiles.py; the files and
their formats: agents/run/rundir.py); :func:`train_ego`, what ``train-ego`` runs, is a cohort of one.
The driver holds each run directory's lock (``.run.lock``) while it writes, so a second writer
of the same ``out`` is refused; refuses a run that cannot start (busy, damaged, of another
config) alone; and lets runs resumed at different iterations catch up, the ones behind alone,
so that a cohort steps together. Runs use ``torch.set_num_threads(torch_threads)`` (1 by
default): for 128-unit layers one thread is faster than several on this machine, and results
are then reproducible.

Runs of a :class:`agents.config.TeamTrainConfig` train team a of the team duels (docs/model.md §5.8) in a
:class:`agents.teams.TeamCohort`, with the same files, checkpoints and resume.

The command line and the league import the trainer's names from here.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.cohort import Cohort
from agents.config import TeamTrainConfig, TrainConfig
from agents.learner import LearnerState
from agents.methods import TrainError
from agents.opponents import opponent_identity
from agents.rollout import Policy
from agents.run.progress import Progress
from agents.run.provenance import append_segment, segment
from agents.run.record import RunRecord
from agents.run.runfiles import RunFiles, TrainedRun, tensorboard_writer, write_scalars
from agents.run.storage import RunDirError, writable_dir
from agents.teams import TeamCohort


def train_cohort(records: Sequence[RunRecord], outs: Sequence[str | Path], *, quiet: bool = False,
                 make_opponent: Callable[[int], Policy] | None = None,
                 on_iteration: Callable[[Cohort], None] | None = None, init_learner: LearnerState | None = None,
                 label: str | None = None, tensorboard: str | None = None, strict: bool = False) -> list[TrainedRun]:
    """Train (or resume) runs of one method, config and arena together, run ``records[i]`` into ``outs[i]`` (the
    files of agents/run/rundir.py, exactly as each would get them alone).

    A run that fails (a non-finite loss) stops alone: its ``error.txt`` says why and the
    others go on. A run that cannot start (its directory busy, damaged or holding another
    config) is refused alone, or, with ``strict``, raises before anything trains. Runs resumed
    at different iterations (a kill between two runs' checkpoints) first catch up, the ones
    behind alone, so that the cohort steps together.
    ``on_iteration(cohort)`` is called after each iteration's checkpoints (tests use it to
    stop part-way, as a kill would); ``init_learner`` (one run's learner state) warm-starts
    fresh runs, as the league's stages do.
    """
    first = records[0]
    if any((r.train, r.method_config, r.duel) != (first.train, first.method_config, first.duel) for r in records):
        raise TrainError("a cohort trains runs of one config and arena")
    writer = tensorboard_writer(tensorboard)
    try:
        dirs = [writable_dir(out) for out in outs]
    except RunDirError as err:
        raise TrainError(str(err)) from None
    hp = first.train
    torch.set_num_threads(hp.torch_threads)
    make_opponent = make_opponent or cohort_type(hp).opponent_factory(first.spec.opponent, hp, first.duel)
    identity = opponent_identity(make_opponent)
    for record in records:
        run = record.spec
        if run.opponent_sha256 not in ("", identity):
            raise TrainError(f"opponent {run.opponent!r}: its weights (sha256 {identity[:12]}) are not those the run "
                             f"was planned against ({run.opponent_sha256[:12]})")
    files = [RunFiles(record.with_spec(opponent_sha256=identity), out) for record, out in zip(records, dirs)]
    errors: dict[int, str] = {}   # why a run stopped: refused at the start, or failed while training
    reports: dict[int, str] = {}  # error.txt of a refused run: the refusal's traceback
    with ExitStack() as locks:
        for i, f in enumerate(files):
            try:  # a run that cannot start (busy, damaged, of another config) is refused alone
                locks.enter_context(f.dir.lock())
                f.open()
            except (TrainError, RunDirError) as err:
                if strict:
                    raise
                errors[i] = f"{type(err).__name__}: {err}"
                reports[i] = "".join(traceback.format_exception(err))
        opened = [f for i, f in enumerate(files) if i not in errors and not f.done]
        for f in opened:
            append_segment(f.dir.path, segment(f.counters.iteration, f.counters.episodes, len(opened), hp.precision))
        progress = Progress(sum(f.run.episodes for f in files),
                            label or f"{first.method} vs {first.spec.opponent} "
                                     + ",".join(f"s{f.run.seed}" for f in files), quiet,
                            done=sum(f.counters.episodes for f in files))
        try:
            while True:
                pending = [i for i, f in enumerate(files) if not f.done and i not in errors]
                if not pending:
                    break
                behind = min(files[i].counters.iteration for i in pending)
                group = [i for i in pending if files[i].counters.iteration == behind]
                errors.update(_train_group([files[i] for i in group], group, make_opponent, init_learner, progress,
                                           writer, on_iteration, one_iteration=len(group) < len(pending)))
        finally:
            progress.close()
            if writer is not None:
                writer.close()
    for i, error in errors.items():
        files[i].dir.error_path.write_text(reports.get(i, error + "\n"))
    return [f.result(errors.get(i)) for i, f in enumerate(files)]


def _train_group(files: list[RunFiles], indices: list[int], make_opponent: Callable[[int], Policy],
                 init_learner: LearnerState | None, progress: Progress, writer: Any,
                 on_iteration: Callable[[Cohort], None] | None, one_iteration: bool) -> dict[int, str]:
    """Train runs standing at one iteration as one cohort, to their ends (or one iteration); errors by index."""
    record = files[0].record
    cohort = cohort_type(record.train)([f.run for f in files], record.train, record.method_config, record.duel,
                                       make_opponent)
    for r, f in enumerate(files):
        if f.state is not None:
            try:
                cohort.load_run_state(r, f.state)
            except (ValueError, TypeError, KeyError, IndexError, RuntimeError) as err:  # a state of another shape
                raise TrainError(f"{f.dir.checkpoint_path}: not a checkpoint this learner can resume ({err}); delete "
                                 f"{f.dir.path} to start over") from None
        elif init_learner is not None:
            cohort.learner.load_run_state(r, init_learner)
    start = time.perf_counter()
    errors: dict[int, str] = {}
    while cohort.axis.active.any():
        training = cohort.axis.active.clone()
        results = cohort.iterate()
        wall = time.perf_counter() - start
        for r, (f, (train_row, eval_rows)) in enumerate(zip(files, results)):
            if cohort.errors[r] is not None:  # its state is not recorded: the checkpoint keeps the last sound one
                errors.setdefault(indices[r], f"{f.run.method} seed {f.run.seed}: {cohort.errors[r]}")
                continue
            if not training[r]:
                continue
            f.save_iteration(train_row, eval_rows, wall, cohort.run_state(r), cohort.finished(r))
            if writer is not None:
                write_scalars(writer, train_row, eval_rows, cohort.counters[r].env_steps)
        wins = [f.last_win for f in files if math.isfinite(f.last_win)]
        progress.show(sum(c.episodes for c in cohort.counters), sum(c.env_steps for c in cohort.counters),
                      float(np.mean(wins)) if wins else math.nan, float(cohort.learner.beta.mean()))
        if on_iteration is not None:
            on_iteration(cohort)
        if one_iteration:
            break
    for f in files:
        f.wall_before += time.perf_counter() - start
    return errors


def cohort_type(hp: TrainConfig) -> type[Cohort]:
    """The cohort that trains runs of ``hp``: a team's (agents/teams.py) or a duel's."""
    return TeamCohort if isinstance(hp, TeamTrainConfig) else Cohort


def train_ego(record: RunRecord, out: str | Path, *, quiet: bool = False, tensorboard: str | None = None,
              make_opponent: Callable[[int], Policy] | None = None,
              on_iteration: Callable[[Cohort], None] | None = None, init_learner: LearnerState | None = None,
              label: str | None = None) -> TrainedRun:
    """Train (or resume) one run into ``out``: a cohort of one; see :func:`train_cohort`."""
    trained = train_cohort([record], [out], quiet=quiet, make_opponent=make_opponent, on_iteration=on_iteration,
                           init_learner=init_learner, label=label, tensorboard=tensorboard, strict=True)[0]
    if trained.error:
        raise TrainError(f"{out}: {trained.error}")
    return trained
