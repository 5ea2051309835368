"""The study directory: its runs' CSVs and configs, their opponents, and the runs that are damaged.

A study directory holds ``study.toml`` (written by ``duel2d-league sweep``, study/grid.py) and, for
each method (group) and seed, a run directory ``<group>/seedNN/`` (agents/run/rundir.py); the
report needs only the runs' ``eval.csv`` files (``study.toml`` and each run's ``config.toml`` add
the expected grid and run length). :func:`load_study` reads it as a :class:`Study`, which the
report, compare, crossplay and gifs all read. A damaged run (agents/run/rundir.py says what damage
is) is kept apart, with what is wrong with it, and so is a run that its directory misnames: one
whose ``config.toml`` trains another method, group or seed than its ``<group>/seedNN`` says, or
more episodes than ``study.toml``'s (:func:`misnamed`), and a finished run that is a copy of
another (the same ``config.toml`` and ``eval.csv``), which is one run, counted once. A run with
fewer episodes than ``study.toml``'s is unfinished: a longer sweep has yet to extend it.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import shared_keys_of
from agents.methods import METHODS, EgoConfig
from agents.run.record import Segment
from agents.run.rundir import CONFIG_FILE, EVAL_FILE, RunDir
from agents.run.storage import DamagedFileError
from agents.vbrs import VBRSConfig
from duel2d.scripted import SCRIPTED
from league.policy import OpponentFileError, opponent_sha256
from study.grid import MAIN_METHODS, STUDY_FILE, SweepError, method_table, parse_group
from study.text import plural
from tomlconfig import ConfigError

SEED_DIR = re.compile(r"^seed(\d+)$")
GIF_DIR = "gifs"   # STUDY/gifs/<method>.gif, written by study.watch, linked by the report
DEFAULT_BETA_MAX = VBRSConfig().beta_max   # for a `vbrs` run whose config is not at hand


class StudyError(ValueError):
    """The directory is not a study; exit code 2."""


@dataclass
class RunData:
    group: str
    seed: int
    path: Path
    columns: dict[str, np.ndarray]
    target: int | None          # training episodes the run was asked for, where known
    done: bool                  # every evaluation point of the run is there (agents/run/rundir.py)
    wall_s: float | None = None  # its training time so far, across resumes (train.csv), where known
    opponent: tuple[str, str | None] = ("unknown", None)   # see opponent_of
    config: dict[str, Any] = field(default_factory=dict)   # its config.toml, where it has one
    provenance: tuple[Segment, ...] = ()   # its provenance.toml's segments

    @property
    def episodes(self) -> np.ndarray:
        return self.columns["episode"]

    @property
    def last_episode(self) -> int:
        return int(self.episodes[-1]) if self.episodes.size else -1

    @property
    def eval_every(self) -> int | None:
        return int(self.episodes[1] - self.episodes[0]) if self.episodes.size > 1 else None

    @property
    def finished(self) -> bool:
        """Whether the run has its last evaluation (true when the run length is not known)."""
        return self.done and self.episodes.size > 0


@dataclass
class Study:
    root: Path
    meta: dict[str, Any]
    runs: dict[str, dict[int, RunData]]     # group -> seed -> run
    groups: list[str]                       # expected and found, in report order
    seeds: list[int]                        # expected and found
    damaged: dict[str, dict[int, str]] = field(default_factory=dict)   # group -> seed -> what is wrong

    def finished(self, group: str) -> dict[int, RunData]:
        return {s: r for s, r in sorted(self.runs.get(group, {}).items()) if r.finished}


def _from_train(run_dir: RunDir, episodes: np.ndarray) -> tuple[dict[str, np.ndarray], float | None]:
    """What train.csv adds: dynamic VBRS's confidence c_k at the evaluation episodes (linear
    between updates) as the column ``confidence``, where the run has it, and the run's wall time."""
    try:
        train = run_dir.read_train() if run_dir.train_path.exists() else {}
    except DamagedFileError:
        return {}, None
    wall_s = float(train["wall_s"][-1]) if "wall_s" in train and train["wall_s"].size else None
    if "confidence" not in train or not train["confidence"].size or not episodes.size:
        return {}, wall_s
    return {"confidence": np.interp(episodes, train["episodes"], train["confidence"])}, wall_s


