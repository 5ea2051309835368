"""A run directory: the files one training run writes, their formats, and the one place that reads them.

``train-ego`` (agents/train.py, a run's files written by agents/run/runfiles.py) writes, into its ``--out``:

- ``config.toml``: the resolved config (agents/run/record.py, ``RunRecord.to_toml``): the shared keys,
  ``[run]`` (with ``opponent_sha256``, the sha256 of the opponent's weights, "" for a scripted
  one) and the method's table;
- ``eval.csv``: one row per evaluation point (agents/evaluation.py), at episodes 0, e, 2e, ...
  (e = ``eval_every``) up to the run's last multiple of e: an evaluation runs each time the
  count of finished training episodes reaches a multiple of e, at episode 0 too (the untrained
  policy); ``env_steps`` is the training steps taken when it was reached (the policy changes
  only between rollouts, so evaluating after the rollout gives what evaluating at that step
  would). Columns :data:`EVAL_COLUMNS` and ``wall_s``: win, loss and draw rates, ``j_hat`` (the
  mean discounted return under the preset reward) and the ``beta`` of the last update (0 for a
  method without one);
- ``train.csv``: one row per update, iterations 1, 2, ...: ``iteration``, ``episodes``,
  ``env_steps``, ``beta``, the learner's statistics (losses, entropy, approx KL, clip fraction,
  each critic's explained variance, ...: agents/learner.py), ``train_win_rate``,
  ``episode_length`` and ``wall_s``;
- ``checkpoint.pt``: everything a resume needs, written after every iteration, as plain data
  (agents/run/checkpoint.py): the run's state (its learner's networks, optimisers and method state in
  single-run layouts, its generator, its arenas and its opponent's state, its counters), the CSV
  rows written so far and, for a finished run, the state before its last rollout (which ended
  the run without the update that a longer run makes, so that a larger ``episodes`` extends the
  run). Rerunning the same command resumes from it, in any cohort, and gives the same files as
  an uninterrupted run;
- ``actor.pt``: the final actor of a finished run, weights only (:meth:`RunDir.read_actor` reads
  it; ``league.load_policy`` and ``play --a RUN_DIR`` play it; a published study keeps it);
- ``provenance.toml``: where and how it trained, a segment per start or resume (the commit,
  torch and numpy, the CPU, the bf16 path, the cohort size: agents/run/provenance.py);
- ``error.txt``: why a run failed (a non-finite loss, or a refusal under a sweep);
- ``.run.lock``: held (:class:`DirLock`) by the one process that writes the run.

What a finished, intact run is, is decided here once, from the files a published study
keeps (``config.toml``, the CSVs and ``actor.pt``), and both the sweep and the report ask
:meth:`RunDir.status`. A damaged file is named, with its line, with what is wrong and what
to do. Damage is: an unreadable or non-finite cell, a rate outside [0, 1], win, loss and draw
rates that do not sum to 1, evaluation points out of order, a finished run (one with its ``actor.pt``)
whose eval.csv lacks evaluation points, and a last row cut short. The
one row cut short that is not damage is the half row a kill mid-append leaves in a run that
will resume: the trainer appends rows, then checkpoints, and a resume rewrites each CSV to
the rows its checkpoint knows, which cuts that row. Only the sweep, which is about to resume
the run, opens the checkpoint to tell; the report does not (see :meth:`RunDir.status`), so to
the report any row cut short is damage.

Every file but the CSVs is written whole or not at all (agents/run/storage.py), so a kill never
leaves half of it; the CSVs are appended to, a row per evaluation or update, so a kill can leave
half a row, which is the damage described above. ``checkpoint.pt`` and ``actor.pt`` are checked
``torch.save`` archives, read weights only (agents/run/storage.py): a flipped byte is refused
instead of trained on, and a file with pickled code in it is refused instead of run.
"""

from __future__ import annotations

import csv
import io
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import differing_keys
from agents.networks import Actor
from agents.run.checkpoint import VERSION as CHECKPOINT_VERSION
from agents.run.checkpoint import Checkpoint
from agents.run.record import RunRecord, Segment
from agents.run.storage import DamagedFileError, DirLock, RefusedFileError, RunDirError, load_archive, save_archive
from duel2d.physics import DuelConfig
from tomlconfig import ConfigError

