"""``duel2d-league train-ego``: files, evaluation protocol, resume, reproducibility, bad input.

Runs here use a tiny config (4 arenas x 64 steps, 2 epochs, 2 x 32 networks, an evaluation
of 4 episodes every 4 training episodes) so that each takes seconds; the protocol is the same.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys

import pytest
import torch

from agents.cohort import Cohort
from agents.config import TrainConfig
from agents.evaluation import evaluate
from agents.methods import EgoConfig, RunSpec
from agents.opponents import opponent_factory
from agents.run import progress
from agents.run.progress import Progress
from agents.run.record import RunRecord
from agents.train import train_ego
from duel2d.physics import DuelConfig
from study.cli import run_command
from study.cli.ego import add_train_ego_parser
from tomlconfig import ConfigError

TINY = """
num_envs = 4
num_steps = 64
minibatch = 128
epochs = 2
hidden_units = 32
hidden_layers = 2
eval_every = 4
eval_episodes = 4
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def cli(*args: str, loader=None) -> int:
    """``duel2d-league train-ego --quiet ARGS``, on a parser holding only this subcommand (the command line's
    error boundary around it)."""
    parser = argparse.ArgumentParser(prog="duel2d-league")
    add_train_ego_parser(parser.add_subparsers(dest="command", required=True), loader)
    parsed = parser.parse_args(["train-ego", "--quiet", *args])
    return run_command(parsed)


def test_the_main_command_line_has_train_ego():
    from study.cli import build_parser
    args = build_parser().parse_args(["train-ego", "--method", "vbrs", "--opponent", "random", "--out", "x"])
    assert (args.method, args.opponent, args.seed, args.episodes, args.actor) == ("vbrs", "random", 0, 20000, None)
    assert callable(args.handler)


def rows(path, drop=("wall_s",)):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


class Killed(Exception):
    pass


def kill_after(iterations: int):
    def callback(cohort):
        if cohort.counters[0].iteration == iterations:
            raise Killed
    return callback


def test_run_writes_its_files_and_evaluates_every_multiple(tiny, tmp_path):
    out = tmp_path / "run"
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "12", "--config", str(tiny),
               "--out", str(out)) == 0
    assert sorted(p.name for p in out.iterdir()) == [".run.lock", "actor.pt", "checkpoint.pt", "config.toml",
                                                     "eval.csv", "provenance.toml", "train.csv"]
    evals = rows(out / "eval.csv", drop=())
    assert [int(r["episode"]) for r in evals] == [0, 4, 8, 12]
    assert list(evals[0]) == ["episode", "env_steps", "win_rate", "loss_rate", "draw_rate", "j_hat", "beta",
                              "wall_s"]
    steps = [int(r["env_steps"]) for r in evals]
    assert steps[0] == 0 and steps == sorted(steps) and all(s % 4 == 0 for s in steps)
    for r in evals:
        rates = [float(r[k]) for k in ("win_rate", "loss_rate", "draw_rate")]
        assert sum(rates) == pytest.approx(1.0) and all(x * 4 == round(x * 4) for x in rates)
        assert float(r["beta"]) == 0.0
    train = rows(out / "train.csv", drop=())
    for column in ("pg_loss", "entropy", "approx_kl", "clip_frac", "critic_ev", "beta", "critic_loss"):
        assert column in train[0]
    assert "main_td_loss" not in train[0]  # a one-critic method logs no second pass over its critic
    assert [int(r["iteration"]) for r in train] == list(range(1, len(train) + 1))
    # The env_steps of an evaluation is when its multiple was reached: after the
    # previous iteration's steps and no later than its own iteration's.
    iteration_steps = [0] + [int(r["env_steps"]) for r in train]
    for r in evals[1:]:
        assert any(a < int(r["env_steps"]) <= a + 256 for a in iteration_steps)
    stored = EgoConfig.from_toml(out / "config.toml")  # the resolved config reads back
    assert stored.train == EgoConfig.from_toml(tiny).train


