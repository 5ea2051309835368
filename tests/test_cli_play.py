"""``duel2d-league play`` and the top-level command line."""

import re

import numpy as np
import pytest
import torch
from PIL import Image

from agents.networks import Actor
from duel2d import DuelConfig
from league.policy import save_policy
from study.cli import build_parser, main


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("quickstart", "play", "train-ego", "train-opponent", "tournament", "sweep", "report"):
        assert command in out


def test_play_prints_each_outcome_and_a_tally(capsys):
    assert main(["play", "--episodes", "3", "--seed", "1", "--a", "flank", "--b", "stationary"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:3]] == ["episode 0", "episode 1", "episode 2"]
    # Each episode line names seat a's outcome in words (the env's infos hold an Outcome code).
    for line in lines[:3]:
        assert re.fullmatch(r"episode \d: seat a \(flank\) win after \d+ steps", line), line
    # The flanking heuristic beats the still partner (tests/test_league_tournament.py measures it).
    assert lines[3].startswith("seat a (flank) vs seat b (stationary): 3 wins, 0 losses, 0 draws")


def test_play_is_seeded(capsys):
    main(["play", "--episodes", "2", "--seed", "4", "--a", "random", "--b", "bouncing"])
    first = capsys.readouterr().out
    main(["play", "--episodes", "2", "--seed", "4", "--a", "random", "--b", "bouncing"])
    assert capsys.readouterr().out == first


def test_play_takes_an_opponent_file_and_writes_a_gif(tmp_path, capsys):
    torch.manual_seed(0)
    path = save_policy(tmp_path / "opponent.pt", Actor(28, 2, 16, 2), DuelConfig(), kind="opponent", stage=3,
                       iteration=15, episodes=1)
    gif = tmp_path / "duel.gif"
    assert main(["play", "--episodes", "1", "--a", "flank", "--b", str(path), "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    steps = int(out.splitlines()[0].split("after ")[1].split(" steps")[0])
    with Image.open(gif) as image:
        assert image.n_frames == steps + 1  # the first observation and one frame per step
        assert np.asarray(image.convert("RGB")).shape[2] == 3


def test_play_refuses_bad_input(capsys):
    assert main(["play", "--a", "no-such-policy"]) == 2
    assert "no-such-policy" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["play", "--episodes", "0"])
    assert "--episodes: must be at least 1" in capsys.readouterr().err


def test_every_subcommand_has_a_handler():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.dest == "command")
    for name, sub in subparsers.choices.items():
        assert sub.get_default("handler") is not None, name


def test_play_checks_the_gif_path_before_playing(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    for bad, why in ((tmp_path / "file" / "duel.gif", "not a directory"), (tmp_path, "end in .gif"),
                     (tmp_path / "duel.txt", "end in .gif")):
        assert main(["play", "--episodes", "1", "--gif", str(bad)]) == 2
        captured = capsys.readouterr()
        assert captured.out == ""  # refused before the first episode
        assert len(captured.err.strip().splitlines()) == 1 and why in captured.err
    (tmp_path / "dir.gif").mkdir()
    assert main(["play", "--episodes", "1", "--gif", str(tmp_path / "dir.gif")]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_play_seeds_follow_the_one_rule(capsys):
    with pytest.raises(SystemExit):
        main(["play", "--seed", str(2**40)])
    assert "32 bits" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["play", "--seed", "-1"])
    assert main(["play", "--episodes", "1", "--seed", str(2**32 - 1)]) == 0


def test_play_says_to_pass_a_run_directory_not_its_checkpoint(tmp_path, capsys):
    from agents.config import TrainConfig
    from agents.methods import RunSpec
    from agents.run.record import RunRecord
    from agents.train import train_ego
    from duel2d.physics import DuelConfig
    hp = TrainConfig(num_envs=2, num_steps=32, minibatch=64, epochs=1, hidden_units=16, hidden_layers=2,
                     eval_every=5, eval_episodes=2)
    run = tmp_path / "run"
    train_ego(RunRecord(RunSpec(method="ppo", opponent="random", episodes=5), hp, None, DuelConfig()), run, quiet=True)
    for inner in ("checkpoint.pt", "actor.pt"):
        assert main(["play", "--episodes", "1", "--a", str(run / inner)]) == 2
        err = capsys.readouterr().err
        assert "pass the run directory" in err and len(err.strip().splitlines()) == 1
    assert main(["play", "--episodes", "1", "--a", str(run)]) == 0


def test_an_interrupted_command_says_how_to_resume(monkeypatch, capsys):
    import study.cli.ego

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(study.cli.ego, "train_ego", interrupted)
    assert main(["train-ego", "--method", "ppo", "--opponent", "random", "--out", "x", "--quiet"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "duel2d-league train-ego: interrupted; rerun the same command to resume"
