"""One run's files while a cohort trains it: resumed or started, appended to, checkpointed.

:class:`RunFiles` writes a run's directory (its files and their formats: agents/run/rundir.py)
exactly as the run would write it trained alone: it starts the files anew, resumes from the
checkpoint (each CSV cut to the rows the checkpoint knows) or extends a finished run from the
state before its last rollout; then, every iteration, it appends the run's rows and writes its
checkpoint, and a finished run's final actor. A run of another config or opponent is refused
(:func:`check_resumable`). Its CSVs are append-only (:class:`CsvLog`). :class:`TrainedRun` is
what a run ended with. TensorBoard's scalars, when asked for, are written beside
(:func:`write_scalars`).
"""

from __future__ import annotations

import csv
import io
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from agents.cohort import Counters, Row, RunSnapshot
from agents.learner import LearnerState
from agents.methods import RunSpec, TrainError
from agents.networks import Actor
from agents.run.checkpoint import Checkpoint, RunPoint
from agents.run.record import RunRecord
from agents.run.rundir import RunDir, resume_differences, save_actor
from agents.run.storage import DamagedFileError, atomic_write, save_archive


def check_resumable(run_dir: RunDir, config_text: str) -> str:
    """What ``run_dir`` holds for a run of ``config_text``: "new" (nothing to resume), "resume", or
    "extend" (the same run, stored with fewer episodes: a run's first N episodes do not depend on
    its length); TrainError if it holds a different run."""
    if not run_dir.config_path.exists():
        return "new"
    stored, requested = run_dir.read_config(), tomllib.loads(config_text)
    differences, extends = resume_differences(stored, requested)
    stored_opponent = stored.get("run", {}).get("opponent_sha256")
    requested_opponent = requested.get("run", {}).get("opponent_sha256")
    if stored_opponent is not None and stored_opponent != requested_opponent:
        raise TrainError(f"{run_dir.path} trained against another opponent (weights sha256 "
                         f"{stored_opponent[:12] or 'none: a scripted one'}, now "
                         f"{str(requested_opponent)[:12] or 'none: a scripted one'}); refusing to resume. "
                         f"Use another --out, or delete it to start over.")
    if differences:
        raise TrainError(f"{run_dir.path} holds a run with a different config; refusing to resume. Differences: "
                         + "; ".join(differences) + ". Use another --out, or delete it to start over.")
    if not run_dir.checkpoint_path.exists():
        return "new"
    return "extend" if extends else "resume"


class CsvLog:
    """An append-only CSV whose header is fixed by its first row."""

    def __init__(self, path: Path):
        self.path = path
        self.rows = 0
        self.columns: list[str] | None = None

    def append(self, row: dict[str, Any]) -> None:
        new = self.columns is None
        columns = self.columns = list(row) if self.columns is None else self.columns
        with self.path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, columns)
            if new:
                writer.writeheader()
            writer.writerow(row)
        self.rows += 1

    def keep(self, rows: int) -> None:
        """Keep the header and the first ``rows`` rows, those the checkpoint knows (0: an empty file)."""
        lines: list[list[str]] = []
        if rows:
            remedy = f"delete {self.path.parent} to start that run from nothing"
            text_lines = self.path.read_text().splitlines(keepends=True)[:rows + 1] if self.path.exists() else []
            lines = list(csv.reader(text_lines))
            if len(lines) < rows + 1:
                raise DamagedFileError(f"{self.path} has {max(len(lines) - 1, 0)} rows, its checkpoint expects "
                                       f"{rows}; {remedy}")
            for number, (raw, cells) in enumerate(zip(text_lines, lines), start=1):
                if not raw.endswith("\n") or len(cells) != len(lines[0]):  # cut short after it was checkpointed
                    raise DamagedFileError(f"{self.path}, line {number}: a row cut short, which its checkpoint "
                                           f"recorded whole; {remedy}")
        self.rows = rows
        self.columns = lines[0] if lines else None
        text = io.StringIO(newline="")
        csv.writer(text).writerows(lines)
        atomic_write(self.path, text.getvalue().encode())


@dataclass
class TrainedRun:
    """What a run ended with: its status, counters, actor and learner state (a warm start's input)."""

    run: RunSpec
    out: Path
    status: str                  # "done" or "failed"
    counters: Counters
    learner_state: LearnerState | None
    actor: Actor | None
    error: str | None = None

    @property
    def episodes(self) -> int:
        return self.counters.episodes

    @property
    def env_steps(self) -> int:
        return self.counters.env_steps


