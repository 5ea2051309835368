"""A population as one opponent (league.policy.MixturePolicy, ``duel2d-league mix``)."""

import csv
import tomllib

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from agents.methods import RunSpec
from agents.networks import Actor, weights_digest
from agents.run.record import RunRecord
from agents.train import train_ego
from duel2d import DuelConfig
from league.policy import (
    MixturePolicy,
    OpponentFileError,
    load_opponent,
    load_opponent_policy,
    load_policy,
    save_mixture,
    save_policy,
)
from study.cli import main

TINY = TrainConfig(num_envs=4, num_steps=32, epochs=2, minibatch=64, hidden_layers=2, hidden_units=16,
                   eval_every=5, eval_episodes=4)
ARENA = DuelConfig()


def small_actor(seed: int) -> Actor:
    torch.manual_seed(seed)
    return Actor(28, 2, hidden_units=16, hidden_layers=2)


@pytest.fixture
def members(tmp_path):
    paths = [save_policy(tmp_path / f"b{i}.pt", small_actor(i), DuelConfig(), kind="opponent", stage=4,
                         iteration=i, episodes=100) for i in (0, 1)]
    return paths, [load_policy(p, env_config=ARENA).actor for p in paths]


def test_each_episode_is_played_by_one_member_drawn_with_its_weight(members):
    _, actors = members
    mixture = MixturePolicy(actors, [0.25, 0.75], deterministic=True, seed=0)
    n = 4000
    obs = np.random.default_rng(0).uniform(-1, 1, (n, 28)).astype(np.float32)
    mixture.reset(np.ones(n, dtype=bool))
    assert mixture.member is not None
    first = mixture.member.copy()
    share = (first == 1).mean()
    assert abs(share - 0.75) < 4 * np.sqrt(0.75 * 0.25 / n)
    with torch.no_grad():
        means = [actor(torch.from_numpy(obs))[0].numpy() for actor in actors]
    np.testing.assert_array_equal(mixture(obs), np.where((first == 1)[:, None], means[1], means[0]))
    done = np.zeros(n, dtype=bool)
    done[:100] = True  # only the arenas that start an episode draw again
    mixture.reset(done)
    np.testing.assert_array_equal(mixture.member[100:], first[100:])
    assert not np.array_equal(mixture.member[:100], first[:100])


def test_a_mixture_replays_with_its_seed(members):
    _, actors = members
    obs = np.zeros((64, 28), dtype=np.float32)
    first, second, other = (MixturePolicy(actors, [0.5, 0.5], seed=s) for s in (3, 3, 4))
    for policy in (first, second, other):
        policy.reset(np.ones(64, dtype=bool))
    np.testing.assert_array_equal(first(obs), second(obs))
    assert not np.array_equal(first(obs), other(obs))


def test_the_mixture_file_round_trips_and_its_identity_covers_members_and_weights(members, tmp_path, capsys):
    paths, actors = members
    assert main(["mix", str(paths[0]), str(paths[1]), "--weights", "0.3", "0.7", "--out", str(tmp_path / "m.pt")]) == 0
    assert "2 members" in capsys.readouterr().out
    mixture = load_opponent_policy(tmp_path / "m.pt", env_config=ARENA, seed=0)
    assert isinstance(mixture, MixturePolicy)
    assert [weights_digest(m.actor) for m in mixture.members] == [weights_digest(a) for a in actors]
    np.testing.assert_array_equal(mixture.weights, [0.3, 0.7])
    assert mixture.info["members"] == [str(p) for p in paths]
    uniform = save_mixture(tmp_path / "u.pt", [("a", actors[0]), ("b", actors[1])], [0.5, 0.5], DuelConfig(),
                           stage=4, episodes=0)
    uniform_sha = load_opponent_policy(uniform, env_config=ARENA).weights_sha256  # type: ignore[union-attr]
    identities = {mixture.weights_sha256, uniform_sha,
                  weights_digest(actors[0]), weights_digest(actors[1])}
    assert len(identities) == 4
    with pytest.raises(OpponentFileError, match="a mixture of 2 networks"):
        # single-network users (tournament, cross-play) refuse it by name
        load_policy(tmp_path / "m.pt", env_config=ARENA)


@pytest.mark.parametrize("weights", [["0.5"], ["0.6", "0.6"], ["-0.5", "1.5"]])
def test_bad_weights_are_refused_in_one_line(members, tmp_path, capsys, weights):
    paths, _ = members
    assert main(["mix", str(paths[0]), str(paths[1]), "--weights", *weights, "--out", str(tmp_path / "m.pt")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "m.pt").exists()


class Killed(Exception):
    pass


def rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]


def test_a_run_against_a_mixture_records_its_identity_and_resumes_exactly(members, tmp_path):
    paths, actors = members
    mix = save_mixture(tmp_path / "m.pt", [("a", actors[0]), ("b", actors[1])], [0.5, 0.5], DuelConfig(), stage=4,
                       episodes=0)
    run = RunRecord(RunSpec(method="ppo", opponent=str(mix), episodes=30), TINY, None, ARENA)

    def opponent(seed):
        return load_opponent(mix, seed, ARENA)

    whole = train_ego(run, tmp_path / "whole", quiet=True, make_opponent=opponent)

    def kill(cohort):
        if cohort.counters[0].iteration == 2:
            raise Killed

    with pytest.raises(Killed):
        train_ego(run, tmp_path / "killed", quiet=True, make_opponent=opponent, on_iteration=kill)
    train_ego(run, tmp_path / "killed", quiet=True, make_opponent=opponent)
    assert rows(tmp_path / "killed" / "eval.csv") == rows(whole.out / "eval.csv")
    assert len(rows(whole.out / "eval.csv")) == 7  # episodes 0, 5, ..., 30
    recorded = tomllib.loads((whole.out / "config.toml").read_text())["run"]["opponent_sha256"]
    assert recorded == load_opponent_policy(mix, env_config=ARENA).weights_sha256  # type: ignore[union-attr]