def opponent_of(config: dict, meta: dict) -> tuple[str, str | None]:
    """A run's opponent: its config.toml's ``[run] opponent`` and ``opponent_sha256`` (None where
    the run predates that key; "" for a scripted opponent), else study.toml's opponent."""
    run = config.get("run", {})
    if isinstance(run.get("opponent"), str):
        sha = run.get("opponent_sha256")
        return run["opponent"], sha if isinstance(sha, str) else None
    return (meta["opponent"], None) if isinstance(meta.get("opponent"), str) else ("unknown", None)


def describe_opponent(identity: tuple[str, str | None]) -> str:
    name, sha = identity
    if sha:
        return f"`{name}` (weights sha256 {sha})"
    return f"`{name}`" + (" (no sha256 recorded)" if sha is None and name not in SCRIPTED else "")


def opponent_key(identity: tuple[str, str | None]) -> str:
    """What tells opponents apart: an opponent file's weights sha256 (however its path is spelled), else the name."""
    name, sha = identity
    return sha or name


def opponents(study: Study) -> dict[tuple[str, str | None], list[str]]:
    """Each opponent of the finished runs, the runs the tables hold, with those runs (``group/seedNN``); runs
    that recorded one opponent file under two spellings of its path are under the first."""
    found: dict[tuple[str, str | None], list[str]] = {}
    first: dict[str, tuple[str, str | None]] = {}
    for group in study.groups:
        for seed, run in study.finished(group).items():
            identity = first.setdefault(opponent_key(run.opponent), run.opponent)
            found.setdefault(identity, []).append(f"{group}/seed{seed:02d}")
    return found


def study_opponent_identity(study: Study) -> tuple[str, str | None]:
    """The opponent that the study's finished runs recorded, else study.toml's (name, sha256)."""
    found = opponents(study)
    if found:
        return next(iter(found))
    sha = study.meta.get("opponent_sha256")
    return str(study.meta.get("opponent", "")), sha if isinstance(sha, str) else None


def check_opponent_file(root: Path, identity: tuple[str, str | None]) -> None:
    """StudyError in one line where the opponent file that runs recorded, found from the working directory, holds
    other weights than the sha256 they recorded (a relative path read from elsewhere than where the sweep ran)."""
    name, sha = identity
    if not sha or not Path(name).exists():
        return
    try:
        here = opponent_sha256(name)
    except OpponentFileError as err:
        raise StudyError(f"{root}: its opponent {name}: {err}") from None
    if here != sha:
        raise StudyError(f"{root}: its opponent {name} holds other weights here (sha256 {here[:12]}) than its runs "
                         f"trained against ({sha[:12]}); run from where the sweep ran")


def check_one_opponent(study: Study) -> None:
    """StudyError where the finished runs were trained against more than one opponent, or where their opponent's
    file, found from here, holds other weights than they recorded (:func:`check_opponent_file`)."""
    found = opponents(study)
    if len(found) > 1:
        raise StudyError(f"{study.root}: the finished runs have {len(found)} opponents; refusing to mix them in "
                         f"one table: " + "; ".join(f"{describe_opponent(o)}: {', '.join(names)}"
                                                    for o, names in found.items()))
    check_opponent_file(study.root, study_opponent_identity(study))


def game_of(config: dict[str, Any]) -> str:
    """A run's game, from its config.toml: the duel, or team duels of its ``team_size``."""
    size = config.get("team_size")
    return "the duel (duel_v0)" if size is None else f"team duels, {size} vs {size} (teams_v0)"


