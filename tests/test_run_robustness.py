"""Hostile conditions for the files a run writes: two writers, damaged files, unwritable places,
out-of-range seeds, and a finished study whose eval.csv was damaged afterwards."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from agents.methods import RunSpec
from agents.networks import Actor
from agents.run.record import RunRecord
from agents.run.rundir import RunDir
from agents.run.storage import RunBusy
from agents.train import train_ego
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


def test_a_run_directory_held_by_another_process_is_busy_until_it_dies(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom agents.run.rundir import RunDir\n"
                               f"with RunDir({str(tmp_path)!r}).lock():\n    print('held', flush=True)\n"
                               "    time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunBusy, match="in use by another process"), RunDir(tmp_path).lock():
            pass
    finally:
        holder.kill()
        holder.wait()
    with RunDir(tmp_path).lock():  # the kernel released it with its holder
        pass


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


class RunsCode:
    """Unpickling this would run a shell command: a crafted checkpoint's payload."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def plant_code(run_dir, marker):
    """Replace a run's checkpoint with one whose unpickling would run code (an intact torch archive)."""
    torch.save({"format": "duel2d-league/checkpoint", "point": RunsCode(marker)}, run_dir / "checkpoint.pt")


def test_a_checkpoint_is_plain_data_and_one_with_pickled_code_is_refused_by_a_resume(tmp_path, tiny, capsys):
    out = tmp_path / "run"
    assert train(out, tiny, episodes="10") == 0
    assert isinstance(torch.load(out / "checkpoint.pt", weights_only=True), dict)  # no globals needed
    capsys.readouterr()
    marker = tmp_path / "pwned"
    plant_code(out, marker)
    assert train(out, tiny, episodes="10") == 2    # the same command resumes: it reads the checkpoint
    line = one_line_error(capsys)
    assert "checkpoint.pt: refused" in line and "could run code" in line
    assert not marker.exists()


def test_a_run_directory_plays_in_the_arena_it_trained_in_only(tmp_path):
    run = tmp_path / "run"
    hp = TrainConfig(num_envs=4, num_steps=32, epochs=1, minibatch=64, hidden_layers=1, hidden_units=16,
                     eval_every=10, eval_episodes=4)
    train_ego(RunRecord(RunSpec(method="ppo", episodes=10), hp, None, DuelConfig(eta=0.5)), run, quiet=True)
    for source in ("actor.pt", "checkpoint.pt"):   # a finished run's final actor; else its checkpoint's
        with pytest.raises(OpponentFileError, match="eta"):
            load_policy(run, env_config=DuelConfig())
        assert load_policy(run, env_config=DuelConfig(eta=0.5)).info["episodes"] >= 10
        (run / source).unlink()


def test_a_damaged_opponent_file_is_refused(tmp_path):
    path = save_policy(tmp_path / "b.pt", Actor(OBS_DIM, ACT_DIM), DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)
    load_policy(path, env_config=DuelConfig())
    flip_two_bytes(path)
    with pytest.raises(OpponentFileError, match="damaged"):
        load_policy(path, env_config=DuelConfig())


def test_an_opponent_file_stays_valid_when_only_the_reward_weights_differ(tmp_path):
    path = save_policy(tmp_path / "b.pt", Actor(OBS_DIM, ACT_DIM), DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)
    assert callable(load_policy(path, env_config=DuelConfig(k_ang=0.1, k_dist=0.15)))
    with pytest.raises(OpponentFileError, match="eta"):
        load_policy(path, env_config=DuelConfig(eta=0.5))


def test_a_trained_run_directory_plays_as_an_opponent(tmp_path, tiny, capsys):
    run = tmp_path / "run"
    assert train(run, tiny, episodes="10") == 0
    policy = load_policy(run, env_config=DuelConfig(), seed=3)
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


SWEEP = ["sweep", "--opponent", "stationary", "--methods", "ppo,vbrs", "--seeds", "3", "--episodes", "20", "--quiet"]


def sweep(out, *extra):
    return main([*SWEEP, "--config", str(out.parent / "tiny.toml"), "--out", str(out), *extra])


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
    rewrite(out / "ppo" / "seed00" / "eval.csv", lambda rows: rows[:2])  # whole rows cut: fewer than the checkpoint's
    damaged["ppo/seed00"] = None
    capsys.readouterr()
    assert sweep(out) == 1
    err = capsys.readouterr().err
    for name in damaged:
        assert f"NOT RUN {name}" in err
    assert re.search(r"NOT RUN ppo/seed00: \S*eval.csv has 1 of the 3 evaluation points of a finished run", err)
    assert (out / "ppo" / "seed00" / "eval.csv").read_text().count("\n") == 2  # left as it was
    assert main(["report", str(out)]) == 2
    assert "4 damaged runs, nothing written" in one_line_error(capsys)   # the same four as the sweep's
    assert not (out / "REPORT.md").exists()
    assert main(["report", str(out), "--skip-damaged"]) == 0
    text = (out / "REPORT.md").read_text()
    for name in damaged:
        assert re.search(rf"`{name}` left out, damaged \(`--skip-damaged`\): eval.csv", text), name
    assert re.search(r"`ppo/seed00` left out, damaged \(`--skip-damaged`\): eval.csv has 1 of the 3 evaluation "
                     r"points of a finished run", text)
    assert "unfinished runs left out" not in text
    assert not re.search(r"\bnan\b(?! \()", text.lower())  # a NaN printed as a number; "nan (why)" says why
    table2 = text.split("## Table 2", 1)[1].split("\n## ", 1)[0]
    assert "| `ppo` | 1 |" in table2 and "| `vbrs` | 1 |" in table2

    run = RunDir(out / "ppo" / "seed02")   # a finished run whose eval.csv is emptied
    run.eval_path.write_text("")
    config_text = run.config_path.read_text()
    for status in (run.status(), run.status(config_text)):   # the report's view, the sweep's
        assert status.kind == "damaged" and "has 0 of the 3 evaluation points of a finished run" in status.note


