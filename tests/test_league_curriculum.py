"""The opponent curriculum (docs/model.md §3): scripted partners, a tiny whole run, resume, bad input."""

import csv
import math

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from agents.networks import Actor, ActorPolicy
from duel2d import DuelConfig, duel_v0
from duel2d.scripted import Bouncing, Still
from league.config import CurriculumConfig, LeagueConfig
from league.curriculum import train_league
from league.partners import PartnerMix, selfplay_partner
from league.policy import load_policy, read_policy_file, save_policy
from study.cli import main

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
        positions.append(list(env.world.positions[0]))
        velocities.append(list(env.world.velocities[0]))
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
    opponent = train_league(tiny_league(), seed=0, out=tmp_path, quiet=True, duel_config=CFG)
    snapshots = sorted(tmp_path.glob("snapshot_*.pt"))
    assert [p.name for p in snapshots] == [f"snapshot_{k:02d}.pt" for k in range(1, 16)]
    payload = read_policy_file(opponent)
    assert (payload["kind"], payload["stage"], payload["iteration"]) == ("opponent", 3, 15)
    policy = load_policy(opponent, env_config=CFG, seed=0)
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


class Constant:
    """A policy that always plays ``value`` and records the reset masks it is given."""

    def __init__(self, value):
        self.value, self.resets = value, []

    def __call__(self, obs):
        return np.full((len(obs), 2), self.value, dtype=np.float32)

    def reset(self, done):
        self.resets.append(np.array(done))


def test_partner_mix_gives_each_arena_to_its_member_every_step():
    members = [Constant(0.0), Constant(1.0), Constant(2.0)]
    mix = PartnerMix(members, [0, 0, 2, 1])
    actions = mix(np.zeros((6, 28), dtype=np.float32))  # arena i plays assignment[i % 4]
    np.testing.assert_array_equal(actions[:, 0], [0, 0, 2, 1, 0, 0])
    mix.reset(np.array([True, False, True, False, False, True]))
    np.testing.assert_array_equal(members[0].resets[-1], [True, False, False, True])  # arenas 0, 1, 4, 5
    np.testing.assert_array_equal(members[1].resets[-1], [False])                     # arena 3
    np.testing.assert_array_equal(members[2].resets[-1], [True])                      # arena 2


def test_selfplay_partner_is_the_latest_copy_by_default_and_a_pool_beside_it_on_request():
    latest, earlier = Actor(28, 2, 16, 2), [Actor(28, 2, 16, 2) for _ in range(2)]
    obs = torch.randn(8, 28)
    spec = selfplay_partner(latest, earlier, 0.0, 16, seed=0, duel_config=CFG)
    assert isinstance(spec, ActorPolicy) and spec.actor is not latest  # a frozen copy (docs/model.md §3)
    assert torch.equal(spec.actor(obs)[0], latest(obs)[0])
    mix = selfplay_partner(latest, earlier, 0.25, 16, seed=0, duel_config=CFG)
    assert list(mix.assignment[:12]) == [0] * 12 and sorted(mix.assignment[12:]) == [1, 2, 3, 4]
    assert torch.equal(mix.members[0].actor(obs)[0], latest(obs)[0])
    # The pool: the still and bouncing partners and copies of the earlier Bs, never the latest.
    pool = selfplay_partner(latest, earlier, 1.0, 400, seed=1, duel_config=CFG).members[1:]
    kinds = {type(m).__name__ for m in pool}
    assert kinds == {"Still", "Bouncing", "ActorPolicy"}
    means = {tuple(m.actor(obs)[0][0].tolist()) for m in pool if isinstance(m, ActorPolicy)}
    assert means == {tuple(a(obs)[0][0].tolist()) for a in earlier}


class Killed(Exception):
    pass


def straight_and_resumed(config, seed, tmp_path, kill_after, unmade):
    """B's final weights from an uninterrupted run and from one killed after stage ``kill_after``
    (which must not have written ``unmade`` yet), then rerun."""
    straight = train_league(config, seed=seed, out=tmp_path / "straight", quiet=True, duel_config=CFG)

    def kill(stage, trainer):
        if stage.name == kill_after:
            raise Killed

    with pytest.raises(Killed):
        train_league(config, seed=seed, out=tmp_path / "killed", quiet=True, duel_config=CFG, on_stage=kill)
    assert not (tmp_path / "killed" / unmade).exists()
    resumed = train_league(config, seed=seed, out=tmp_path / "killed", quiet=True, duel_config=CFG)
    return read_policy_file(straight)["state_dict"], read_policy_file(resumed)["state_dict"]


def test_resume_after_a_kill_gives_the_uninterrupted_result(tmp_path):
    a, b = straight_and_resumed(tiny_league(iterations=3), 1, tmp_path, kill_after="stage2",
                                unmade="snapshot_01.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    straight_rows = [r[:-1] for r in csv.reader((tmp_path / "straight" / "stages.csv").open())]
    resumed_rows = [r[:-1] for r in csv.reader((tmp_path / "killed" / "stages.csv").open())]
    assert len(straight_rows) > 1 and straight_rows == resumed_rows  # all but wall_s


def test_a_tiny_curriculum_with_past_partners_resumes_and_differs_from_pure_self_play(tmp_path):
    spec = tiny_league(iterations=3)
    pooled = LeagueConfig(spec.curriculum.replace(selfplay_past_share=0.5), spec.train)
    a, b = straight_and_resumed(pooled, 2, tmp_path, kill_after="selfplay_02", unmade="snapshot_03.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    c = read_policy_file(train_league(spec, seed=2, out=tmp_path / "spec", quiet=True,
                                      duel_config=CFG))["state_dict"]
    assert any(not torch.equal(a[k], c[k]) for k in a)  # the pool changed what B trained against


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
    train_league(tiny_league(iterations=2), seed=0, out=tmp_path, quiet=True, duel_config=CFG)
    assert main(["tournament", str(tmp_path), "--episodes", "4", "--quiet"]) == 0
    with (tmp_path / "tournament" / "ratings.csv").open() as fh:
        names = {row["player"] for row in csv.DictReader(fh)}
    assert names == {"snapshot_01", "snapshot_02", "stationary", "bouncing"}
    assert "strongest:" in capsys.readouterr().out
