"""Cohort training (agents/cohort.py, agents/train.py): runs trained together give exactly what each gives alone,
resume exactly after a kill, and a run that fails stops alone."""

from __future__ import annotations

import csv
import shutil

import pytest
import torch

from agents.cohort import Cohort
from agents.methods import METHODS, EgoConfig, RunSpec
from agents.run.record import RunRecord
from agents.train import train_cohort, train_ego
from duel2d.physics import DuelConfig

TINY = """num_envs = 4
num_steps = 32
epochs = 2
minibatch = 64
hidden_layers = 2
hidden_units = 16
eval_every = 5
eval_episodes = 4
"""
TIMING = ("wall_s",)


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny.toml"
    path.write_text(TINY)
    return EgoConfig.from_toml(path)


def rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(fh)]


def files(out):
    return rows(out / "eval.csv"), rows(out / "train.csv")


def spec(method, seed, episodes=30):
    return RunSpec(method=method, opponent="random", seed=seed, episodes=episodes)


def records(runs, hp, cfg):
    return [RunRecord(run, hp, cfg, DuelConfig()) for run in runs]


@pytest.mark.parametrize("method", list(METHODS))
def test_a_run_in_a_cohort_of_three_is_the_run_alone(method, config, tmp_path):
    hp, cfg = config.train, config.method_config(method)
    train_ego(RunRecord(spec(method, 1), hp, cfg, DuelConfig()), tmp_path / "alone", quiet=True)
    outs = [tmp_path / f"cohort{s}" for s in (4, 1, 7)]
    trained = train_cohort(records([spec(method, s) for s in (4, 1, 7)], hp, cfg), outs, quiet=True)
    assert [t.status for t in trained] == ["done"] * 3
    alone, inside = files(tmp_path / "alone"), files(outs[1])
    assert len(alone[1]) >= 3 and len(alone[0]) == 7  # several updates, every evaluation point
    assert alone == inside
    assert files(outs[0]) != inside


def test_bf16_runs_are_cohort_independent_too(config, tmp_path):
    hp, cfg = config.train.replace(precision="bf16"), config.method_config("vbrs")
    train_ego(RunRecord(spec("vbrs", 2), hp, cfg, DuelConfig()), tmp_path / "alone", quiet=True)
    train_cohort(records([spec("vbrs", s) for s in (2, 3)], hp, cfg), [tmp_path / "a", tmp_path / "b"], quiet=True)
    assert files(tmp_path / "alone") == files(tmp_path / "a")
    fp32 = tmp_path / "fp32"
    train_ego(RunRecord(spec("vbrs", 2), config.train, cfg, DuelConfig()), fp32, quiet=True)
    assert files(fp32)[1] != files(tmp_path / "a")[1]  # bf16 is a different computation


class Killed(Exception):
    pass


@pytest.mark.parametrize("kill_at", [1, 3])
def test_a_killed_cohort_resumes_exactly(kill_at, config, tmp_path):
    hp, cfg = config.train, config.method_config("rnd")
    runs = [spec("rnd", s, episodes=40) for s in (0, 1, 2)]
    whole = [tmp_path / f"whole{i}" for i in range(3)]
    train_cohort(records(runs, hp, cfg), whole, quiet=True)

    def kill(cohort: Cohort):
        if cohort.counters[0].iteration == kill_at:
            raise Killed

    killed = [tmp_path / f"killed{i}" for i in range(3)]
    with pytest.raises(Killed):
        train_cohort(records(runs, hp, cfg), killed, quiet=True, on_iteration=kill)
    train_cohort(records(runs, hp, cfg), killed, quiet=True)
    for a, b in zip(whole, killed):
        assert files(a) == files(b)


def test_runs_killed_between_their_checkpoints_catch_up(config, tmp_path):
    """A kill after run 0's checkpoint but before run 1's leaves them an iteration apart."""
    hp, cfg = config.train, config.method_config("vbrs")
    runs = [spec("vbrs", s, episodes=40) for s in (0, 1)]
    whole = [tmp_path / "w0", tmp_path / "w1"]
    train_cohort(records(runs, hp, cfg), whole, quiet=True)
    outs = [tmp_path / "k0", tmp_path / "k1"]
    behind = tmp_path / "k1-at-1"

    def kill(cohort: Cohort):
        if cohort.counters[0].iteration == 1:
            shutil.copytree(outs[1], behind, ignore=shutil.ignore_patterns(".run.lock"))
        if cohort.counters[0].iteration == 2:
            raise Killed

    with pytest.raises(Killed):
        train_cohort(records(runs, hp, cfg), outs, quiet=True, on_iteration=kill)
    shutil.rmtree(outs[1])
    shutil.copytree(behind, outs[1])   # run 1 as it stood one iteration earlier
    train_cohort(records(runs, hp, cfg), outs, quiet=True)
    for a, b in zip(whole, outs):
        assert files(a) == files(b)


def test_a_run_with_non_finite_losses_fails_alone(config, tmp_path):
    hp, cfg = config.train, config.method_config("ppo")
    runs = [spec("ppo", s) for s in (0, 1, 2)]
    alone = tmp_path / "alone"
    train_ego(RunRecord(runs[2], hp, cfg, DuelConfig()), alone, quiet=True)

    def poison(cohort: Cohort):
        if cohort.counters[1].iteration == 1:
            with torch.no_grad():
                cohort.learner.critic.net.weights[0][1].fill_(float("nan"))

    outs = [tmp_path / f"r{i}" for i in range(3)]
    trained = train_cohort(records(runs, hp, cfg), outs, quiet=True, on_iteration=poison)
    assert [t.status for t in trained] == ["done", "failed", "done"]
    assert "critic_loss at iteration 2" in (outs[1] / "error.txt").read_text()
    assert len(rows(outs[1] / "train.csv")) == 1  # its last sound iteration is what its files keep
    assert files(outs[2]) == files(alone)