CONFIG_FILE, EVAL_FILE, TRAIN_FILE = "config.toml", "eval.csv", "train.csv"
CHECKPOINT_FILE, ERROR_FILE, LOCK_FILE = "checkpoint.pt", "error.txt", ".run.lock"
ACTOR_FILE, ACTOR_FORMAT = "actor.pt", "duel2d-league/run-actor"
PROVENANCE_FILE = "provenance.toml"
EVAL_COLUMNS = ("episode", "env_steps", "win_rate", "loss_rate", "draw_rate", "j_hat", "beta")
RATE_COLUMNS = ("win_rate", "loss_rate", "draw_rate")
# The trainer writes rates at full precision (their sums are off by ~1e-16); a hand-made CSV may round them. Three
# rates rounded to RATE_DECIMALS decimals are each off by at most half a unit of the last, their sum by three halves.
RATE_DECIMALS = 3
RATE_SUM_TOLERANCE = 1.5 * 10.0 ** -RATE_DECIMALS + 1e-12


def save_actor(path: Path, actor: Actor, *, episodes: int) -> None:
    """A finished run's actor, weights only (plain tensors and values, safe to load anywhere), checksummed
    like every archive here: ``format``, ``network`` (the actor's layout), ``state_dict``, ``episodes``."""
    save_archive(path, {"format": ACTOR_FORMAT, "network": actor.layout(), "episodes": episodes,
                           "state_dict": {k: v.detach().clone() for k, v in actor.state_dict().items()}})


def resume_differences(stored: dict[str, Any], requested: dict[str, Any]) -> tuple[list[str], bool]:
    """What keeps a run of config ``stored`` from going on as ``requested`` (``table.key`` differences),
    and whether it is extended: requested with more episodes, all else equal (a run's first N episodes
    do not depend on its length). An opponent file is known by its weights (``[run] opponent_sha256``), not
    by how its path is spelled. A run from before ``[run] opponent_sha256`` existed matches a scripted
    opponent (named by ``opponent`` alone) but no opponent file."""
    run, wanted = dict(stored.get("run", {})), requested.get("run", {})
    extends = (isinstance(run.get("episodes"), int) and isinstance(wanted.get("episodes"), int)
               and wanted["episodes"] > run["episodes"])
    if extends:
        run["episodes"] = wanted["episodes"]
    if "opponent_sha256" not in run and wanted.get("opponent_sha256") == "":
        run["opponent_sha256"] = ""
    if run.get("opponent_sha256") and run.get("opponent_sha256") == wanted.get("opponent_sha256"):
        run["opponent"] = wanted.get("opponent")   # one opponent file, its path spelled another way (or moved)
    return differing_keys({**stored, "run": run}, requested), extends


# --- reading a run -----------------------------------------------------------------------

@dataclass(frozen=True)
class RunActor:
    """A run's trained actor (:meth:`RunDir.read_actor`): the network (its layout: ``actor.layout()``),
    the training episodes behind it and the arena that it trained in."""

    actor: Actor
    episodes: int
    arena: DuelConfig


@dataclass(frozen=True)
class RunStatus:
    """What a run directory holds.

    ``kind``: ``"new"`` (nothing to read), ``"partial"`` (intact, not finished), ``"done"``
    (intact and finished: every evaluation point the run's config asks for), ``"damaged"``
    (``note`` says what is wrong), or ``"other"`` (a run of another config).
    """

    kind: str
    episodes: int = 0       # the episode of the last evaluation point read
    note: str = ""


