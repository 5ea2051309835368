"""A run's checkpoint, ``checkpoint.pt``: everything its resume needs, as typed records of plain data.

A :class:`Checkpoint` is what agents/run/runfiles.py writes after every iteration and
:meth:`agents.run.rundir.RunDir.read_checkpoint` reads back: the resolved config it was written
under, where the run stands (a :class:`RunPoint`: its rows of eval.csv and train.csv, its wall
time, its last win rate and its :class:`agents.cohort.RunSnapshot`), whether it is done and, for
a finished run, the point before its last rollout, which ended the run without the update that a
longer run makes (an extension goes on from there). A snapshot is what a cohort holds of one run:
its learner's state in single-run layouts (agents.learner.LearnerState), its generator, its
arenas, observations and opponent (agents/rollout.py) and its counters.

On disk a checkpoint is a tree of tensors, numbers, strings, None, lists and dicts only
(:meth:`Checkpoint.to_dict`), so that ``torch.load(weights_only=True)`` reads it without extra
globals and reading it never runs code: numpy arrays are stored as tensors, numpy generators
as their state dicts, torch generators as their state tensors, and the opponent as the state
that playing changes (agents/policystate.py), never as a pickled object. This module is the one
owner of that layout: :meth:`Checkpoint.from_dict` refuses a tree of another shape (ValueError).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch

from agents.cohort import Counters, RunSnapshot
from agents.learner import LearnerState

FORMAT, VERSION = "duel2d-league/checkpoint", 4  # a checkpoint of another format or version is refused


def _keys(data: Any, record: type, what: str) -> dict[str, Any]:
    """``data`` as the dict of ``record``'s fields; ValueError unless it has exactly those keys."""
    names = {f.name for f in fields(record)}
    if not isinstance(data, dict) or set(data) != names:
        found = sorted(map(str, data)) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{what}: expected {', '.join(sorted(names))}; found {found}")
    return data


def _typed(value: Any, kind: type | tuple[type, ...], what: str) -> Any:
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise ValueError(f"{what}: {value!r} is not of the type a checkpoint holds there")
    return value


def _snapshot_dict(snapshot: RunSnapshot) -> dict[str, Any]:
    learner = snapshot.learner
    return {"learner": {"components": learner.components, "extra": learner.extra}, "generator": snapshot.generator,
            "collector": snapshot.collector, "counters": vars(snapshot.counters).copy()}


def _snapshot(data: Any) -> RunSnapshot:
    values = _keys(data, RunSnapshot, "run")
    learner = _keys(values["learner"], LearnerState, "learner")
    counters = _keys(values["counters"], Counters, "counters")
    return RunSnapshot(LearnerState(_typed(learner["components"], dict, "learner.components"),
                                    _typed(learner["extra"], dict, "learner.extra")),
                       _typed(values["generator"], torch.Tensor, "generator"),
                       _typed(values["collector"], dict, "collector"),
                       Counters(**{name: _typed(value, int, f"counters.{name}") for name, value in counters.items()}))


@dataclass(frozen=True)
class RunPoint:
    """Where a run stands, as its checkpoint records it: its snapshot (None before its first
    iteration), the rows of eval.csv and train.csv that go with it, its wall time so far and its
    last evaluation's win rate."""

    run: RunSnapshot | None
    eval_rows: int
    train_rows: int
    wall_s: float
    last_win_rate: float

    def to_dict(self) -> dict[str, Any]:
        return {"run": None if self.run is None else _snapshot_dict(self.run), "eval_rows": self.eval_rows,
                "train_rows": self.train_rows, "wall_s": self.wall_s, "last_win_rate": self.last_win_rate}

    @classmethod
    def from_dict(cls, data: Any) -> RunPoint:
        values = _keys(data, cls, "point")
        rows = {key: _typed(values[key], int, key) for key in ("eval_rows", "train_rows")}
        if min(rows.values()) < 0:
            raise ValueError(f"row counts {rows} below 0")
        return cls(None if values["run"] is None else _snapshot(values["run"]), **rows,
                   wall_s=float(_typed(values["wall_s"], (int, float), "wall_s")),
                   last_win_rate=float(_typed(values["last_win_rate"], (int, float), "last_win_rate")))


@dataclass(frozen=True)
class Checkpoint:
    """A run's ``checkpoint.pt`` (the module docstring)."""

    config: str                     # the resolved config it was written under (config.toml's text)
    point: RunPoint
    done: bool
    before_last: RunPoint | None    # a finished run's point before its last rollout; None before it finishes

    def __post_init__(self) -> None:
        if self.done != (self.before_last is not None):
            raise ValueError("a finished run's checkpoint, and only that, keeps the point before its last rollout")

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "config": self.config, "point": self.point.to_dict(),
                "done": self.done, "before_last": None if self.before_last is None else self.before_last.to_dict()}

    @classmethod
    def from_dict(cls, data: Any) -> Checkpoint:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"not a run's checkpoint (no format tag {FORMAT!r})")
        if data.get("version") != VERSION:
            raise ValueError(f"a checkpoint of version {data.get('version')!r}; this code reads version {VERSION}")
        values = _keys({k: v for k, v in data.items() if k not in ("format", "version")}, cls, "checkpoint")
        before_last = None if values["before_last"] is None else RunPoint.from_dict(values["before_last"])
        return cls(_typed(values["config"], str, "config"), RunPoint.from_dict(values["point"]),
                   _typed(values["done"], bool, "done"), before_last)
