"""Round-robin tournament of the league's snapshots and scripted partners (docs/model.md §3).

The players are a league directory's ``snapshot_NN.pt`` files, the ``b_NN.pt`` files of its
hardening rounds (league/harden.py; in the directory itself or in its ``hardening/``), any
further opponent files (``--also``) and the scripted partners; a file whose network is one
already playing (``b_00.pt`` is the opponent hardening started from) plays once.

Every pair plays ``episodes`` seeded episodes in each seating (i in seat a and j in b, then
the reverse). ``payoff[i, j]`` is i's win rate against j over both seatings; ratings are
Elo, fitted to every game at once by maximum likelihood under the Bradley-Terry model
``P(i beats j) = 1 / (1 + 10^((R_j - R_i) / 400))``, a draw counting as half a win, with
scipy's optimiser. A weak Gaussian prior (sd ``prior_sd`` Elo around the mean) keeps the
fit finite when a player wins or loses every game; ratings are centred on 1500.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit, log_expit

from agents.networks import Actor, weights_digest
from agents.run.storage import writable_dir
from duel2d.match import BatchPolicy, play_episodes
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from league.harden import HARDENING_DIR
from league.partners import SCRIPTED_PARTNERS
from league.play import torch_threads
from league.policy import load_policy

ELO_SCALE = 400.0 / math.log(10.0)  # Elo points per unit of log-odds
SNAPSHOT_PATTERN = re.compile(r"snapshot_(\d+)\.pt$")
HARDENED_PATTERN = re.compile(r"^b_(\d+)\.pt$")


@dataclass(frozen=True)
class TournamentResult:
    names: list[str]
    wins: np.ndarray    # wins[i, j]: games i won against j, both seatings
    games: np.ndarray   # games[i, j]: games between i and j
    ratings: np.ndarray  # Elo, one per name

    @property
    def payoff(self) -> np.ndarray:
        """Row's win rate against column (NaN on the diagonal)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.games > 0, self.wins / np.maximum(self.games, 1), np.nan)

    def ranking(self) -> list[int]:
        return list(np.argsort(-self.ratings, kind="stable"))


def fit_elo(wins: np.ndarray, games: np.ndarray, prior_sd: float = 800.0) -> np.ndarray:
    """Elo ratings maximising the Bradley-Terry likelihood of the scores, draws as half wins.

    ``wins[i, j]`` counts i's wins over j and ``games[i, j]`` their games; i's score against j
    is ``wins[i, j] + draws / 2 = (games[i, j] + wins[i, j] - wins[j, i]) / 2``.
    """
    n = len(wins)
    score = (games + wins - wins.T) / 2.0
    precision = (ELO_SCALE / prior_sd) ** 2

    def negative_log_posterior(theta: np.ndarray) -> tuple[float, np.ndarray]:
        diff = theta[:, None] - theta[None, :]
        nll = -(score * log_expit(diff)).sum()
        # d/d theta_k of sum_ij s_ij log sigmoid(theta_i - theta_j), with t_ij = s_ij sigmoid(theta_j - theta_i)
        t = score * expit(-diff)
        grad = -(t.sum(axis=1) - t.sum(axis=0))
        return nll + 0.5 * precision * (theta ** 2).sum(), grad + precision * theta

    result = minimize(negative_log_posterior, np.zeros(n), jac=True, method="L-BFGS-B")
    theta = result.x - result.x.mean()
    return 1500.0 + ELO_SCALE * theta


Players = Mapping[str, Callable[[int], BatchPolicy]]  # a player's name -> ``seed -> policy``


def round_robin(players: Players, episodes: int, seed: int, config: DuelConfig,
                progress: Callable[[int, int], None] | None = None) -> TournamentResult:
    """Play every pair in both seatings, ``episodes`` each (at least 1), torch on one thread."""
    if episodes < 1:
        raise ValueError(f"a tournament plays at least 1 episode per pair and seating, got {episodes}")
    names = list(players)
    n = len(names)
    wins = np.zeros((n, n))
    games = np.zeros((n, n))
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    with torch_threads(1):
        for k, (i, j) in enumerate(pairs):
            match_seed = seed + 100_003 * k
            result = play_episodes(players[names[i]](match_seed + 1), players[names[j]](match_seed + 2),
                                   episodes, match_seed, config)
            wins[i, j] += np.sum(result.outcome == 1)
            wins[j, i] += np.sum(result.outcome == -1)
            games[i, j] += episodes
            games[j, i] += episodes
            if progress is not None:
                progress(k + 1, len(pairs))
    return TournamentResult(names, wins, games, fit_elo(wins, games))


def write_results(result: TournamentResult, out: str | Path) -> dict[str, Path]:
    """``payoff.csv``, ``ratings.csv`` (strongest first) and ``payoff.png`` in ``out``."""
    out = writable_dir(out)
    payoff = result.payoff
    paths = {"payoff": out / "payoff.csv", "ratings": out / "ratings.csv", "heatmap": out / "payoff.png"}
    with paths["payoff"].open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["player"] + result.names)
        for name, row in zip(result.names, payoff):
            writer.writerow([name] + ["" if math.isnan(v) else f"{v:.4f}" for v in row])
    with paths["ratings"].open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["rank", "player", "elo", "games", "wins", "losses", "draws"])
        for rank, i in enumerate(result.ranking(), start=1):
            played, won, lost = result.games[i].sum(), result.wins[i].sum(), result.wins[:, i].sum()
            writer.writerow([rank, result.names[i], f"{result.ratings[i]:.1f}", int(played), int(won), int(lost),
                             int(played - won - lost)])
    _heatmap(result, paths["heatmap"])
    return paths


