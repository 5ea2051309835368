"""Learning: ppo and vbrs beat the stationary opponent within 150 training episodes.

The full config of configs/ego.toml (16 x 256 rollout, 10 epochs, 5 x 128 networks), seed 0,
150 episodes: about 10 iterations, 25-40 s each test on one core. The untrained policy
(mean action ~0: it sits still) draws every evaluation episode by the time limit, so the
first evaluation's win rate is 0. Measured on seeds 0-2 (this machine): ppo's evaluations
at episodes 100 and 150 averaged 0.85, 0.90 and 0.82, vbrs's 0.69, 0.82 and 0.82; the
threshold 0.5 leaves a margin while a learner whose gradient, advantages or bootstrap is
broken stays near 0 (checked by flipping the sign of the policy gradient).
"""

from __future__ import annotations

import csv

import pytest

from agents.methods import EgoConfig, RunSpec
from agents.run.record import RunRecord
from agents.train import train_ego
from duel2d.physics import DuelConfig


@pytest.mark.parametrize("method", ["ppo", "vbrs"])
def test_learns_to_beat_the_stationary_opponent(tmp_path, method):
    config = EgoConfig.from_toml("configs/ego.toml")
    train_ego(RunRecord(RunSpec(method=method, opponent="stationary", seed=0, episodes=150), config.train,
                        config.method_config(method), DuelConfig()), tmp_path, quiet=True)
    with open(tmp_path / "eval.csv") as fh:
        evals = {int(r["episode"]): float(r["win_rate"]) for r in csv.DictReader(fh)}
    assert list(evals) == [0, 50, 100, 150]
    assert evals[0] <= 0.1
    assert (evals[100] + evals[150]) / 2 >= 0.5, evals
