"""A run's identity and life: the opponent it trained against, extending it, its final actor,
and a log that does not depend on the cohort (agents/train.py, agents/run/rundir.py)."""

from __future__ import annotations

import argparse
import csv
import shutil
import tomllib

import numpy as np
import pytest
import torch

from agents.critic import mean_over_minibatches
from agents.methods import EgoConfig, RunSpec, TrainError
from agents.networks import Actor, weights_digest
from agents.run.record import RunRecord
from agents.train import train_cohort, train_ego
from duel2d.physics import DuelConfig
from league.policy import load_opponent, load_policy, save_policy
from study.cli import run_command
from study.cli.ego import add_train_ego_parser

TINY = """num_envs = 4
num_steps = 32
epochs = 2
minibatch = 64
hidden_layers = 2
hidden_units = 16
eval_every = 5
eval_episodes = 4
"""
# The paper's update logs the mean of 40 minibatch losses (4 per epoch x 10 epochs): enough for
# the order of a reduction to show in the last bits, which 4 losses rarely do.
FORTY_MINIBATCHES = TINY.replace("epochs = 2", "epochs = 10").replace("num_steps = 32", "num_steps = 64")


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def cli(*args: str) -> int:
    parser = argparse.ArgumentParser(prog="duel2d-league")
    add_train_ego_parser(parser.add_subparsers(dest="command", required=True), load_opponent)
    parsed = parser.parse_args(["train-ego", "--quiet", *args])
    return run_command(parsed)


def rows(path, drop=("wall_s",)):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def opponent_file(path, seed: int):
    torch.manual_seed(seed)
    return save_policy(path, Actor(28, 2, 16, 2), DuelConfig(), kind="opponent", stage=3, iteration=1, episodes=1)


def record(run, hp, cfg=None):
    return RunRecord(run, hp, cfg, DuelConfig())


class Killed(Exception):
    pass


def kill_after(iterations: int):
    def callback(cohort):
        if cohort.counters[0].iteration == iterations:
            raise Killed
    return callback


# --- the opponent's identity ------------------------------------------------------------------

def test_a_run_records_the_weights_of_its_opponent(tiny, tmp_path):
    opp = opponent_file(tmp_path / "opp.pt", 0)
    assert cli("--method", "ppo", "--opponent", str(opp), "--episodes", "5", "--config", str(tiny),
               "--out", str(tmp_path / "file")) == 0
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "5", "--config", str(tiny),
               "--out", str(tmp_path / "scripted")) == 0
    recorded = tomllib.loads((tmp_path / "file" / "config.toml").read_text())["run"]["opponent_sha256"]
    assert recorded == weights_digest(load_policy(opp, env_config=DuelConfig()).actor) and len(recorded) == 64
    assert tomllib.loads((tmp_path / "scripted" / "config.toml").read_text())["run"]["opponent_sha256"] == ""