def games(study: Study) -> dict[str, list[str]]:
    """Each game that the finished runs played, with those runs (``group/seedNN``)."""
    found: dict[str, list[str]] = {}
    for group in study.groups:
        for seed, run in study.finished(group).items():
            found.setdefault(game_of(run.config), []).append(f"{group}/seed{seed:02d}")
    return found


def check_comparable(study: Study) -> None:
    """StudyError where the finished runs cannot share a table: more than one opponent
    (:func:`check_one_opponent`), or more than one game (duels and team duels, or two team sizes)."""
    check_one_opponent(study)
    found = games(study)
    if len(found) > 1:
        raise StudyError(f"{study.root}: the finished runs play {len(found)} games; refusing to mix them in one "
                         "table: " + "; ".join(f"{game}: {', '.join(names)}" for game, names in found.items()))


def misnamed(group: str, seed: int, config: dict[str, Any], meta: dict[str, Any]) -> str | None:
    """What in a run's config.toml disagrees with its directory ``<group>/seedNN`` and the study's study.toml,
    if anything: its method, the key its group varies (its method table, where study.toml has the
    hyperparameters), its seed, or more episodes than the study's."""
    run = config.get("run", {})   # what it does not record cannot disagree: the name is all there is
    try:
        method = parse_group(group)[0]
    except SweepError:
        method = None
    if method is not None and run.get("method", method) != method:
        return f"its {CONFIG_FILE} trains {run['method']!r}, not {group}'s {method}"
    if run.get("seed", seed) != seed:
        return f"its {CONFIG_FILE} trains seed {run['seed']!r}, not {seed}"
    episodes = meta.get("episodes")
    if isinstance(episodes, int) and isinstance(run.get("episodes"), int) and run["episodes"] > episodes:
        return f"its {CONFIG_FILE} trains {run['episodes']} episodes, more than the study's {episodes}"
    hyperparameters = meta.get("hyperparameters")
    if method is None or not isinstance(hyperparameters, dict):
        return None
    try:
        table = method_table(group, EgoConfig.from_dict(hyperparameters, STUDY_FILE, shared_keys_of(hyperparameters)))
    except (ConfigError, SweepError):
        return None   # a study.toml of another version: it cannot say what the group's table is
    name = METHODS[method].table
    if table is None or name is None:
        return None
    wanted = tomllib.loads(table.to_toml())
    stored = config.get(name, {})
    differ = [f"{key} {stored[key]!r}, not {value!r}" for key, value in wanted.items()
              if key in stored and stored[key] != value]
    if differ:
        return f"its {CONFIG_FILE} [{name}] is not {group}'s: " + ", ".join(differ)
    return None


def _group_order(name: str) -> tuple:
    try:
        method, beta = parse_group(name)
    except SweepError:
        return (2, 0.0, name)
    if beta is None:
        return (0, float(MAIN_METHODS.index(method)) if method in MAIN_METHODS else 99.0, name)
    return (1, beta, name)


