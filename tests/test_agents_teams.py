"""Training a team (agents/teams.py, docs/model.md §5.8): the shared actor and its index, the lifted opponents,
a short run's statistics, resume and cohorts bit for bit, and the refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_agents_train import Killed, kill_after, rows

from agents.config import TeamTrainConfig, team_input_dim
from agents.methods import EgoConfig, RunSpec
from agents.networks import Actor
from agents.run.record import RunRecord
from agents.run.rundir import RunDir, save_actor
from agents.teams import TeamPolicy, play_team_episodes, team_opponent_factory, with_index
from agents.train import train_cohort, train_ego
from agents.vbrs import VBRSConfig
from duel2d import TeamLayout, TeamVectorEnv
from duel2d.physics import DuelConfig
from league.play import play, team_seat_policy
from league.policy import OpponentFileError, load_opponent, load_opponent_policy, save_policy
from study.cli import main

TINY = TeamTrainConfig(num_envs=4, num_steps=32, epochs=2, minibatch=64, hidden_layers=2, hidden_units=16,
                       eval_every=2, eval_episodes=2, team_size=2)


def opponent_file(path, obs_dim: int = 28, arena: DuelConfig | None = None):
    torch.manual_seed(0)
    return save_policy(path, Actor(obs_dim, 2, 16, 2), arena or DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)


def team_run(path, team_size: int, finished: bool = True):
    """A team run directory as the trainer leaves it, for its actor alone: config.toml and (finished) actor.pt."""
    path.mkdir()
    (path / "config.toml").write_text(TINY.replace(team_size=team_size).to_toml() + "[run]\nepisodes = 2\n")
    if finished:
        torch.manual_seed(1)
        save_actor(path / "actor.pt", Actor.from_config(TINY.replace(team_size=team_size)), episodes=2)
    return path


def test_the_shared_actor_reads_each_members_index_one_hot():
    assert [team_input_dim(n) for n in (1, 2, 3, 4)] == [30, 45, 60, 75]
    obs = np.ones((1, 2, TeamLayout(2).obs_dim), dtype=np.float32)  # two members who see the same
    inputs = with_index(obs)
    assert inputs.shape == (1, 2, 45)
    np.testing.assert_array_equal(inputs[0, :, :43], obs[0])
    np.testing.assert_array_equal(inputs[0, :, 43:], np.eye(2))
    torch.manual_seed(0)
    mean, _ = Actor.from_config(TINY)(torch.from_numpy(inputs))
    assert not torch.equal(mean[0, 0], mean[0, 1])  # the index alone lets them act differently


def test_a_lifted_opponent_plays_each_member_against_its_nearest_opponent():
    env = TeamVectorEnv(1, 2, seed=0)
    env.reset()
    # a_0, a_1, b_0, b_1: b_0's nearest is a_0 (4 m below it), b_1's is a_1 (4 m to its right)
    env.world.start(0, [(-7.0, 4.0), (6.0, 8.0), (-7.0, 8.0), (2.0, 8.0)])
    team_b = env.world.observations()[:, 2:]
    chase = team_opponent_factory("chase", 2, DuelConfig())
    own_frame = TeamPolicy(chase(0), chase.view, 2)(team_b)[0]
    world_frame = -own_frame  # team b plays in the frame rotated by 180 degrees
    a_max = DuelConfig().a_max
    np.testing.assert_allclose(world_frame, [[0.0, -a_max], [a_max, 0.0]], atol=1e-6)


def test_a_league_file_is_lifted_and_a_team_run_plays_with_its_index(tmp_path):
    league = team_opponent_factory(str(opponent_file(tmp_path / "b.pt")), 2, DuelConfig(), load_file=load_opponent)
    obs = np.zeros((3, 2, TeamLayout(2).obs_dim), dtype=np.float32)
    assert league.view(obs).shape == (3, 2, 28)
    team = team_opponent_factory(str(team_run(tmp_path / "team", 2)), 2, DuelConfig(), load_file=load_opponent)
    assert team.view(obs).shape == (3, 2, 45)
    assert TeamPolicy(team(0), team.view, 2)(obs).shape == (3, 2, 2)


def test_an_arena_state_goes_on_exactly_with_agents_eliminated():
    chase = team_opponent_factory("chase", 2, DuelConfig())
    play = TeamPolicy(chase(0), chase.view, 2)
    env, other = TeamVectorEnv(3, 2, seed=0), TeamVectorEnv(3, 2, seed=5)
    obs, _ = env.reset()
    other.reset()
    while env.world.alive.all():  # until someone is out mid-episode (an arena that ends starts anew)
        obs = env.step(np.concatenate([play(obs[:, :2]), play(obs[:, 2:])], axis=1))[0]
    other.set_arena_state(slice(0, 3), env.arena_state(slice(0, 3)))
    theirs = obs.copy()
    for _ in range(150):
        actions = np.concatenate([play(obs[:, :2]), play(obs[:, 2:])], axis=1)
        obs, reward, *_ = env.step(actions)
        theirs, their_reward, *_ = other.step(actions)
        np.testing.assert_array_equal(theirs, obs)
        np.testing.assert_array_equal(their_reward, reward)


def test_a_short_ppo_team_run_learns_to_face_its_opponents_in_small_steps(tmp_path):
    hp = TINY.replace(actor_lr=3e-3, critic_lr=3e-3, eval_every=1000)
    # 64-step episodes, two rollouts each: the odd iterations see their first halves, the even ones their ends
    train_ego(RunRecord(RunSpec(method="ppo", opponent="stationary", seed=0, episodes=24), hp, None,
                        DuelConfig(max_cycles=64)), tmp_path / "run", quiet=True)
    train = {k: np.array([float(row[k]) for row in rows(tmp_path / "run" / "train.csv")]) for k in
             ("reward_mean", "critic_loss", "entropy", "approx_kl", "clip_frac", "pg_loss")}
    assert len(train["reward_mean"]) == 11
    assert all(np.isfinite(v).all() for v in train.values())
    # against a still team b the reward is the dense one alone (§1.5): it rises as the members turn toward theirs
    first_halves = train["reward_mean"][::2]
    assert first_halves[-2:].mean() > first_halves[:2].mean() + 0.003
    # a Gaussian of 2 dimensions with log-std in [-5, 0.5], moved a little per update
    assert ((-7.2 < train["entropy"]) & (train["entropy"] < 3.9)).all()
    assert (np.abs(np.diff(train["entropy"])) < 0.5).all()
    assert ((train["approx_kl"] >= 0) & (train["approx_kl"] < 0.1)).all()
    assert ((train["clip_frac"] >= 0) & (train["clip_frac"] <= 1)).all()


def test_a_killed_and_resumed_team_cohort_gives_each_run_its_files_alone(tmp_path):
    arena = DuelConfig(max_cycles=64)
    path = str(opponent_file(tmp_path / "b.pt", arena=arena))
    make = team_opponent_factory(path, 2, arena, lambda file, seed, _: load_opponent_policy(file, seed=seed,
                                                                                            env_config=arena))
    runs = [RunSpec(method="vbrs", opponent=path, seed=seed, episodes=8) for seed in (0, 1)]
    vbrs, outs = VBRSConfig(), [tmp_path / "s0", tmp_path / "s1"]
    records = [RunRecord(run, TINY, vbrs, arena) for run in runs]
    train_ego(RunRecord(runs[0], TINY, vbrs, arena), tmp_path / "alone", quiet=True, make_opponent=make)
    with pytest.raises(Killed):
        train_cohort(records, outs, quiet=True, make_opponent=make, on_iteration=kill_after(2))
    assert len(rows(outs[0] / "train.csv")) == 2
    train_cohort(records, outs, quiet=True, make_opponent=make)
    for name in ("train.csv", "eval.csv"):
        assert rows(outs[0] / name) == rows(tmp_path / "alone" / name)
    assert len(rows(outs[0] / "eval.csv")) == 5
    assert (outs[1] / "actor.pt").is_file()


def test_a_team_run_in_training_plays_its_checkpoints_actor(tmp_path):
    """RunDir.read_actor of a team run that has no actor.pt yet builds its team actor from its config.toml."""
    arena = DuelConfig(max_cycles=64)
    run, out = RunSpec(method="ppo", opponent="stationary", seed=0, episodes=8), tmp_path / "run"
    with pytest.raises(Killed):
        train_ego(RunRecord(run, TINY, None, arena), out, quiet=True, on_iteration=kill_after(1))
    assert not (out / "actor.pt").exists()
    assert RunDir(out).read_actor().actor.obs_dim == team_input_dim(2)


@pytest.mark.parametrize("args, says", [
    (["--env", "teams", "--team-size", "0"], "team_size"),
    (["--team-size", "2"], "--team-size: only with --env teams"),
    (["--env", "teams", "--method", "rnd"], "does not train teams"),
    (["--env", "teams", "--opponent", "{wrong}"], "reads 60 numbers"),
    (["--env", "teams", "--opponent", "{unfinished}"], "has not finished"),
    (["--opponent", "{team}"], "reads 45 numbers"),
])
def test_bad_input_is_refused_in_one_line(args, says, tmp_path, capsys):
    files = {"wrong": opponent_file(tmp_path / "wrong.pt", obs_dim=60), "team": team_run(tmp_path / "team", 2),
             "unfinished": team_run(tmp_path / "unfinished", 2, finished=False)}
    given = dict(zip(args[::2], args[1::2]))
    options = {"--method": "ppo", "--opponent": "stationary", **given}
    argv = ["train-ego", "--quiet", "--out", str(tmp_path / "out"),
            *[part.format(**files) for option, value in options.items() for part in (option, value)]]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert says in error and error.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_a_team_runs_config_toml_is_a_config_for_the_team_duels_and_not_for_a_duel(tmp_path, capsys):
    """A run's config.toml reads back as --config (as a duel run's does): its team size with it, unless
    --team-size says another; a duel refuses it, naming the key."""
    config = team_run(tmp_path / "team", 3) / "config.toml"
    base = ["train-ego", "--quiet", "--method", "ppo", "--opponent", "stationary", "--episodes", "2",
            "--config", str(config)]
    assert main([*base, "--env", "teams", "--out", str(tmp_path / "three")]) == 0
    assert EgoConfig.from_toml(tmp_path / "three" / "config.toml", TeamTrainConfig).train.team_size == 3
    assert main([*base, "--env", "teams", "--team-size", "1", "--out", str(tmp_path / "one")]) == 0
    assert EgoConfig.from_toml(tmp_path / "one" / "config.toml", TeamTrainConfig).train.team_size == 1
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "duel")]) == 2
    assert "unknown key(s) team_size" in capsys.readouterr().err and not (tmp_path / "duel").exists()


def test_play_plays_a_team_run_in_the_team_duels_as_its_evaluation_does(tmp_path):
    """play with a team run on a side plays teams_v0 (the PettingZoo env, as its GIF needs): episode by episode
    the outcomes and lengths that the vector env gives the same policies from the same seeds."""
    run = str(team_run(tmp_path / "team", 2))
    seen = []
    result = play(run, "chase", arena=DuelConfig(), episodes=4, seed=3, gif=tmp_path / "teams.gif",
                  on_episode=lambda _, outcome, steps: seen.append((outcome, steps)))
    team_a, team_b = team_seat_policy(run, 3, 2, DuelConfig()), team_seat_policy("chase", 4, 2, DuelConfig())
    label = {1: "win", -1: "lose", 0: "draw"}
    expected = []
    for episode in range(4):
        played = play_team_episodes(team_a, team_b, 1, [3 + episode], 2, DuelConfig())
        expected.append((label[int(played.outcome[0])], int(played.length[0])))
    assert seen == expected and sum(result.tally.values()) == 4
    assert result.gif is not None and result.gif.stat().st_size > 0


def test_play_refuses_team_runs_of_two_sizes_in_one_line(tmp_path, capsys):
    two, three = team_run(tmp_path / "two", 2), team_run(tmp_path / "three", 3)
    assert main(["play", "--a", str(two), "--b", str(three), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "team runs of different team sizes (2, 3)" in err and len(err.splitlines()) == 1


def test_a_duels_consumer_refuses_a_team_runs_actor(tmp_path):
    """The duel consumers of league.policy (tournament, crossplay, a duel's opponent) read a duel's 28 numbers:
    a team run's actor, which reads 15 n + 15, is refused naming that, not played until its first step fails."""
    run = team_run(tmp_path / "team", 2)
    with pytest.raises(OpponentFileError, match=r"reads 45 numbers, not a duel's observation \(28\)"):
        load_opponent_policy(run, env_config=DuelConfig())
    team = team_opponent_factory(str(run), 2, DuelConfig(), load_file=load_opponent)
    assert team(0) is not None  # a team still plays it