@pytest.mark.parametrize("method, opponent", [("vbrs", "random"), ("rnd", "bouncing")])
def test_resume_after_a_kill_equals_an_uninterrupted_run(tiny, tmp_path, method, opponent):
    args = ["--method", method, "--opponent", opponent, "--seed", "3", "--episodes", "12", "--config", str(tiny)]
    assert cli(*args, "--out", str(tmp_path / "whole")) == 0
    config = EgoConfig.from_toml(tiny)
    run = RunSpec(method=method, opponent=opponent, seed=3, episodes=12)
    with pytest.raises(Killed):
        train_ego(RunRecord(run, config.train, config.method_config(method), DuelConfig()), tmp_path / "cut",
                  quiet=True, on_iteration=kill_after(6))
    killed_evals = rows(tmp_path / "cut" / "eval.csv")
    assert 0 < len(killed_evals) < 4
    # A kill between writing a row and the checkpoint leaves a row the checkpoint does not know.
    with open(tmp_path / "cut" / "eval.csv", "a") as fh:
        fh.write("999,1,0.0,0.0,1.0,0.0,0.0,0.0\n")
    assert cli(*args, "--out", str(tmp_path / "cut")) == 0
    for name in ("eval.csv", "train.csv"):
        assert rows(tmp_path / "cut" / name) == rows(tmp_path / "whole" / name), name
    assert len(rows(tmp_path / "whole" / "eval.csv")) == 4


def test_same_seed_same_results_other_seed_other_results(tiny, tmp_path):
    for name, seed in (("a", "0"), ("b", "0"), ("c", "1")):
        assert cli("--method", "bsrs", "--opponent", "random", "--seed", seed, "--episodes", "8",
                   "--config", str(tiny), "--out", str(tmp_path / name)) == 0
    assert rows(tmp_path / "a" / "eval.csv") == rows(tmp_path / "b" / "eval.csv")
    assert rows(tmp_path / "a" / "train.csv") == rows(tmp_path / "b" / "train.csv")
    assert rows(tmp_path / "a" / "train.csv") != rows(tmp_path / "c" / "train.csv")


def test_evaluation_is_fixed_per_index_and_never_feeds_learning(tiny, tmp_path):
    hp = EgoConfig.from_toml(tiny).train
    torch.manual_seed(0)
    arena = DuelConfig()
    cohort = Cohort([RunSpec(method="ppo", opponent="random", seed=0, episodes=100)], hp, None, arena)
    actor, factory = cohort.actor(0), opponent_factory("random", arena)
    assert evaluate(actor, factory, 2, hp, arena) == evaluate(actor, factory, 2, hp, arena)
    greedy = hp.replace(eval_deterministic=True)
    assert evaluate(actor, factory, 5, greedy, arena) == evaluate(actor, factory, 5, greedy, arena)
    assert not hp.eval_deterministic  # docs/model.md §4: the policy is evaluated as it is, sampling its actions
    assert evaluate(actor, factory, 5, hp, arena)["j_hat"] != evaluate(actor, factory, 5, greedy, arena)["j_hat"]
    # Training is the same whether evaluations run every 4 episodes or never.
    rare = tmp_path / "rare.toml"
    rare.write_text(TINY.replace("eval_every = 4", "eval_every = 1000"))
    for name, config in (("often", tiny), ("rare", rare)):
        assert cli("--method", "vbrs", "--opponent", "random", "--episodes", "8", "--config", str(config),
                   "--out", str(tmp_path / name)) == 0
    assert rows(tmp_path / "often" / "train.csv") == rows(tmp_path / "rare" / "train.csv")
    assert len(rows(tmp_path / "often" / "eval.csv")) == 3 and len(rows(tmp_path / "rare" / "eval.csv")) == 1


