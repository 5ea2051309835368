"""The opponent curriculum (SPEC §3): scripted partners, a tiny whole run, resume, bad input."""

import csv
import math

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from duel2d import DuelConfig, duel_v0
from duel2d.scripted import Bouncing, Still
from league.cli import main
from league.curriculum import CurriculumConfig, LeagueConfig, train_league
from league.policy import load_policy, read_policy_file, save_policy
from agents.networks import Actor

CFG = DuelConfig()


def run_partner(policy, steps, options=None, seed=0):
    """Seat a plays ``policy``; seat b stays still. Returns a's positions and velocities per step."""
    env = duel_v0.parallel_env(max_cycles=10_000)
    obs, _ = env.reset(seed=seed, options=options)
    policy.reset(np.ones(1, dtype=bool))
    positions, velocities = [], []
    for _ in range(steps):
        obs, *_ = env.step({"a": policy(obs["a"][None])[0], "b": np.zeros(2)})
        if not env.agents:
            break
        positions.append(list(env._p[0]))
        velocities.append(list(env._v[0]))
    return np.array(positions), np.array(velocities)


def test_the_still_partner_never_moves():
    start = (-7.5, -7.0)
    positions, velocities = run_partner(Still(), 200, {"positions": {"a": start}})
    np.testing.assert_array_equal(positions, np.tile(start, (len(positions), 1)))
    np.testing.assert_array_equal(velocities, 0.0)


def test_the_bouncing_partner_keeps_its_speed_and_reflects():
    partner = Bouncing(seed=3)
    positions, velocities = run_partner(partner, 600)
    target = partner.target_speed[0]
    assert CFG.v_max * 0.5 <= target <= CFG.v_max
    speed = np.linalg.norm(velocities, axis=1)
    tol = 1e-6  # the partner reads its velocity from float32 observations
    # It reaches its speed (a_max dt = 0.2 m/s per step) and then holds it between contacts.
    cruising = speed[int(math.ceil(target / (CFG.a_max * CFG.dt))) + 1:]
    at_speed = np.isclose(cruising, target, atol=tol)
    assert at_speed.mean() > 0.8
    # A contact costs 1 - eta of its speed; it regains it within a few steps.
    dips = cruising[~at_speed]
    assert len(dips) > 0 and np.all(dips >= CFG.eta * target - tol)
    # Straight lines between reflections: the heading changes only at the dips.
    direction = velocities / np.linalg.norm(velocities, axis=1, keepdims=True)
    turns = np.flatnonzero(np.einsum("ij,ij->i", direction[1:], direction[:-1]) < 1 - 1e-9)
    assert len(turns) >= 2  # it did bounce off walls or obstacles
    for t in turns:
        assert not np.isclose(speed[t + 1], target, atol=tol)  # each turn is a contact, at reduced speed


TINY_PPO = TrainConfig(num_envs=4, num_steps=32, minibatch=64, epochs=1, hidden_units=16, hidden_layers=2,
                       eval_every=1000, eval_episodes=2)


def tiny_league(iterations=15):
    return LeagueConfig(CurriculumConfig(stage1_episodes=2, stage2_episodes=2, iterations=iterations,
                                         selfplay_episodes=2), TINY_PPO)


def test_a_tiny_curriculum_makes_fifteen_snapshots_and_a_playable_opponent(tmp_path):
    opponent = train_league(tiny_league(), seed=0, out=tmp_path, quiet=True)
    snapshots = sorted(tmp_path.glob("snapshot_*.pt"))
    assert [p.name for p in snapshots] == [f"snapshot_{k:02d}.pt" for k in range(1, 16)]
    payload = read_policy_file(opponent)
    assert (payload["kind"], payload["stage"], payload["iteration"]) == ("opponent", 3, 15)
    policy = load_policy(opponent, seed=0)
    env = duel_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step({"a": np.zeros(2), "b": policy(obs["b"])})
    with (tmp_path / "stages.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["stage"], r["iteration"]) for r in rows[:3]] == [("1", "0"), ("2", "0"), ("3", "1")]
    assert len(rows) == 17 and all(0.0 <= float(r["win_rate"]) <= 1.0 for r in rows)
    assert (tmp_path / "stages.png").stat().st_size > 1000
    # The self-play snapshots differ: B kept learning between them.
    first, last = read_policy_file(snapshots[0])["state_dict"], payload["state_dict"]
    assert any(not torch.equal(first[k], last[k]) for k in first)


class Killed(Exception):
    pass


def test_resume_after_a_kill_gives_the_uninterrupted_result(tmp_path):
    config = tiny_league(iterations=3)
    straight = train_league(config, seed=1, out=tmp_path / "straight", quiet=True)

    def kill_after_stage2(stage, trainer):
        if stage.name == "stage2":
            raise Killed

    with pytest.raises(Killed):
        train_league(config, seed=1, out=tmp_path / "killed", quiet=True, on_stage=kill_after_stage2)
    assert not (tmp_path / "killed" / "snapshot_01.pt").exists()
    resumed = train_league(config, seed=1, out=tmp_path / "killed", quiet=True)
    a, b = read_policy_file(straight)["state_dict"], read_policy_file(resumed)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "straight" / "stages.csv").read_text() != ""
    straight_rows = [r[:-1] for r in csv.reader((tmp_path / "straight" / "stages.csv").open())]
    resumed_rows = [r[:-1] for r in csv.reader((tmp_path / "killed" / "stages.csv").open())]
    assert straight_rows == resumed_rows  # all but wall_s


def test_train_opponent_refuses_a_bad_config(tmp_path, capsys):
    bad = tmp_path / "league.toml"
    bad.write_text("[curriculum]\nstage1_episodes = -5\n")
    assert main(["train-opponent", "--config", str(bad), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "stage1_episodes" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_tournament_refuses_missing_and_corrupt_league_directories(tmp_path, capsys):
    assert main(["tournament", str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "snapshot_01.pt").write_bytes(b"corrupt")
    assert main(["tournament", str(tmp_path), "--quiet"]) == 2
    assert "not an opponent file" in capsys.readouterr().err


def test_tournament_refuses_a_snapshot_from_another_env_config(tmp_path, capsys):
    save_policy(tmp_path / "snapshot_01.pt", Actor(28, 2, 16, 2), DuelConfig(d_max=5.0), kind="snapshot",
                stage=3, iteration=1, episodes=1)
    assert main(["tournament", str(tmp_path), "--quiet"]) == 2
    assert "d_max" in capsys.readouterr().err


def test_tiny_league_then_tournament_end_to_end(tmp_path, capsys):
    train_league(tiny_league(iterations=2), seed=0, out=tmp_path, quiet=True)
    assert main(["tournament", str(tmp_path), "--episodes", "4", "--quiet"]) == 0
    with (tmp_path / "tournament" / "ratings.csv").open() as fh:
        names = {row["player"] for row in csv.DictReader(fh)}
    assert names == {"snapshot_01", "snapshot_02", "stationary", "bouncing"}
    assert "strongest:" in capsys.readouterr().out