def _heatmap(result: TournamentResult, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    order = result.ranking()
    names = [result.names[i] for i in order]
    payoff = result.payoff[np.ix_(order, order)]
    size = max(5.0, 0.55 * len(names) + 3.0)
    figure = Figure(figsize=(size + 1.5, size), layout="constrained")  # room for every label and the title
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    image = ax.imshow(payoff, vmin=0.0, vmax=1.0, cmap="viridis")
    for (row, column), value in np.ndenumerate(payoff):  # the number in each cell, legible on either end
        if np.isfinite(value):
            ax.text(column, row, f"{value:.2f}", ha="center", va="center", fontsize=6,
                    color="black" if value > 0.6 else "white")
    ax.set_xticks(range(len(names)), names, rotation=90)
    ax.set_yticks(range(len(names)), [f"{n} ({result.ratings[i]:.0f})" for n, i in zip(names, order)])
    ax.set_xlabel("opponent (column)")
    ax.set_ylabel("player (row), Elo in brackets, strongest first")
    ax.set_title("Win rate of row against column, both seatings")
    figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
    figure.savefig(path, dpi=120, bbox_inches="tight")


def snapshot_paths(league_dir: str | Path) -> list[Path]:
    """The ``snapshot_NN.pt`` files of a league directory, in iteration order."""
    league_dir = Path(league_dir)
    if not league_dir.is_dir():
        raise FileNotFoundError(f"league directory not found: {league_dir}")
    found = _numbered(league_dir, SNAPSHOT_PATTERN)
    if not found:
        raise FileNotFoundError(f"{league_dir}: no snapshot_NN.pt files (is it a train-opponent output directory?)")
    return found


def _numbered(folder: Path, pattern: re.Pattern) -> list[Path]:
    if not folder.is_dir():
        return []
    found = []
    for path in folder.iterdir():
        match = pattern.search(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return [p for _, p in sorted(found)]


def league_paths(league_dir: str | Path) -> list[Path]:
    """A league directory's players: its snapshots, then its hardened Bs (its own, then its
    ``hardening/`` directory's), each in order."""
    league_dir = Path(league_dir)
    if not league_dir.is_dir():
        raise FileNotFoundError(f"league directory not found: {league_dir}")
    found = [p for folder in (league_dir, league_dir / HARDENING_DIR)
             for pattern in (SNAPSHOT_PATTERN, HARDENED_PATTERN) for p in _numbered(folder, pattern)]
    if not found:
        raise FileNotFoundError(f"{league_dir}: no snapshot_NN.pt or b_NN.pt files (is it a train-opponent output "
                                f"directory?)")
    return found


def player_name(path: Path, taken: set[str]) -> str:
    """The file's stem, else with its folder, else its whole path (unique: one file plays once)."""
    for name in (path.stem, f"{path.parent.name}/{path.stem}"):
        if name not in taken:
            return name
    return str(path)


def distinct_networks(paths: list[Path], taken: set[str], arena: DuelConfig
                      ) -> tuple[list[tuple[str, Path, Actor, str]], list[tuple[Path, str]]]:
    """Each file's network once, in order, as ``(name, path, actor, weights digest)`` with a name
    unique among ``taken`` and the others (:func:`player_name`); and ``(path, name)`` for each file
    whose network is already in, under that name. Loading refuses a corrupt or foreign file, and one from
    another arena than ``arena``."""
    players: list[tuple[str, Path, Actor, str]] = []
    repeats: list[tuple[Path, str]] = []
    by_digest: dict[str, str] = {}
    for path in paths:
        actor = load_policy(path, env_config=arena).actor
        digest = weights_digest(actor)
        if digest in by_digest:
            repeats.append((path, by_digest[digest]))
            continue
        by_digest[digest] = name = player_name(path, taken | {p[0] for p in players})
        players.append((name, path, actor, digest))
    return players, repeats


def league_players(league_dir: str | Path, arena: DuelConfig, also: Sequence[str | Path] = ()
                   ) -> tuple[Players, list[tuple[Path, str]]]:
    """The players of a league directory's tournament: its networks (:func:`league_paths`), those of the
    further files ``also``, each once (:func:`distinct_networks`), then the scripted partners; and
    ``(path, name)`` of each file whose network plays under another name. Refuses a missing directory
    or file (FileNotFoundError) and a bad file (league.policy.OpponentFileError) before any game."""
    paths = league_paths(league_dir) + [Path(p) for p in also]
    for path in paths:
        if not path.exists():
            raise FileNotFoundError(f"opponent file not found: {path}")
    networks, repeats = distinct_networks(paths, set(SCRIPTED_PARTNERS), arena)
    players = {name: _file_player(path, arena) for name, path, _, _ in networks}
    players.update({name: _scripted_player(name, arena) for name in SCRIPTED_PARTNERS})
    return players, repeats


def _file_player(path: Path, arena: DuelConfig) -> Callable[[int], BatchPolicy]:
    return lambda seed: load_policy(path, env_config=arena, seed=seed)


def _scripted_player(name: str, arena: DuelConfig) -> Callable[[int], BatchPolicy]:
    return lambda seed: make_policy(name, seed, arena)