def test_refuses_to_resume_another_config(tiny, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "4", "--config", str(tiny),
               "--out", str(out)) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "4", "--seed", "1",
               "--config", str(tiny), "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert "refusing to resume" in err and "seed" in err
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "4", "--actor", "a2c",
               "--config", str(tiny), "--out", str(out)) == 2
    assert "actor" in capsys.readouterr().err
    # The same command again: the run is complete, nothing changes.
    assert cli("--method", "ppo", "--opponent", "stationary", "--episodes", "4", "--config", str(tiny),
               "--out", str(out)) == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a2c_actor_runs(tiny, tmp_path):
    assert cli("--method", "vbrs-fixed", "--actor", "a2c", "--opponent", "stationary", "--episodes", "4",
               "--config", str(tiny), "--out", str(tmp_path / "run")) == 0
    train = rows(tmp_path / "run" / "train.csv")
    assert all(float(r["beta"]) == 0.01 for r in train)
    assert "actor = \"a2c\"" in (tmp_path / "run" / "config.toml").read_text()


@pytest.mark.parametrize("args, code, message", [
    (["--method", "sac", "--opponent", "stationary"], 2, "invalid choice"),
    (["--method", "ppo", "--opponent", "stationary", "--episodes", "-5"], 2, "at least 1"),
    (["--method", "ppo", "--opponent", "stationary", "--episodes", "0"], 2, "at least 1"),
    (["--method", "ppo", "--opponent", "stationary", "--seed", "x"], 2, "expected an integer"),
    (["--method", "ppo", "--opponent", "stationary", "--actor", "sac"], 2, "invalid choice"),
])
def test_bad_arguments_exit_2_and_write_nothing(tmp_path, capsys, args, code, message):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        cli(*args, "--out", str(out))
    assert exc.value.code == code
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_missing_and_wrong_opponent_files(tmp_path, capsys):
    out = tmp_path / "run"

    def refuse(path, seed, arena):
        raise ValueError(f"{path}: not an opponent file")
    assert cli("--method", "ppo", "--opponent", str(tmp_path / "nope.pt"), "--out", str(out), loader=refuse) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli("--method", "ppo", "--opponent", "chaser", "--out", str(out), loader=refuse) == 2  # a typo of a name
    assert "no such file" in capsys.readouterr().err
    wrong = tmp_path / "notes.txt"
    wrong.write_text("not a policy")
    assert cli("--method", "ppo", "--opponent", str(wrong), "--out", str(out), loader=refuse) == 2
    assert "notes.txt: not an opponent file" in capsys.readouterr().err
    assert cli("--method", "ppo", "--opponent", str(wrong), "--out", str(out)) == 2  # no loader: names only
    assert "not a scripted opponent" in capsys.readouterr().err
    assert not out.exists()


def test_opponent_file_is_loaded_through_the_callers_loader(tmp_path):
    from duel2d.scripted import Still
    path = tmp_path / "b.pt"
    path.write_bytes(b"x")
    seeds = []

    def load(p, seed, arena):
        seeds.append((p, seed))
        return Still()
    factory = opponent_factory(str(path), DuelConfig(), load_file=load)
    assert callable(factory(7)) and seeds == [(path, 0), (path, 7)]  # checked once up front, then per seed


def test_bad_config_exits_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    out = tmp_path / "run"
    for text, key in (("gama = 0.9\n", "gama"), ("epochs = 0\n", "epochs"), ("[vbrs]\nbeta_mx = 1.0\n", "beta_mx"),
                      ("[sac]\nx = 1\n", "[sac]"), ("clip = \"big\"\n", "clip")):
        bad.write_text(text)
        assert cli("--method", "vbrs", "--opponent", "stationary", "--config", str(bad), "--out", str(out)) == 2
        assert key in capsys.readouterr().err
    assert cli("--method", "vbrs", "--opponent", "stationary", "--config", str(tmp_path / "none.toml"),
               "--out", str(out)) == 2
    assert "not found" in capsys.readouterr().err
    assert not out.exists()