def read_csv_columns(path: Path, required: tuple[str, ...], finite: bool,
                     resume_rows: int | None = None) -> dict[str, np.ndarray]:
    """A CSV's columns as float arrays; DamagedFileError for a missing column, an unreadable row,
    or (``finite``) a non-finite cell.

    A last row cut short is damage too, but for one case: ``resume_rows``, the rows a resume
    from the run's checkpoint keeps, is given and the cut row lies beyond them; then it is
    the half row a kill mid-append leaves, the resume rewrites the file without it, and it is
    dropped here.
    """
    with path.open(newline="") as fh:
        text = fh.read()
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return {name: np.zeros(0) for name in required}
    header = rows[0]
    missing = [name for name in required if name not in header]
    if missing:
        raise DamagedFileError(f"{path}: not a {path.name} (no column {', '.join(missing)}; columns: "
                               f"{', '.join(header) or 'none'})")
    body = rows[1:]
    # csv.writer ends every row it writes with its line end: a row without one was cut, in its last cell perhaps
    half = bool(body) and (len(body[-1]) < len(header) or not text.endswith("\n"))
    if half and resume_rows is not None and len(body) - 1 >= resume_rows:
        body, half = body[:-1], False
    cut = ": cut short" + ("" if resume_rows is None else f", within the {resume_rows} rows the run's checkpoint keeps")

    def cut_short(line: int) -> str:
        return cut if half and line == len(body) + 1 else ""

    values = np.empty((len(body), len(header)))
    for i, row in enumerate(body, start=2):
        try:
            if len(row) != len(header):
                raise ValueError(f"{len(row)} cells, the header has {len(header)}{cut_short(i)}")
            if cut_short(i):
                raise ValueError(f"no line end{cut_short(i)}")
            values[i - 2] = [float(cell) for cell in row]
        except ValueError as err:
            raise DamagedFileError(f"{path}, line {i}: unreadable row ({err})") from None
        if finite and not np.isfinite(values[i - 2]).all():
            bad = [header[j] for j in np.flatnonzero(~np.isfinite(values[i - 2]))]
            raise DamagedFileError(f"{path}, line {i}: non-finite {', '.join(bad)}")
    return {name: values[:, j] for j, name in enumerate(header)}


def check_rates(path: Path, columns: dict[str, np.ndarray]) -> None:
    """DamagedFileError at the first row with a rate outside [0, 1], or whose win, loss and draw
    rates do not sum to 1 (within :data:`RATE_SUM_TOLERANCE`, which rates written to
    :data:`RATE_DECIMALS` decimals or more meet): every evaluation episode ends in exactly one of the three."""
    rates = np.stack([columns[name] for name in RATE_COLUMNS], axis=1)
    outside = np.flatnonzero(((rates < 0) | (rates > 1)).any(axis=1))
    sums = rates.sum(axis=1)
    unsummed = np.flatnonzero(np.abs(sums - 1) > RATE_SUM_TOLERANCE)
    first = min([*outside[:1], *unsummed[:1]], default=None)
    if first is None:
        return
    if first in outside:
        bad = ", ".join(f"{name} {rates[first, j]:g}" for j, name in enumerate(RATE_COLUMNS)
                        if not 0 <= rates[first, j] <= 1)
        raise DamagedFileError(f"{path}, line {first + 2}: {bad} outside [0, 1]")
    raise DamagedFileError(f"{path}, line {first + 2}: win, loss and draw rates sum to {sums[first]:.12g}, not 1 "
                           f"(off by {abs(sums[first] - 1):.3g}; rates rounded to {RATE_DECIMALS} decimals are off by "
                           f"at most {RATE_SUM_TOLERANCE:.3g})")


