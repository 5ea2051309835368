"""The round-robin tournament and its Elo fit (docs/model.md §3)."""

import csv
import math

import numpy as np
import pytest

from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from league.tournament import fit_elo, round_robin, snapshot_paths, write_results


def test_elo_of_two_players_is_the_logit_of_the_score():
    # 75 wins in 100 games: the MLE has P(win) = 0.75, so R_1 - R_2 = 400 log10(0.75 / 0.25).
    wins = np.array([[0.0, 75.0], [25.0, 0.0]])
    games = np.array([[0.0, 100.0], [100.0, 0.0]])
    ratings = fit_elo(wins, games, prior_sd=1e7)
    assert ratings[0] - ratings[1] == pytest.approx(400 * math.log10(3.0), abs=0.05)
    assert ratings.mean() == pytest.approx(1500.0)


def test_draws_count_as_half_wins():
    # 50 wins, 0 losses, 50 draws: score 75 of 100, the same rating gap as above.
    wins = np.array([[0.0, 50.0], [0.0, 0.0]])
    games = np.array([[0.0, 100.0], [100.0, 0.0]])
    ratings = fit_elo(wins, games, prior_sd=1e7)
    assert ratings[0] - ratings[1] == pytest.approx(400 * math.log10(3.0), abs=0.05)


def test_a_player_who_wins_everything_gets_a_finite_top_rating():
    wins = np.array([[0.0, 20.0, 20.0], [0.0, 0.0, 10.0], [0.0, 10.0, 0.0]])
    games = np.array([[0.0, 20.0, 20.0], [20.0, 0.0, 20.0], [20.0, 20.0, 0.0]])
    ratings = fit_elo(wins, games)
    assert np.all(np.isfinite(ratings))
    assert ratings[0] > ratings[1] + 200
    assert ratings[1] == pytest.approx(ratings[2], abs=1e-3)


@pytest.fixture(scope="module")
def scripted_tournament():
    players = {name: (lambda seed, name=name: make_policy(name, seed)) for name in ("stationary", "random", "flank")}
    return round_robin(players, episodes=30, seed=0, config=DuelConfig())


def test_ratings_order_policies_of_known_strength(scripted_tournament):
    # The flanking heuristic beats random play and the still partner; random play hits the
    # still partner now and then, and the still partner never moves to aim.
    ranked = [scripted_tournament.names[i] for i in scripted_tournament.ranking()]
    assert ranked == ["flank", "random", "stationary"]


def test_payoff_entries_of_swapped_seats_are_consistent(scripted_tournament):
    result = scripted_tournament
    payoff = result.payoff
    n = len(result.names)
    for i in range(n):
        assert math.isnan(payoff[i, i])
        for j in range(n):
            if i != j:
                # Every game between i and j is i's win, j's win or a draw.
                assert result.games[i, j] == result.games[j, i] == 60
                assert payoff[i, j] + payoff[j, i] <= 1.0 + 1e-12
                assert result.wins[i, j] + result.wins[j, i] <= result.games[i, j]


def test_results_are_written_with_the_strongest_first(scripted_tournament, tmp_path):
    paths = write_results(scripted_tournament, tmp_path)
    with paths["ratings"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["player"] == "flank" and rows[0]["rank"] == "1"
    assert [float(r["elo"]) for r in rows] == sorted((float(r["elo"]) for r in rows), reverse=True)
    with paths["payoff"].open() as fh:
        table = list(csv.reader(fh))
    assert table[0][1:] == scripted_tournament.names
    assert paths["heatmap"].stat().st_size > 1000


def test_same_seed_same_tournament():
    players = {name: (lambda seed, name=name: make_policy(name, seed)) for name in ("random", "bouncing")}
    first, second = (round_robin(players, 8, seed=3, config=DuelConfig()) for _ in range(2))
    np.testing.assert_array_equal(first.wins, second.wins)


def test_missing_or_empty_league_directory_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        snapshot_paths(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="no snapshot_NN.pt"):
        snapshot_paths(tmp_path)