def load_study(root: str | Path) -> Study:
    root = Path(root)
    if not root.is_dir():
        raise StudyError(f"{root}: no such directory")
    meta: dict[str, Any] = {}
    study_file = root / STUDY_FILE
    if study_file.is_file():
        try:
            meta = tomllib.loads(study_file.read_text())
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise StudyError(f"{study_file}: not readable ({err})") from None
    run_paths = sorted((p, int(match.group(1))) for p in root.glob("*/seed*") if (match := SEED_DIR.match(p.name))
                       and ((p / EVAL_FILE).exists() or RunDir(p).config_path.exists()))
    if not meta and not run_paths:
        raise StudyError(f"{root} is not a study: it has neither {STUDY_FILE} nor any <method>/seedNN/eval.csv "
                         f"(run duel2d-league sweep --out {root} first)")
    study_episodes = meta.get("episodes") if isinstance(meta.get("episodes"), int) else None
    runs: dict[str, dict[int, RunData]] = {}
    damaged: dict[str, dict[int, str]] = {}
    copies: dict[bytes, str] = {}   # a finished run's eval.csv and config.toml -> the first run that has them
    beta_max = dict(meta.get("beta_max", {}))
    for path, seed in run_paths:
        group = path.parent.name
        run_dir = RunDir(path)
        status = run_dir.status(episodes=study_episodes)  # the sweep's own test of a finished, intact run
        if status.kind == "damaged":
            damaged.setdefault(group, {})[seed] = status.note.replace(f"{run_dir.path}{os.sep}", "")
            continue
        config = run_dir.read_config() if run_dir.config_path.exists() else {}   # status read it: it is TOML
        problem = misnamed(group, seed, config, meta)
        if problem is None and status.kind == "done" and "seed" in config.get("run", {}):  # a resolved config
            name = f"{group}/seed{seed:02d}"
            first = copies.setdefault(run_dir.config_path.read_bytes() + run_dir.eval_path.read_bytes(), name)
            if first != name:
                problem = f"a copy of {first} (the same {CONFIG_FILE} and {EVAL_FILE}): one run, counted once"
        if problem is not None:
            damaged.setdefault(group, {})[seed] = problem
            continue
        columns = run_dir.read_eval(study_episodes)
        extra, wall_s = _from_train(run_dir, columns["episode"])
        columns.update(extra)
        target = run_dir.run_length(study_episodes)[0]
        # a run shorter than the study's episodes is one a longer sweep has yet to extend
        extended = study_episodes is None or target is None or target >= study_episodes
        runs.setdefault(group, {})[seed] = RunData(group, seed, path, columns, study_episodes if not extended else
                                                   target, status.kind == "done" and extended, wall_s,
                                                   opponent_of(config, meta), config, run_dir.read_provenance())
        vbrs = config.get("vbrs", {})
        if group not in beta_max and isinstance(vbrs.get("beta_max"), (int, float)):
            try:
                method, beta = parse_group(group)
            except SweepError:
                method, beta = None, None
            if method == "vbrs":
                beta_max[group] = float(vbrs["beta_max"])
    for group in runs:  # without study.toml and config.toml: the name says it (docs/model.md's 0.01 for vbrs)
        try:
            method, beta = parse_group(group)
        except SweepError:
            continue
        if method == "vbrs":
            beta_max.setdefault(group, DEFAULT_BETA_MAX if beta is None else beta)
    meta["beta_max"] = beta_max
    expected = [g for g in meta.get("methods", []) if isinstance(g, str)]
    found = set(runs) | set(damaged)
    groups = expected + sorted((g for g in found if g not in expected), key=_group_order)
    seeds = sorted({s for s in meta.get("seeds", []) if isinstance(s, int)}
                   | {s for by_seed in runs.values() for s in by_seed}
                   | {s for by_seed in damaged.values() for s in by_seed})
    return Study(root, meta, runs, groups, seeds, damaged=damaged)


def dynamic_groups(study: Study) -> list[tuple[str, float]]:
    """The groups of dynamic VBRS with their beta_max, by beta_max."""
    return sorted(((g, b) for g, b in study.meta["beta_max"].items() if g in study.groups), key=lambda item: item[1])


def damaged_runs(study: Study) -> list[tuple[str, str]]:
    """(``group/seedNN``, what is wrong) of every damaged run, in report order."""
    return [(f"{g}/seed{s:02d}", note) for g in study.groups for s, note in sorted(study.damaged.get(g, {}).items())]


def refuse_damage(study: Study, consequence: str, remedy: str) -> None:
    """StudyError naming every damaged run of the study, where it has any."""
    damaged = damaged_runs(study)
    if damaged:
        raise StudyError(f"{study.root}: {plural(len(damaged), 'damaged run')}, {consequence}: "
                         + "; ".join(f"{name}: {note}" for name, note in damaged) + f" ({remedy})")