def test_a_dry_run_refuses_a_checkpoint_with_pickled_code_and_runs_nothing(finished_study, capsys):
    marker = finished_study.parent / "pwned"
    plant_code(finished_study / "ppo" / "seed01", marker)
    capsys.readouterr()
    assert sweep(finished_study, "--dry-run") == 0
    dry = capsys.readouterr().out
    assert re.search(r"ppo/seed01: .* not run: \S*checkpoint.pt: refused: .*could run code", dry)
    assert not marker.exists()


def cut_mid_row(path):
    text = path.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    path.write_text(text[: len(text) - 1 - len(last) // 2])


def set_cell(path, column, value, row=-1):
    def edit(rows):
        rows[row][rows[0].index(column)] = value
        return rows
    rewrite(path, edit)


def test_every_kind_of_damage_is_named_by_file_and_line_in_report_dry_run_and_sweep(finished_study, capsys):
    out = finished_study
    evals = {name: out / name / "eval.csv" for name in ("ppo/seed00", "ppo/seed01", "ppo/seed02", "vbrs/seed00",
                                                        "vbrs/seed01")}
    set_cell(evals["ppo/seed00"], "win_rate", "abc")
    set_cell(evals["ppo/seed01"], "win_rate", "nan")
    set_cell(evals["ppo/seed02"], "win_rate", "7.5")                   # once averaged in: a final win rate of 1.567
    set_cell(evals["vbrs/seed00"], "draw_rate", "0.5", row=2)          # win + loss + draw != 1
    cut_mid_row(evals["vbrs/seed01"])                                  # its checkpoint knows the cut row
    expected = {"ppo/seed00": r"eval.csv, line 4: unreadable row",
                "ppo/seed01": r"eval.csv, line 4: non-finite win_rate",
                "ppo/seed02": r"eval.csv, line 4: win_rate 7.5 outside \[0, 1\]",
                "vbrs/seed00": r"eval.csv, line 3: win, loss and draw rates sum to",
                "vbrs/seed01": r"eval.csv, line 4: unreadable row \(\d cells, the header has 8: cut short"}
    before = {name: path.read_bytes() for name, path in evals.items()}
    capsys.readouterr()

    assert main(["report", str(out)]) == 2
    line = one_line_error(capsys)
    assert "5 damaged runs, nothing written" in line and "--skip-damaged" in line
    for name, pattern in expected.items():
        assert re.search(rf"{name}: {pattern}", line), name

    assert main(["report", str(out), "--skip-damaged"]) == 0
    captured = capsys.readouterr()
    assert "(1 finished run of 2 methods)" in captured.out
    for name, pattern in expected.items():
        assert re.search(rf"left out, damaged: {name}: {pattern}", captured.err), name
    text = (out / "REPORT.md").read_text()
    coverage = text.split("## Coverage", 1)[1].split("\n## ", 1)[0]
    assert "| `ppo` | 0 | none | - | 0, 1, 2 | - |" in coverage          # damaged, not "missing"
    assert "| `vbrs` | 1 | 2 | - | 0, 1 | - |" in coverage
    assert "at episode" not in coverage
    for name, pattern in expected.items():
        assert re.search(rf"`{name}` left out, damaged \(`--skip-damaged`\): {pattern}", text), name

    assert sweep(out, "--dry-run") == 0
    dry = capsys.readouterr().out
    for name, pattern in expected.items():
        assert re.search(rf"{name}: .* not run: \S*{pattern}", dry), name
    assert "resume at" not in dry
    assert re.search(r"vbrs/seed01: .*cut short, within the 3 rows the run's checkpoint keeps", dry)

    assert sweep(out) == 1
    err = capsys.readouterr().err
    for name, pattern in expected.items():
        assert re.search(rf"NOT RUN {name}: \S*{pattern}", err), name
    assert {name: path.read_bytes() for name, path in evals.items()} == before   # left as they were


def test_a_half_row_is_dropped_only_beyond_the_rows_a_resume_keeps(tmp_path):
    from agents.run.rundir import read_csv_columns
    from agents.run.storage import DamagedFileError
    path = tmp_path / "eval.csv"
    path.write_text("episode,win_rate\n0,0.5\n10,0.25\n2")
    assert read_csv_columns(path, ("episode",), finite=True, resume_rows=2)["episode"].tolist() == [0, 10]
    for resume_rows in (None, 3):    # no checkpoint to cut it; a checkpoint that keeps it
        with pytest.raises(DamagedFileError, match=r"line 4: .*cut short"):
            read_csv_columns(path, ("episode",), finite=True, resume_rows=resume_rows)
    path.write_text("episode,win_rate\n0,0.5\n10,0.2")    # cut in its last cell: every cell there, no line end
    with pytest.raises(DamagedFileError, match=r"line 3: unreadable row \(no line end: cut short\)"):
        read_csv_columns(path, ("episode",), finite=True)
    assert read_csv_columns(path, ("episode",), finite=True, resume_rows=1)["episode"].tolist() == [0]
