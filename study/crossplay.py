"""``duel2d-league crossplay STUDY``: a study's final policies against a field of opponents they never trained against.

A win rate against the one opponent a policy trained on cannot show that a method steers it
toward strategically advantageous behaviour; games against unseen opponents can. Every
finished run of the study (``<group>/seedNN``, as ``duel2d-league report`` reads the study)
plays its final ``actor.pt`` in seat a against each member of the field in seat b:

- the field: the opponent files of ``--field`` (a file, or a directory whose ``*.pt``
  opponent files, and those of its ``hardening/``, are all taken, as the tournament collects
  a league's players; a train-ego run directory plays its ``actor.pt``), then the scripted
  policies of :data:`duel2d.scripted.SCRIPTED` unless ``--no-scripted``; a network that
  appears twice (the same ``weights_digest``) plays once, under its first name;
- a run never meets its own training opponent: a field member whose weights digest is the
  run's ``[run] opponent_sha256``, or whose scripted name is its ``[run] opponent``, is left
  out for that run (a run from before the digest was recorded is matched by the opponent's
  path instead); nor, when it trained against a mixture (league.policy.MixturePolicy) whose
  file is found from the working directory, where the sweep ran, any of its members. A file
  found there that holds other weights than the runs recorded is refused;
- seeds: field member j (0-based, in field order) is played in arenas ``seed + 100003 j + i``,
  i < ``episodes``, by every run alike. The run's policy samples its actions with the torch
  seed ``SeedSequence([seed, j, s, 0])`` and the opponent (a network's torch generator, a
  scripted policy's numpy generator) with ``SeedSequence([seed, j, s, 1])``, s the run's seed
  number: runs of every method with the same seed number meet each opponent in the same arenas
  with the same sampling seeds, the common random numbers that the seed-paired tests pair.
  All runs play an opponent in one batch, each run's games exactly those it would play alone.

It first says how many games it will play (those of the pairings that no earlier row stands for),
then plays them on one torch thread (league.play.torch_threads), as training does. It writes into
``--out`` (default ``STUDY/crossplay/``) ``crossplay.csv``: one row per run and
field member it played (group, seed, opponent, games, wins, losses, draws; a left-out pairing has
no row), and what identifies the games: the member's field index, the arena seed, the run's and
the member's weights sha256. It is rewritten atomically after each field member, so that a killed
cross-play resumes where it stopped, and a rerun with more runs (another group finished) or more
members plays only the pairings it has no row for; at the end it holds exactly the rows of this
command. :func:`crossplay` returns a :class:`CrossplayResult`; ``CROSSPLAY.md`` and
``crossplay.png``, its tables and heatmap, are study.report.crossplay's.

Runs without ``actor.pt``, unfinished, damaged or trained in another arena are skipped and
named. A row is reused only when all its identifying columns match; the games it stands for are
the same either way (a run's games do not depend on the runs it is batched with).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.methods import SEED_MAX
from agents.networks import Actor, ActorPolicy, weights_digest
from agents.rollout import PolicyBlocks
from agents.run.progress import StatusLine, hms
from agents.run.rundir import ACTOR_FILE, RunDir
from agents.run.storage import atomic_write, writable_dir
from duel2d.match import BatchPolicy, play_episodes
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy
from league.harden import HARDENING_DIR
from league.play import torch_threads
from league.policy import MixturePolicy, OpponentFileError, load_opponent_policy, load_policy
from league.tournament import HARDENED_PATTERN, SNAPSHOT_PATTERN, distinct_networks
from study.studydir import Study, check_opponent_file, damaged_runs, load_study
from study.text import plural

CROSSPLAY_DIR = "crossplay"
CSV_FILE = "crossplay.csv"
CSV_COLUMNS = ("group", "seed", "opponent", "games", "wins", "losses", "draws",
               "field_index", "field_seed", "actor_sha256", "opponent_sha256")
ARENA = DuelConfig()         # cross-play's games are played in configs/duel2d.toml's arena
OPPONENT_STRIDE = 100_003   # the tournament's: the arenas of two field members never overlap below that many games


class CrossplayError(ValueError):
    """A field or study that cross-play cannot use; exit code 2."""


@dataclass(frozen=True)
class Member:
    """One player of the field: ``make(seed)`` builds it sampling with ``seed``."""

    name: str
    make: Callable[[int], BatchPolicy]
    digest: str            # "" for a scripted policy
    path: Path | None      # None for a scripted policy


@dataclass(frozen=True)
class Run:
    group: str
    seed: int
    actor: Actor
    opponent: str            # [run] opponent: a scripted name or a path
    opponent_sha256: str | None
    opponent_members: frozenset[str] = frozenset()  # the weights digests of a mixture opponent's members

    @property
    def name(self) -> str:
        return f"{self.group}/seed{self.seed:02d}"

    def spared(self, member: Member) -> bool:
        """Whether ``member`` is the opponent this run trained against."""
        if member.path is None:
            return member.name == self.opponent
        if self.opponent_sha256:
            return member.digest == self.opponent_sha256 or member.digest in self.opponent_members
        # Runs from before the digest was recorded name their opponent by the path they loaded (a relative one
        # read from the working directory, where the sweep ran).
        return self.opponent_sha256 is None and Path(self.opponent).resolve() == member.path.resolve()


# --- the field and the runs --------------------------------------------------------------

def league_order(path: Path) -> tuple:
    """Snapshots, then hardened Bs, each by number, then the rest (``opponent.pt``, a copy of the last of
    them, so that the numbered name is the one that plays)."""
    for rank, pattern in enumerate((SNAPSHOT_PATTERN, HARDENED_PATTERN)):
        match = pattern.search(path.name)
        if match:
            return rank, int(match.group(1)), path.name
    return 2, 0, path.name


def field_files(path: Path) -> list[Path]:
    """The opponent files a ``--field`` argument stands for."""
    if not path.exists():
        raise CrossplayError(f"field: {path}: no such file or directory")
    if path.is_file() or RunDir(path).actor_path.is_file():
        return [path]
    found = [p for folder in (path, path / HARDENING_DIR) if folder.is_dir()
             for p in sorted(folder.glob("*.pt"), key=league_order) if p.is_file()]
    if not found:
        raise CrossplayError(f"field: {path}: no *.pt opponent files in it")
    return found


def collect_field(paths: list[str], scripted: bool) -> tuple[list[Member], list[str]]:
    """The field in order and a line for each file left out as a network already in it."""
    try:
        networks, repeats = distinct_networks([p for arg in paths for p in field_files(Path(arg))], set(SCRIPTED),
                                              ARENA)
    except OpponentFileError as err:
        raise CrossplayError(f"field: {err}") from None
    members = [Member(name, _network(actor), digest, path) for name, path, actor, digest in networks]
    notes = [f"{path}: the same network as `{name}`, which plays once" for path, name in repeats]
    if scripted:
        members += [Member(name, _scripted(name), "", None) for name in SCRIPTED]
    if not members:
        raise CrossplayError("the field is empty: give --field opponent files, or leave out --no-scripted")
    return members, notes


def _network(actor: Actor) -> Callable[[int], BatchPolicy]:
    return lambda seed: ActorPolicy(actor, seed=seed)


def _scripted(name: str) -> Callable[[int], BatchPolicy]:
    return lambda seed: make_policy(name, seed, ARENA)


def mixture_members(opponent: str, sha: str | None) -> frozenset[str]:
    """The members' weights digests of a run's opponent file, read from the working directory, when it is
    the mixture whose identity the run recorded; else none."""
    path = Path(opponent)
    if not sha or not path.is_file():
        return frozenset()
    try:
        policy = load_opponent_policy(path, env_config=ARENA)
    except OpponentFileError:
        return frozenset()
    if not isinstance(policy, MixturePolicy) or policy.weights_sha256 != sha:
        return frozenset()
    return frozenset(weights_digest(member.actor) for member in policy.members)


def collect_runs(study: Study) -> tuple[list[Run], list[tuple[str, str]]]:
    """The finished runs that have a final actor, and (``group/seedNN``, why) of each run skipped."""
    runs, skipped = [], [(name, f"damaged ({note})") for name, note in damaged_runs(study)]
    members: dict[tuple[str, str | None], frozenset[str]] = {}  # one read of each opponent file
    for group in study.groups:
        for seed, data in sorted(study.runs.get(group, {}).items()):
            name = f"{group}/seed{seed:02d}"
            if not data.finished:
                skipped.append((name, "not finished"))
                continue
            run_dir = RunDir(data.path)
            if not run_dir.actor_path.is_file():
                skipped.append((name, f"no {ACTOR_FILE}"))
                continue
            try:
                actor = load_policy(data.path, env_config=ARENA).actor  # refused where it trained in another arena
            except OpponentFileError as err:
                skipped.append((name, str(err)))
                continue
            opponent, sha = data.opponent
            if (opponent, sha) not in members:
                check_opponent_file(study.root, data.opponent)   # a file found here that holds other weights
                members[opponent, sha] = mixture_members(opponent, sha)
            runs.append(Run(group, seed, actor, opponent, sha, members[opponent, sha]))
    return runs, skipped


# --- the games ---------------------------------------------------------------------------

def sampling_seeds(seed: int, member: int, run_seed: int) -> tuple[int, int]:
    """(the run's policy's, the opponent's) sampling seeds for run seed ``run_seed`` against field member ``member``."""
    words = [np.random.SeedSequence([seed, member, run_seed, seat]).generate_state(1)[0] for seat in (0, 1)]
    return int(words[0]), int(words[1])


GameKey = tuple[str, int, str, int, int, int, str, str]


@dataclass(frozen=True)
class Row:
    group: str
    seed: int
    opponent: str
    games: int
    wins: int
    losses: int
    draws: int
    field_index: int
    field_seed: int
    actor_sha256: str
    opponent_sha256: str    # "" for a scripted policy

    @property
    def key(self) -> GameKey:
        """What fixes the games of this row (the results aside)."""
        return (self.group, self.seed, self.opponent, self.games, self.field_index, self.field_seed,
                self.actor_sha256, self.opponent_sha256)


def read_played(path: Path) -> tuple[dict[GameKey, Row], str | None]:
    """The rows of an earlier ``crossplay.csv`` by their games, and a note when one is there but unusable."""
    if not path.is_file():
        return {}, None
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != CSV_COLUMNS:
                return {}, f"{path}: not of this version's columns; every game is played again"
            rows = [Row(r["group"], int(r["seed"]), r["opponent"], int(r["games"]), int(r["wins"]), int(r["losses"]),
                        int(r["draws"]), int(r["field_index"]), int(r["field_seed"]), r["actor_sha256"],
                        r["opponent_sha256"]) for r in reader]
    except (OSError, ValueError, TypeError, csv.Error) as err:
        return {}, f"{path}: unreadable ({err}); every game is played again"
    return {row.key: row for row in rows}, None


def pairings(runs: list[Run], field: list[Member], episodes: int, seed: int) -> list[list[tuple[Run, GameKey]]]:
    """For each field member, the runs that play it (not those it trained), each with the key of its games."""
    digests = {run.name: weights_digest(run.actor) for run in runs}
    return [[(run, (run.group, run.seed, member.name, episodes, j, seed, digests[run.name], member.digest))
             for run in runs if not run.spared(member)] for j, member in enumerate(field)]


def play_field(runs: list[Run], field: list[Member], episodes: int, seed: int,
               played: dict[GameKey, Row] | None = None, save: Callable[[list[Row]], None] | None = None,
               progress: Callable[[int, str, int], None] | None = None) -> list[Row]:
    """Every run against every field member it did not train against, one batch per member; a pairing
    whose row is in ``played`` is not played again. After each member that played games, ``save``
    gets the rows so far with the rows of ``played`` still to come."""
    played = played or {}
    rows: list[Row] = []
    reused = 0
    for j, (member, pairs) in enumerate(zip(field, pairings(runs, field, episodes, seed))):
        players, keys = [run for run, _ in pairs], [key for _, key in pairs]
        todo = [run for run, key in zip(players, keys) if key not in played]
        results = {}
        if todo:
            seeds = [sampling_seeds(seed, j, run.seed) for run in todo]
            ours = PolicyBlocks([ActorPolicy(run.actor, seed=s) for run, (s, _) in zip(todo, seeds)], episodes)
            theirs = PolicyBlocks([member.make(s) for _, s in seeds], episodes)
            base = seed + OPPONENT_STRIDE * j
            arenas = [base + i for i in range(episodes)] * len(todo)
            played_games = play_episodes(ours, theirs, len(arenas), arenas, config=ARENA)
            outcome = played_games.outcome.reshape(len(todo), episodes)
            for run, games in zip(todo, outcome):
                wins, losses = int(np.sum(games == 1)), int(np.sum(games == -1))
                results[run.name] = (wins, losses, episodes - wins - losses)
        for run, key in zip(players, keys):
            if run.name in results:
                wins, losses, draws = results[run.name]
                rows.append(Row(run.group, run.seed, member.name, episodes, wins, losses, draws, j, seed,
                                key[6], member.digest))
            else:
                rows.append(played[key])
                reused += 1
        if todo and save is not None:
            done = {row.key for row in rows}
            save(rows + [row for key, row in played.items() if key not in done])
        if progress is not None:
            progress(j + 1, member.name, reused)
    order = {(run.group, run.seed): i for i, run in enumerate(runs)}
    return sorted(rows, key=lambda r: order[r.group, r.seed])   # stable: each run's rows stay in field order


def csv_text(rows: list[Row]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows([getattr(row, c) for c in CSV_COLUMNS] for row in rows)
    return buffer.getvalue()


def field_rates(rows: list[Row], groups: list[str]) -> dict[str, dict[str, dict[int, float]]]:
    """``win_rate`` and ``loss_rate`` -> group -> seed -> the run's rate over all its field games."""
    totals: dict[tuple[str, int], list[int]] = {}
    for row in rows:
        games, wins, losses = totals.setdefault((row.group, row.seed), [0, 0, 0])
        totals[row.group, row.seed] = [games + row.games, wins + row.wins, losses + row.losses]
    rates: dict[str, dict[str, dict[int, float]]] = {key: {g: {} for g in groups} for key in ("win_rate", "loss_rate")}
    for (group, seed), (games, wins, losses) in totals.items():
        rates["win_rate"][group][seed] = wins / games
        rates["loss_rate"][group][seed] = losses / games
    return rates


@dataclass(frozen=True)
class CrossplayResult:
    """What :func:`crossplay` played, with what it was asked (study.report.crossplay renders it)."""

    study: Study
    field_paths: list[str]           # the --field arguments
    episodes: int
    seed: int
    scripted: bool
    out: Path                        # where crossplay.csv is
    field: list[Member]
    runs: list[Run]
    rows: list[Row]
    notes: list[str]                 # a line for each field file left out as a network already in it
    skipped: list[tuple[str, str]]   # (``group/seedNN``, why) of each run that did not play
    reused: int                      # rows taken from an earlier crossplay.csv instead of played

    @property
    def groups(self) -> list[str]:
        """The study's groups that have runs that played, in report order."""
        return [g for g in self.study.groups if any(r.group == g for r in self.runs)]

    @property
    def rates(self) -> dict[str, dict[str, dict[int, float]]]:
        """:func:`field_rates` of the rows."""
        return field_rates(self.rows, self.groups)


def crossplay(study_dir: str | Path, field_paths: list[str], *, episodes: int, seed: int, scripted: bool = True,
              out: str | Path | None = None, quiet: bool = True,
              message: Callable[[str], None] | None = None) -> CrossplayResult:
    """Play the study's runs against the field, ``episodes`` games per pairing from the arena seed ``seed``
    (module docstring), into ``out``'s crossplay.csv; returns what was played (study.report.crossplay writes
    CROSSPLAY.md and the heatmap of it). StudyError, CrossplayError or RunDirError on input it cannot use."""
    if episodes < 1:
        raise CrossplayError(f"episodes: must be at least 1, got {episodes}")
    if not 0 <= seed <= SEED_MAX:
        raise CrossplayError(f"seed: a seed must be in [0, {SEED_MAX}] (32 bits), got {seed}")
    study = load_study(study_dir)
    field, notes = collect_field(field_paths, scripted)
    runs, skipped = collect_runs(study)
    if not runs:
        raise CrossplayError(f"{study.root}: no finished run with an {ACTOR_FILE} to play"
                             + (f" (skipped: {'; '.join(f'{n}: {why}' for n, why in skipped)})" if skipped else ""))
    for line in notes + [f"skipped: {name}: {why}" for name, why in skipped]:
        (message or print)(line)
    target = writable_dir(out if out is not None else study.root / CROSSPLAY_DIR)
    played, note = read_played(target / CSV_FILE)
    if note is not None:
        (message or print)(note)
    keys = [key for pairs in pairings(runs, field, episodes, seed) for _, key in pairs]
    todo = sum(key not in played for key in keys)
    (message or print)(f"crossplay: {plural(todo * episodes, 'game')} to play: {plural(todo, 'pairing')} of "
                       f"{plural(len(runs), 'run')} and {plural(len(field), 'field member')}, {episodes} games each"
                       + (f" ({plural(len(keys) - todo, 'pairing')} already in {target / CSV_FILE})"
                          if todo < len(keys) else ""))
    status = StatusLine(quiet)
    start = time.perf_counter()

    def progress(done: int, name: str, reused: int) -> None:
        elapsed = time.perf_counter() - start
        status.write(f"crossplay: {done}/{len(field)} opponents ({name} done) | {plural(len(runs), 'run')} | "
                     f"{plural(reused, 'pairing')} reused | {hms(elapsed)} elapsed, "
                     f"about {hms(elapsed / done * (len(field) - done))} left")

    def save(rows: list[Row]) -> None:
        atomic_write(target / CSV_FILE, csv_text(rows).encode())

    with torch_threads(1):
        rows = play_field(runs, field, episodes, seed, played, save, progress)
    status.close()
    save(rows)
    return CrossplayResult(study, list(field_paths), episodes, seed, scripted, target, field, runs, rows, notes,
                           skipped, sum(row.key in played for row in rows))
