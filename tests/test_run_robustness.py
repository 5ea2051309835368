"""Hostile conditions for the files a run writes: two writers, damaged files, unwritable places,
out-of-range seeds, and a finished study whose eval.csv was damaged afterwards."""

from __future__ import annotations

import csv
import os
import re

import numpy as np
import pytest

from agents.rundir import RunDir
from agents.networks import Actor
from duel2d import ACT_DIM, OBS_DIM, DuelConfig
from league.policy import OpponentFileError, load_policy, save_policy
from study.cli import main

TINY = """num_envs = 4
num_steps = 32
epochs = 1
minibatch = 64
hidden_layers = 1
hidden_units = 16
eval_every = 10
eval_episodes = 4
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def train(out, config, *extra, episodes="20"):
    return main(["train-ego", "--method", "ppo", "--opponent", "stationary", "--episodes", episodes,
                 "--config", str(config), "--out", str(out), "--quiet", *extra])


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_a_second_writer_of_a_run_directory_is_refused(tmp_path, tiny, capsys):
    out = tmp_path / "run"
    out.mkdir()
    with RunDir(out).lock():  # another process writing the run, as a sweep's worker would
        assert train(out, tiny) == 2
        assert "in use by another process" in one_line_error(capsys)
    assert not (out / "eval.csv").exists()
    assert train(out, tiny) == 0  # once the lock is free the run goes ahead


def flip_two_bytes(path):
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle] ^= 0xFF
    data[middle + 17] ^= 0x55
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["flipped", "truncated", "empty", "random"])
def test_a_damaged_checkpoint_is_refused_in_one_line(tmp_path, tiny, capsys, damage):
    out = tmp_path / "run"
    assert train(out, tiny, episodes="10") == 0
    capsys.readouterr()
    path = out / "checkpoint.pt"
    if damage == "flipped":
        flip_two_bytes(path)
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    assert train(out, tiny, episodes="10") == 2
    line = one_line_error(capsys)
    assert "checkpoint.pt" in line and "damaged" in line and "delete" in line


def test_a_damaged_opponent_file_is_refused(tmp_path):
    path = save_policy(tmp_path / "b.pt", Actor(OBS_DIM, ACT_DIM), DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)
    load_policy(path)
    flip_two_bytes(path)
    with pytest.raises(OpponentFileError, match="damaged"):
        load_policy(path)


def test_an_opponent_file_stays_valid_when_only_the_reward_weights_differ(tmp_path):
    path = save_policy(tmp_path / "b.pt", Actor(OBS_DIM, ACT_DIM), DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)
    assert callable(load_policy(path, env_config=DuelConfig(k_ang=0.1, k_dist=0.15)))
    with pytest.raises(OpponentFileError, match="eta"):
        load_policy(path, env_config=DuelConfig(eta=0.5))


def test_a_trained_run_directory_plays_as_an_opponent(tmp_path, tiny, capsys):
    run = tmp_path / "run"
    assert train(run, tiny, episodes="10") == 0
    policy = load_policy(run, seed=3)
    assert policy(np.zeros((5, OBS_DIM), np.float32)).shape == (5, ACT_DIM)
    assert main(["play", "--episodes", "1", "--a", str(run), "--b", "stationary"]) == 0
    assert train(tmp_path / "against", tiny, "--seed", "1", episodes="10") == 0
    assert main(["train-ego", "--method", "ppo", "--opponent", str(run), "--episodes", "10", "--config", str(tiny),
                 "--out", str(tmp_path / "vs-run"), "--quiet"]) == 0


def test_commands_refuse_an_out_that_cannot_be_written(tmp_path, tiny, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    under_a_file = str(blocker / "out")
    assert train(under_a_file, tiny) == 2
    assert "cannot write to" in one_line_error(capsys)
    assert main(["sweep", "--opponent", "stationary", "--methods", "ppo", "--seeds", "1", "--episodes", "10",
                 "--config", str(tiny), "--out", under_a_file, "--quiet"]) == 2
    assert "cannot write to" in one_line_error(capsys)
    assert main(["train-opponent", "--stage-episodes", "1", "1", "1", "--iterations", "1", "--out", under_a_file,
                 "--quiet"]) == 2
    assert "cannot write to" in one_line_error(capsys)


@pytest.mark.parametrize("command", [
    ["train-ego", "--method", "ppo", "--opponent", "stationary", "--out", "x"],
    ["train-opponent", "--out", "x"],
    ["quickstart"],
])
def test_seeds_beyond_32_bits_are_refused_by_the_parser(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--seed", "99999999999999999999"])
    assert exit_info.value.code == 2
    assert "32 bits" in capsys.readouterr().err


@pytest.fixture
def finished_study(tmp_path, tiny):
    out = tmp_path / "study"
    assert main(["sweep", "--opponent", "stationary", "--methods", "ppo,vbrs", "--seeds", "3", "--episodes", "20",
                 "--config", str(tiny), "--out", str(out), "--quiet", "--workers", "2"]) == 0
    return out


def rewrite(path, edit):
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    path.write_text("".join(",".join(r) + "\n" for r in edit(rows)))


def test_sweep_and_report_agree_on_a_damaged_finished_run(finished_study, capsys):
    out = finished_study
    damaged = {
        "ppo/seed01": lambda rows: rows[:1] + rows[1:2] + rows[1:],                  # a repeated row
        "vbrs/seed02": lambda rows: [rows[0], rows[1][:2] + ["nan"] + rows[1][3:], *rows[2:]],   # one NaN cell
    }
    for name, edit in damaged.items():
        rewrite(out / name / "eval.csv", edit)
    (out / "vbrs" / "seed01" / "eval.csv").unlink()                                 # deleted
    damaged["vbrs/seed01"] = None
    rewrite(out / "ppo" / "seed00" / "eval.csv", lambda rows: rows[:2])            # truncated: intact, unfinished
    capsys.readouterr()
    assert main(["sweep", "--opponent", "stationary", "--methods", "ppo,vbrs", "--seeds", "3", "--episodes", "20",
                 "--config", str(out.parent / "tiny.toml"), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    for name in damaged:
        assert f"NOT RUN {name}" in err
    # The truncated run resumes from its checkpoint, which knows more rows than eval.csv has: refused too.
    assert "FAILED ppo/seed00: DamagedFileError" in err and "checkpoint expects" in err
    assert (out / "ppo" / "seed00" / "eval.csv").read_text().count("\n") == 2  # left as it was
    assert main(["report", str(out)]) == 0
    text = (out / "REPORT.md").read_text()
    for name in damaged:
        assert re.search(rf"`{name}` left out, damaged: eval.csv", text), name
    assert "`ppo`: unfinished runs left out" in text
    assert "nan" not in text.lower().replace("nan (", "")
    table2 = text.split("## Table 2", 1)[1].split("\n## ", 1)[0]
    assert "| `ppo` | 1 |" in table2 and "| `vbrs` | 1 |" in table2
    assert os.path.exists(out / "REPORT.md")
