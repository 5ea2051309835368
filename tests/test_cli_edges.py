"""The command line's edges: Ctrl-C at start-up, outputs that cannot be written, torch's thread count."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import league.play
import league.tournament
from agents.networks import Actor
from duel2d import ACT_DIM, OBS_DIM, DuelConfig, save_gif
from duel2d.scripted import make_policy
from league.play import torch_threads
from league.policy import save_policy
from study.cli import league as league_commands
from study.cli import main

# The ``duel2d-league`` script as pip installs it (its entry point), with a Ctrl-C that lands where one
# at start-up does: while torch is imported, seconds long. Its SIGINT handler raises KeyboardInterrupt
# there, as this finder does.
CTRL_C_WHILE_IMPORTING_TORCH = """
import sys
from importlib.metadata import entry_points

class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == "torch":
            raise KeyboardInterrupt
        return None

sys.meta_path.insert(0, CtrlC())
sys.argv = ["duel2d-league", *sys.argv[1:]]
(script,) = entry_points(group="console_scripts", name="duel2d-league")
sys.exit(script.load()())
"""
# /proc takes no new file, though os.access says that root may write there.
NO_NEW_FILE = Path("/proc")
needs_proc = pytest.mark.skipif(not (NO_NEW_FILE / "self").is_dir(), reason="needs Linux's /proc")


def opponent_file(path: Path) -> Path:
    torch.manual_seed(0)
    return save_policy(path, Actor(OBS_DIM, ACT_DIM, 16, 1), DuelConfig(), kind="opponent", stage=3, iteration=1,
                       episodes=1)


@pytest.mark.parametrize("argv", [["train-ego", "--method", "ppo"], ["--help"]])
def test_ctrl_c_during_start_up_prints_the_one_line_of_a_later_one(argv):
    done = subprocess.run([sys.executable, "-c", CTRL_C_WHILE_IMPORTING_TORCH, *argv], capture_output=True,
                          text=True, timeout=120)
    command = "duel2d-league" + (f" {argv[0]}" if not argv[0].startswith("-") else "")
    assert done.stderr == f"{command}: interrupted; rerun the same command to resume\n"
    assert done.returncode == 130 and done.stdout == ""


@needs_proc
def test_play_refuses_an_unwritable_gif_before_the_first_episode(capsys):
    assert main(["play", "--episodes", "1", "--gif", str(NO_NEW_FILE / "duel.gif")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"duel2d-league play: error: --gif {NO_NEW_FILE / 'duel.gif'}: cannot write to " \
                           f"{NO_NEW_FILE / 'duel.gif'}: No such file or directory\n"


@pytest.mark.parametrize("where", ["unwritable", "a directory"])
def test_mix_refuses_an_unwritable_out_before_reading_its_members(tmp_path, monkeypatch, capsys, where):
    if where == "unwritable" and not (NO_NEW_FILE / "self").is_dir():
        pytest.skip("needs Linux's /proc")
    members = [str(opponent_file(tmp_path / f"b{i}.pt")) for i in range(2)]

    def read(path, *args, **kwargs):
        raise AssertionError(f"{path} read before --out was checked")
    monkeypatch.setattr(league_commands.policy, "load_policy", read)
    out = NO_NEW_FILE / "mix.pt" if where == "unwritable" else tmp_path
    assert main(["mix", *members, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"duel2d-league mix: error: cannot write to {out}: ") and err.count("\n") == 1
    assert ("is a directory" in err) == (where == "a directory")


@needs_proc
def test_tournament_refuses_an_unwritable_out_before_any_game(tmp_path, monkeypatch, capsys):
    league_dir = tmp_path / "league"
    league_dir.mkdir()
    opponent_file(league_dir / "snapshot_01.pt")

    def play(*args, **kwargs):
        raise AssertionError("a game was played before --out was checked")
    monkeypatch.setattr(league.tournament, "round_robin", play)
    out = NO_NEW_FILE / "tournament"
    assert main(["tournament", str(league_dir), "--episodes", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"duel2d-league tournament: error: cannot write to {out}: ") and err.count("\n") == 1


@pytest.mark.parametrize("fps", [0, -5, float("nan")])
def test_save_gif_refuses_a_frame_rate_that_is_not_positive(tmp_path, fps):
    with pytest.raises(ValueError, match="fps must be a positive number"):
        save_gif([np.zeros((8, 8, 3), np.uint8)], tmp_path / "a.gif", fps=fps)
    assert not (tmp_path / "a.gif").exists()


def test_play_runs_its_policies_on_one_torch_thread(monkeypatch, capsys):
    seen = []

    def counting(name, seed, arena):
        policy = make_policy(name, seed, arena)

        def act(observations):
            seen.append(torch.get_num_threads())
            return policy(observations)
        act.reset = policy.reset
        return act
    monkeypatch.setattr(league.play, "make_policy", counting)
    with torch_threads(2):
        assert main(["play", "--episodes", "1", "--a", "chase", "--b", "stationary"]) == 0
        assert torch.get_num_threads() == 2  # as it was before
    assert seen and set(seen) == {1}


def test_a_tournament_plays_on_one_torch_thread(monkeypatch):
    seen = []
    play_episodes = league.tournament.play_episodes

    def counting(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return play_episodes(*args, **kwargs)
    monkeypatch.setattr(league.tournament, "play_episodes", counting)
    players = {name: (lambda seed, name=name: make_policy(name, seed)) for name in ("chase", "stationary")}
    with torch_threads(2):
        league.tournament.round_robin(players, 1, seed=0, config=DuelConfig())
        assert torch.get_num_threads() == 2
    assert seen == [1, 1]  # both seatings