class RunDir:
    """The files of one run (see the module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    config_path = property(lambda self: self.path / CONFIG_FILE)
    provenance_path = property(lambda self: self.path / PROVENANCE_FILE)
    eval_path = property(lambda self: self.path / EVAL_FILE)
    train_path = property(lambda self: self.path / TRAIN_FILE)
    checkpoint_path = property(lambda self: self.path / CHECKPOINT_FILE)
    error_path = property(lambda self: self.path / ERROR_FILE)
    actor_path = property(lambda self: self.path / ACTOR_FILE)

    def lock(self) -> DirLock:
        """The run's lock: every writer of the directory holds it (RunBusy for a second one)."""
        return DirLock(self.path / LOCK_FILE, f"run directory {self.path}")

    def read_config(self) -> dict[str, Any]:
        """config.toml as parsed TOML, for a reader that must take any version of it (a study's report)."""
        try:
            with self.config_path.open("rb") as fh:
                return tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            raise DamagedFileError(f"{self.config_path}: not readable as TOML ({err})") from None

    def read_record(self) -> RunRecord:
        """The run's record, from its config.toml, with its provenance; RunDirError where there is no config,
        DamagedFileError where it is not a run's resolved config or its provenance.toml does not read."""
        return replace(self._config_record(), provenance=self.read_provenance())

    def _config_record(self) -> RunRecord:
        """The record of config.toml alone, for a reader that needs no provenance (an actor to play)."""
        if not self.config_path.is_file():
            raise RunDirError(f"{self.path}: not a train-ego run directory (no {CONFIG_FILE})")
        try:
            return RunRecord.from_dict(self.read_config(), str(self.config_path))
        except ConfigError as err:
            raise DamagedFileError(str(err)) from None

    def read_provenance(self) -> tuple[Segment, ...]:
        """Where and how the run trained, a segment per start or resume, oldest first; none where it has no
        provenance.toml (a run from before it). DamagedFileError for one that does not read."""
        if not self.provenance_path.is_file():
            return ()
        try:
            segments = tomllib.loads(self.provenance_path.read_text()).get("segment", [])
            return tuple(Segment.from_dict(entry, str(self.provenance_path)) for entry in segments)
        except (tomllib.TOMLDecodeError, ConfigError, TypeError, AttributeError) as err:
            raise DamagedFileError(f"{self.provenance_path}: not a run's provenance ({err})") from None

    def run_length(self, episodes: int | None = None, eval_every: int | None = None
                   ) -> tuple[int | None, int | None]:
        """(training episodes, eval_every) from config.toml; the arguments where it has none."""
        if self.config_path.exists():
            config = self.read_config()
            episodes, eval_every = config.get("run", {}).get("episodes"), config.get("eval_every")
            if not isinstance(episodes, int) or not isinstance(eval_every, int) or eval_every < 1:
                raise DamagedFileError(f"{self.config_path}: no [run] episodes or eval_every")
        return episodes, eval_every

    def _planned(self, found: np.ndarray, episodes: int | None, eval_every: int | None) -> np.ndarray | None:
        """The episodes of every evaluation point of the whole run: 0, e, ..., its last (None: the
        run's length is not known). e is taken from the first two rows when no config says it."""
        episodes, every = self.run_length(episodes, eval_every)
        if every is None:
            every = int(found[1] - found[0]) if found.size > 1 and found[1] > found[0] else None
        if episodes is None or every is None:
            return None
        return np.arange(0, episodes // every * every + 1, every, dtype=float)

    def read_eval(self, episodes: int | None = None, eval_every: int | None = None,
                  resume_rows: int | None = None) -> dict[str, np.ndarray]:
        """eval.csv's columns, checked: finite cells, rates in [0, 1] that sum to 1, evaluation points
        0, e, 2e, ... in order, none past the run's length. Run length and e come from config.toml,
        else from the arguments; ``resume_rows``: see :func:`read_csv_columns`."""
        columns = read_csv_columns(self.eval_path, EVAL_COLUMNS, finite=True, resume_rows=resume_rows)
        check_rates(self.eval_path, columns)
        found = columns["episode"]
        planned = self._planned(found, episodes, eval_every)
        if planned is None:  # the spacing of the rows is all there is to check against
            every = found[1] - found[0] if found.size > 1 else 1.0
            planned = np.arange(found.size) * every
        if found.size > planned.size:
            raise DamagedFileError(f"{self.eval_path}: {found.size} rows, more than the {planned.size} evaluation "
                                   f"points of the run (a repeated row?)")
        wrong = np.flatnonzero(found != planned[:found.size])
        if wrong.size:
            i = int(wrong[0])
            raise DamagedFileError(f"{self.eval_path}, line {i + 2}: episode {found[i]:g} where the evaluation at "
                                   f"episode {planned[i]:g} belongs (a repeated or missing row?)")
        return columns

    def read_train(self, resume_rows: int | None = None) -> dict[str, np.ndarray]:
        """train.csv's columns (NaN allowed: a statistic with no data that iteration), iterations 1, 2, ...;
        ``resume_rows``: see :func:`read_csv_columns`."""
        columns = read_csv_columns(self.train_path, ("iteration",), finite=False, resume_rows=resume_rows)
        if not np.array_equal(columns["iteration"], np.arange(1, columns["iteration"].size + 1)):
            raise DamagedFileError(f"{self.train_path}: iterations are not 1, 2, ... in order (a repeated row?)")
        return columns

    def read_checkpoint(self) -> Checkpoint:
        """The run's checkpoint (agents/run/checkpoint.py), read weights-only (nothing in it runs);
        DamagedFileError for one that is damaged, refused or of another layout."""
        remedy = f"delete {self.path} to start that run from nothing"
        try:
            saved = load_archive(self.checkpoint_path, remedy)
        except RefusedFileError as err:
            raise RefusedFileError(f"{err} (a checkpoint written before version {CHECKPOINT_VERSION} pickled the "
                                   f"run's opponent: finish that run with the code that wrote it)") from None
        try:
            return Checkpoint.from_dict(saved)
        except ValueError as err:
            raise DamagedFileError(f"{self.checkpoint_path}: not a checkpoint this code resumes ({err}); {remedy}"
                                   ) from None

    def resume_rows(self) -> tuple[int, int]:
        """(eval.csv rows, train.csv rows) that a resume from the checkpoint keeps; DamagedFileError
        for a checkpoint that does not read."""
        point = self.read_checkpoint().point
        return point.eval_rows, point.train_rows

    def read_actor(self) -> RunActor:
        """The run's trained actor: a finished run's ``actor.pt``, else its checkpoint's (where training
        stands), with the arena of its ``config.toml``. RunDirError for a directory that has neither
        file or no config, DamagedFileError for a file that does not read."""
        record = self._config_record()   # a damaged provenance.toml does not keep an actor from playing
        layout: Any   # as read from the file: checked by building the network
        weights: Any
        episodes: Any
        if self.actor_path.is_file():
            path = self.actor_path
            saved = load_archive(path, "train the run again, or delete the file to play its checkpoint")
            if not isinstance(saved, dict) or saved.get("format") != ACTOR_FORMAT:
                raise DamagedFileError(f"{path}: not a run's actor file (no format tag {ACTOR_FORMAT!r})")
            layout, weights, episodes = (saved.get(key) for key in ("network", "state_dict", "episodes"))
        elif self.checkpoint_path.is_file():
            path, run = self.checkpoint_path, self.read_checkpoint().point.run
            if run is None:
                raise DamagedFileError(f"{path}: holds no trained actor yet")
            layout = Actor.from_config(record.train).layout()  # a team run's reads its team's inputs
            weights, episodes = run.learner.actor, run.counters.episodes
        else:
            raise RunDirError(f"{self.path}: not a train-ego run directory (no {ACTOR_FILE} or {CHECKPOINT_FILE})")
        try:
            actor = Actor(**layout)
            actor.load_state_dict(weights)
            return RunActor(actor.eval(), int(episodes), record.duel)
        except (TypeError, ValueError, RuntimeError, KeyError) as err:
            raise DamagedFileError(f"{path}: its network does not load: {err}") from None

    def status(self, config_text: str | None = None, *, episodes: int | None = None,
               eval_every: int | None = None) -> RunStatus:
        """Whether the run is new, partial, done, damaged, or (``config_text`` given) of another
        config. ``episodes`` and ``eval_every`` stand in for a config.toml the run lacks; a run of
        unknown length counts as done.

        With ``config_text`` (a sweep, about to resume the run) and a checkpoint, the checkpoint
        is read (weights only, as the resume reads it): a row the resume cuts is no damage, and CSVs
        with fewer rows than the checkpoint knows are. Without (the report), the checkpoint is never
        opened: a published study has none.
        """
        if not self.config_path.exists() and not self.eval_path.exists():
            return RunStatus("new")
        try:
            extends = False
            if config_text is not None:
                differences, extends = resume_differences(self.read_config(), tomllib.loads(config_text))
                if differences:
                    return RunStatus("other", note="a run of another config: " + "; ".join(differences))
            resume = self.resume_rows() if config_text is not None and self.checkpoint_path.exists() else None
            eval_rows, train_rows = resume or (None, None)
            found = self.read_eval(episodes, eval_every, eval_rows)["episode"]
            train = self.read_train(train_rows) if self.train_path.exists() else None
            planned = self._planned(found, episodes, eval_every)
        except FileNotFoundError as err:
            return RunStatus("damaged", note=f"{self.path / Path(err.filename).name} is missing")
        except (OSError, DamagedFileError) as err:
            return RunStatus("damaged", note=str(err))
        if self.actor_path.is_file() and planned is not None and found.size < planned.size:
            # actor.pt is written once the last evaluation point is: its rows are lost, not yet to come
            return RunStatus("damaged", note=f"{self.eval_path} has {found.size} of the {planned.size} evaluation "
                                             f"points of a finished run (it has its {ACTOR_FILE}): rows were lost")
        if resume is not None:
            for path, have, known in ((self.eval_path, found.size, resume[0]),
                                      (self.train_path, 0 if train is None else train["iteration"].size, resume[1])):
                if have < known:
                    return RunStatus("damaged", note=f"{path} has {have} rows, its checkpoint expects {known}")
        done = not extends and found.size > 0 and (planned is None or found.size == planned.size)
        return RunStatus("done" if done else "partial", int(found[-1]) if found.size else 0)