def test_a_resume_against_another_opponent_file_is_refused(tiny, tmp_path, capsys):
    opp, out = opponent_file(tmp_path / "opp.pt", 0), tmp_path / "run"
    hp = EgoConfig.from_toml(tiny).train
    with pytest.raises(Killed):
        train_ego(record(RunSpec(method="ppo", opponent=str(opp), episodes=40), hp), out, quiet=True,
                  make_opponent=lambda seed: load_opponent(opp, seed, DuelConfig()), on_iteration=kill_after(1))
    before = rows(out / "eval.csv")
    opponent_file(opp, 1)  # another valid opponent at the same path
    args = ("--method", "ppo", "--opponent", str(opp), "--episodes", "40", "--config", str(tiny), "--out", str(out))
    assert cli(*args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "trained against another opponent" in err
    assert rows(out / "eval.csv") == before
    opponent_file(opp, 0)  # the original weights again: the run goes on
    assert cli(*args) == 0


def test_an_opponent_run_that_trains_on_is_another_opponent(tiny, tmp_path, capsys):
    hp = EgoConfig.from_toml(tiny).train
    partner = tmp_path / "partner"
    with pytest.raises(Killed):
        train_ego(record(RunSpec(method="ppo", opponent="random", episodes=40), hp), partner, quiet=True,
                  on_iteration=kill_after(1))
    args = ("--method", "ppo", "--opponent", str(partner), "--episodes", "40", "--config", str(tiny),
            "--out", str(tmp_path / "ego"))
    with pytest.raises(Killed):  # the ego trains one iteration against the partner as it stands
        train_ego(record(RunSpec(method="ppo", opponent=str(partner), episodes=40), hp), tmp_path / "ego",
                  quiet=True, make_opponent=lambda seed: load_opponent(partner, seed, DuelConfig()),
                  on_iteration=kill_after(1))
    train_ego(record(RunSpec(method="ppo", opponent="random", episodes=40), hp), partner, quiet=True)
    assert cli(*args) == 2
    assert "trained against another opponent" in capsys.readouterr().err


def test_a_cohort_refuses_weights_other_than_planned(tiny, tmp_path):
    opp = opponent_file(tmp_path / "opp.pt", 0)
    hp = EgoConfig.from_toml(tiny).train
    planned = RunSpec(method="ppo", opponent=str(opp), episodes=5, opponent_sha256="0" * 64)
    with pytest.raises(TrainError, match="not those the run was planned against"):
        train_cohort([record(planned, hp)], [tmp_path / "run"], quiet=True,
                     make_opponent=lambda seed: load_opponent(opp, seed, DuelConfig()))


# --- extending a run --------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["ppo", "vbrs"])
def test_a_run_extended_equals_the_longer_run(method, tiny, tmp_path):
    config = EgoConfig.from_toml(tiny)
    hp, cfg = config.train, config.method_config(method)
    train_ego(record(RunSpec(method=method, opponent="random", seed=3, episodes=60), hp, cfg), tmp_path / "long",
              quiet=True)
    short = tmp_path / "short"
    train_ego(record(RunSpec(method=method, opponent="random", seed=3, episodes=40), hp, cfg), short, quiet=True)
    assert [r["episode"] for r in rows(short / "eval.csv")][-1] == "40"
    actor_before = (short / "actor.pt").read_bytes()
    extended = train_ego(record(RunSpec(method=method, opponent="random", seed=3, episodes=60), hp, cfg), short,
                         quiet=True)
    assert rows(short / "eval.csv") == rows(tmp_path / "long" / "eval.csv")
    assert rows(short / "train.csv") == rows(tmp_path / "long" / "train.csv")
    assert tomllib.loads((short / "config.toml").read_text())["run"]["episodes"] == 60
    assert extended.episodes >= 60 and (short / "actor.pt").read_bytes() != actor_before
    a = load_policy(short, env_config=DuelConfig()).actor
    b = load_policy(tmp_path / "long", env_config=DuelConfig()).actor
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_a_killed_run_can_be_extended_too(tiny, tmp_path):
    hp = EgoConfig.from_toml(tiny).train
    train_ego(record(RunSpec(method="ppo", opponent="random", episodes=60), hp), tmp_path / "long", quiet=True)
    with pytest.raises(Killed):
        train_ego(record(RunSpec(method="ppo", opponent="random", episodes=40), hp), tmp_path / "run", quiet=True,
                  on_iteration=kill_after(1))
    train_ego(record(RunSpec(method="ppo", opponent="random", episodes=60), hp), tmp_path / "run", quiet=True)
    assert rows(tmp_path / "run" / "eval.csv") == rows(tmp_path / "long" / "eval.csv")


def test_a_shorter_run_or_another_change_is_still_refused(tiny, tmp_path, capsys):
    out = str(tmp_path / "run")
    base = ("--method", "ppo", "--opponent", "random", "--config", str(tiny), "--out", out)
    assert cli(*base, "--episodes", "10") == 0
    assert cli(*base, "--episodes", "5") == 2
    assert "run.episodes (stored 10, requested 5)" in capsys.readouterr().err
    assert cli("--method", "ppo", "--opponent", "random", "--config", str(tiny), "--out", out, "--episodes", "20",
               "--seed", "1") == 2
    assert "run.seed" in capsys.readouterr().err


# --- the final actor --------------------------------------------------------------------------

def test_a_finished_run_keeps_its_final_actor_weights_only(tiny, tmp_path):
    hp = EgoConfig.from_toml(tiny).train
    out = tmp_path / "run"
    trained = train_ego(record(RunSpec(method="ppo", opponent="random", episodes=10), hp), out, quiet=True)
    payload = torch.load(out / "actor.pt", weights_only=True)
    assert payload["format"] == "duel2d-league/run-actor" and payload["episodes"] == trained.episodes
    (out / "checkpoint.pt").unlink()  # a published run keeps no checkpoint
    policy = load_policy(out, deterministic=True, env_config=DuelConfig())
    assert all(torch.equal(x, y) for x, y in zip(policy.actor.state_dict().values(),
                                                  trained.actor.state_dict().values()))
    obs = np.zeros((3, 28), dtype=np.float32)
    assert np.array_equal(policy(obs), load_policy(out, deterministic=True, env_config=DuelConfig())(obs))


def test_a_damaged_actor_file_is_refused(tiny, tmp_path):
    hp = EgoConfig.from_toml(tiny).train
    out = tmp_path / "run"
    train_ego(record(RunSpec(method="ppo", opponent="random", episodes=5), hp), out, quiet=True)
    data = bytearray((out / "actor.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (out / "actor.pt").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="actor.pt"):
        load_policy(out, env_config=DuelConfig())


def test_an_unfinished_run_has_no_actor_file(tiny, tmp_path):
    hp = EgoConfig.from_toml(tiny).train
    with pytest.raises(Killed):
        train_ego(record(RunSpec(method="ppo", opponent="random", episodes=40), hp), tmp_path / "run", quiet=True,
                  on_iteration=kill_after(1))
    assert not (tmp_path / "run" / "actor.pt").exists()
    load_policy(tmp_path / "run", env_config=DuelConfig())  # its checkpoint's actor, where training stands


# --- a log that does not depend on the cohort ---------------------------------------------------

def test_the_mean_of_forty_minibatch_losses_does_not_depend_on_the_run_count():
    generator = torch.Generator().manual_seed(0)
    losses = [torch.rand(10, generator=generator) * 3 for _ in range(40)]
    together = mean_over_minibatches(losses)
    for r in range(10):
        assert torch.equal(mean_over_minibatches([loss[r:r + 1] for loss in losses]), together[r:r + 1])
    # the reduction this replaces does depend on it, so the test can tell the two apart
    stacked = torch.stack(losses)
    alone = [torch.stack([loss[r:r + 1] for loss in losses]).mean(dim=0) for r in range(10)]
    assert not all(torch.equal(alone[r], stacked.mean(dim=0)[r:r + 1]) for r in range(10))


@pytest.mark.parametrize("method", ["ppo", "vbrs", "rnd"])
def test_a_run_logs_the_same_losses_alone_and_in_a_cohort_at_forty_minibatches(method, tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text(FORTY_MINIBATCHES)
    config = EgoConfig.from_toml(path)
    hp, cfg = config.train, config.method_config(method)
    spec = lambda seed: RunSpec(method=method, opponent="random", seed=seed, episodes=25)  # noqa: E731
    train_ego(record(spec(2), hp, cfg), tmp_path / "alone", quiet=True)
    seeds = (5, 2, 8, 9)
    train_cohort([record(spec(s), hp, cfg) for s in seeds], [tmp_path / f"c{s}" for s in seeds], quiet=True)
    alone, inside = rows(tmp_path / "alone" / "train.csv"), rows(tmp_path / "c2" / "train.csv")
    assert len(alone) >= 2 and alone == inside
    shutil.rmtree(tmp_path / "alone")


def test_a_run_from_before_identities_resumes_against_a_scripted_opponent_only(tiny, tmp_path, capsys):
    hp = EgoConfig.from_toml(tiny).train
    opp = opponent_file(tmp_path / "opp.pt", 0)
    loaders = {"random": None, str(opp): lambda seed: load_opponent(opp, seed, DuelConfig())}
    for name, opponent in (("scripted", "random"), ("file", str(opp))):
        with pytest.raises(Killed):
            train_ego(record(RunSpec(method="ppo", opponent=opponent, episodes=40), hp), tmp_path / name, quiet=True,
                      make_opponent=loaders[opponent], on_iteration=kill_after(1))
        config = tmp_path / name / "config.toml"  # as a run written before [run] opponent_sha256 existed
        config.write_text("".join(line for line in config.read_text().splitlines(keepends=True)
                                  if "opponent_sha256" not in line))
    base = ("--method", "ppo", "--episodes", "40", "--config", str(tiny))
    assert cli(*base, "--opponent", "random", "--out", str(tmp_path / "scripted")) == 0
    assert cli(*base, "--opponent", str(opp), "--out", str(tmp_path / "file")) == 2
    assert "run.opponent_sha256 (stored None" in capsys.readouterr().err


def test_a_row_cut_short_after_its_checkpoint_is_refused_on_resume(tiny, tmp_path, capsys):
    hp = EgoConfig.from_toml(tiny).train
    out = tmp_path / "run"
    with pytest.raises(Killed):
        train_ego(record(RunSpec(method="ppo", opponent="random", episodes=40), hp), out, quiet=True,
                  on_iteration=kill_after(2))
    text = (out / "eval.csv").read_text()
    (out / "eval.csv").write_text(text[:-5])  # the last row the checkpoint knows, cut in its last cell
    args = ("--method", "ppo", "--opponent", "random", "--episodes", "40", "--config", str(tiny), "--out", str(out))
    assert cli(*args) == 2
    err = capsys.readouterr().err
    assert "eval.csv, line" in err and "cut short" in err and len(err.strip().splitlines()) == 1