class RunFiles:
    """One run's directory while a cohort trains it: its CSV logs, checkpoint, final actor and wall time."""

    def __init__(self, record: RunRecord, out: str | Path):
        self.record, self.run, self.hp, self.dir = record, record.spec, record.train, RunDir(out)
        self.config_text = record.to_toml()
        self.eval_log, self.train_log = CsvLog(self.dir.eval_path), CsvLog(self.dir.train_path)
        self.wall_before, self.last_win = 0.0, math.nan
        self.state: RunSnapshot | None = None   # where the run stands, once it has trained or resumed
        self.done = False
        self.saved: RunPoint = self._point()     # where the last checkpoint stands

    @property
    def counters(self) -> Counters:
        """Where the run stands (all 0 before its first iteration)."""
        return replace(self.state.counters) if self.state is not None else Counters()

    def _point(self) -> RunPoint:
        """Where the run stands now, as a checkpoint records it."""
        return RunPoint(self.state, self.eval_log.rows, self.train_log.rows, self.wall_before, self.last_win)

    def _go_to(self, point: RunPoint) -> None:
        self.eval_log.keep(point.eval_rows)
        self.train_log.keep(point.train_rows)
        self.state, self.wall_before, self.last_win = point.run, point.wall_s, point.last_win_rate
        self.saved = point

    def open(self) -> None:
        """Resume from the checkpoint (CSV rows cut to those it knows), extend a finished run from the
        point before its last rollout, or start the files anew."""
        how = check_resumable(self.dir, self.config_text)
        if how == "new":
            for log in (self.eval_log, self.train_log):
                log.keep(0)
            self.dir.provenance_path.unlink(missing_ok=True)  # started anew: the last attempt no longer counts
            atomic_write(self.dir.config_path, self.config_text.encode())
            return
        checkpoint = self.dir.read_checkpoint()
        self._go_to(checkpoint.point)
        self.done = checkpoint.done
        if how == "extend":
            if checkpoint.before_last is not None:  # its last rollout ended the run without an update: redo it
                self._go_to(checkpoint.before_last)
                self.done = False
            self.dir.actor_path.unlink(missing_ok=True)
            atomic_write(self.dir.config_path, self.config_text.encode())

    def save_iteration(self, train_row: Row | None, eval_rows: list[Row], wall: float, state: RunSnapshot,
               done: bool) -> None:
        """Append the iteration's rows, then checkpoint (rows first: a kill between the two redoes
        the iteration, which gives the same rows); a finished run also writes its final actor."""
        before = self.saved
        for row in eval_rows:
            row["wall_s"] = self.wall_before + wall
            self.eval_log.append(row)
            self.last_win = row["win_rate"]
        if train_row is not None:
            train_row["wall_s"] = self.wall_before + wall
            self.train_log.append(train_row)
        self.state, self.done = state, done
        self.saved = replace(self._point(), wall_s=self.wall_before + wall)
        # an extension goes on from before the last rollout, which a longer run would update on
        checkpoint = Checkpoint(self.config_text, self.saved, done, before if done else None)
        if done:
            save_actor(self.dir.actor_path, self.actor(), episodes=state.counters.episodes)
        save_archive(self.dir.checkpoint_path, checkpoint.to_dict())

    def actor(self) -> Actor:
        """The run's actor where it stands (after its first iteration)."""
        assert self.state is not None
        actor = Actor.from_config(self.hp)
        actor.load_state_dict(self.state.learner.actor)
        return actor

    def result(self, error: str | None = None) -> TrainedRun:
        """The run as its last recorded state left it (a run that failed before any: no actor)."""
        status = "failed" if error else "done"
        if self.state is None:
            return TrainedRun(self.run, self.dir.path, status, self.counters, None, None, error)
        return TrainedRun(self.run, self.dir.path, status, self.counters, self.state.learner, self.actor(), error)


def tensorboard_writer(logdir: str | None) -> Any:
    """A SummaryWriter for ``logdir``, or None; TrainError when tensorboard is not installed."""
    if logdir is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise TrainError("--tensorboard needs the tensorboard package: pip install 'duel2d-league[tensorboard]'"
                         ) from None
    return SummaryWriter(logdir)


def write_scalars(writer: Any, train_row: Row | None, eval_rows: list[Row], env_steps: int) -> None:
    """One iteration's rows as TensorBoard scalars, over env steps (and the win rate over episodes too)."""
    if train_row is not None:
        for key, value in train_row.items():
            if key not in ("iteration", "env_steps"):
                writer.add_scalar(f"train/{key}", value, env_steps)
    for row in eval_rows:
        for key in ("win_rate", "loss_rate", "draw_rate", "j_hat", "beta"):
            writer.add_scalar(f"eval/{key}", row[key], row["env_steps"])
        writer.add_scalar("eval/win_rate_by_episode", row["win_rate"], row["episode"])