def test_tensorboard_writes_the_scalars(tmp_path):
    pytest.importorskip("torch.utils.tensorboard")
    code = cli("--method", "ppo", "--opponent", "stationary", "--episodes", "1",
               "--tensorboard", str(tmp_path / "tb"), "--out", str(tmp_path / "run"))
    assert code == 0 and any((tmp_path / "tb").iterdir())


def test_tensorboard_needs_its_package(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # as if tensorboard were not installed
    out = tmp_path / "run"
    code = cli("--method", "ppo", "--opponent", "stationary", "--episodes", "1",
               "--tensorboard", str(tmp_path / "tb"), "--out", str(out))
    assert code == 2
    assert "pip install 'duel2d-league[tensorboard]'" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "tb").exists()


def test_config_file_mirrors_the_defaults():
    assert EgoConfig.from_toml("configs/ego.toml") == EgoConfig.from_toml(None)
    hp = TrainConfig()
    assert (hp.gamma, hp.gae_lambda, hp.actor_lr, hp.critic_lr, hp.clip, hp.ent_coef) == (
        0.99, 0.95, 3e-4, 1e-3, 0.2, 0.005)
    assert (hp.epochs, hp.minibatch, hp.num_envs, hp.num_steps, hp.max_grad_norm) == (10, 1024, 16, 256, 0.5)
    assert (hp.hidden_layers, hp.hidden_units, hp.log_std_min, hp.log_std_max) == (5, 128, -5.0, 0.5)
    assert (hp.eval_every, hp.eval_episodes) == (50, 50)
    with pytest.raises(ConfigError, match="minibatch"):
        TrainConfig(minibatch=5000)


def test_progress_bar_only_on_a_terminal_outside_ci(monkeypatch):
    fake = io.StringIO()
    fake.isatty = lambda: True
    monkeypatch.setattr(sys, "stderr", fake)
    monkeypatch.delenv("CI", raising=False)
    bar = Progress(100, "ppo", quiet=False, done=10)
    bar.show(20, 4096, 0.5, 0.001)
    bar.show(30, 8192, 0.6, 0.002)
    bar.close()
    shown = fake.getvalue().split("\r")[-1]  # the bar rewritten in place, as it was left
    assert shown.startswith("ppo:") and "30/100" in shown and "win 0.60" in shown and "beta 0.00200" in shown
    assert "steps/s" in shown and shown.endswith("\n")
    for quiet, ci in ((True, None), (False, "true")):
        if ci:
            monkeypatch.setenv("CI", ci)
        assert not Progress(100, "ppo", quiet=quiet).enabled
    monkeypatch.delenv("CI", raising=False)
    fake.isatty = lambda: False
    assert not Progress(100, "ppo", quiet=False).enabled
    before = fake.getvalue()
    off = Progress(100, "ppo", quiet=False)
    off.show(50, 4096, 0.5, 0.0)
    off.close()
    assert fake.getvalue() == before  # off a terminal, nothing is written before the log interval
    monkeypatch.setattr(progress, "LOG_INTERVAL_S", 0.0)
    logged = Progress(100, "ppo", quiet=False)
    logged.show(50, 4096, 0.5, 0.0)
    logged.show(60, 8192, 0.5, 0.0)
    lines = fake.getvalue()[len(before):].splitlines()
    assert len(lines) == 2 and "ppo: 60/100 episodes, win 0.50, beta 0.00000, " in lines[1]
    assert "\r" not in fake.getvalue()[len(before):] and lines[1].endswith("steps/s")   # plain lines, for a log
    for quiet, ci in ((True, None), (False, "true")):
        if ci:
            monkeypatch.setenv("CI", ci)
        silent = Progress(100, "ppo", quiet=quiet)
        silent.show(70, 9000, 0.5, 0.0)
        assert len(fake.getvalue()[len(before):].splitlines()) == 2
