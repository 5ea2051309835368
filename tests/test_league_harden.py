"""Hardening rounds after stage 3 (league/harden.py, docs/model.md §3 "Beyond the paper: hardening rounds").

Budgets are tiny (2 exploiters x 10 episodes, B 10 episodes, 16-unit networks, 200-step episodes)
so that the rounds' bookkeeping is what is tested, not what they learn.
"""

import csv
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from agents.methods import EgoConfig
from agents.networks import Actor, ActorPolicy, weights_digest
from agents.policystate import load_policy_state, policy_state
from duel2d import DuelConfig
from league.config import CurriculumConfig, LeagueConfig
from league.curriculum import train_league
from league.harden import HardeningConfig, exploiter_weights
from league.harden_train import train_hardening
from league.partners import ActorGroup, LeagueMix, Pool, apportion
from league.policy import load_policy, read_policy_file, save_policy
from study.cli import main
from study.grid import PRESETS
from tomlconfig import ConfigError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DC = DuelConfig(max_cycles=200)  # short episodes: a round takes seconds
TINY = TrainConfig(num_envs=8, num_steps=32, minibatch=64, epochs=1, hidden_units=16, hidden_layers=2,
                   eval_every=10, eval_episodes=8)
# A negative threshold never stops: tiny exploiters may never win, and the rounds must still run.
HARD = HardeningConfig(rounds=2, exploiters=2, exploiter_episodes=10, b_episodes=10, eval_episodes=8,
                       stop_exploiter_win_rate=-1.0)


def league(**hardening) -> LeagueConfig:
    return LeagueConfig(CurriculumConfig(), TINY, HARD.replace(**hardening), TINY)


def start_file(path, seed=0, config=DC, hidden_units=16, hidden_layers=2):
    torch.manual_seed(seed)
    return save_policy(path, Actor(28, 2, hidden_units, hidden_layers), config, kind="opponent", stage=3, iteration=15,
                       episodes=100)


def read_rows(path):
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def weights(path):
    return read_policy_file(path)["state_dict"]


def same_weights(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def hardened(tmp_path_factory):
    root = tmp_path_factory.mktemp("hardened")
    start = start_file(root / "start.pt")
    out = root / "out"
    assert train_hardening(league(), 0, out, start, quiet=True, duel_config=DC) == out / "opponent.pt"
    return out


def test_rounds_write_their_runs_files_and_figure(hardened):
    out = hardened
    for k in (1, 2):
        assert sorted(p.name for p in (out / f"harden_{k:02d}" / "exploiters").iterdir()) == ["seed00", "seed01"]
        assert (out / f"harden_{k:02d}" / "b" / "checkpoint.pt").is_file()
    # measure_final: a third set of exploiters measures B_02, and no third B is trained.
    assert (out / "harden_03" / "exploiters" / "seed01" / "eval.csv").is_file()
    assert not (out / "harden_03" / "b").exists() and not (out / "b_03.pt").exists()
    rows = read_rows(out / "rounds.csv")
    assert [(r["round"], r["b"]) for r in rows] == [("0", "b_00"), ("1", "b_01"), ("2", "b_02"), ("3", "")]
    assert rows[0]["exploiter_win_rate"] == "" and [r["exploiters"] for r in rows[1:]] == ["2", "2", "2"]
    for r in rows[1:]:
        rates = [float(r[f"exploiter_{k}_rate"]) for k in ("win", "loss", "draw")]
        assert sum(rates) == pytest.approx(1.0)
        assert float(r["exploiter_win_min"]) <= rates[0] <= float(r["exploiter_win_max"])
    for r in rows[:3]:
        for partner in ("start", "stationary", "bouncing"):
            rates = [float(r[f"vs_{partner}_{k}_rate"]) for k in ("win", "loss", "draw")]
            assert sum(rates) == pytest.approx(1.0) and all(x * 8 == int(x * 8) for x in rates)  # 8 episodes
    assert [int(r["b_episodes"]) for r in rows[:3]] == [100, 110, 120]
    assert (out / "rounds.png").stat().st_size > 1000
    final = read_policy_file(out / "opponent.pt")
    assert (final["kind"], final["stage"], final["iteration"], final["episodes"]) == ("opponent", 4, 2, 120)
    assert same_weights(final["state_dict"], weights(out / "b_02.pt"))
    assert same_weights(weights(out / "b_00.pt"), weights(out.parent / "start.pt"))
    assert not same_weights(weights(out / "b_01.pt"), weights(out / "b_00.pt"))  # B trained on


class Killed(Exception):
    pass


def kill_at(opponent: str, iteration: int):
    """An on_iteration hook that stops the sub-run whose RunSpec.opponent is ``opponent`` at ``iteration``."""
    def hook(cohort):
        if cohort.runs[0].opponent == opponent and cohort.counters[0].iteration >= iteration:
            raise Killed
    return hook


def test_kills_mid_round_resume_to_the_same_files(hardened, tmp_path):
    start, out = hardened.parent / "start.pt", tmp_path / "killed"
    with pytest.raises(Killed):  # in round 1's exploiter cohort
        train_hardening(league(), 0, out, start, quiet=True, duel_config=DC, on_iteration=kill_at("B_00", 2))
    assert not (out / "rounds.csv").exists() and not (out / "b_01.pt").exists()
    with pytest.raises(Killed):  # in round 2's B, after round 1 finished
        train_hardening(league(), 0, out, start, quiet=True, duel_config=DC,
                        on_iteration=kill_at("hardening mixture, round 2", 2))
    assert (out / "b_01.pt").exists() and not (out / "b_02.pt").exists()
    train_hardening(league(), 0, out, start, quiet=True, duel_config=DC)
    for name in ("rounds.csv", "opponent.pt", "b_00.pt", "b_01.pt", "b_02.pt"):
        assert (out / name).read_bytes() == (hardened / name).read_bytes(), name
    for run in ("harden_01/exploiters/seed00", "harden_02/b", "harden_03/exploiters/seed01"):
        assert ([r[:-1] for r in csv.reader((out / run / "eval.csv").open())]  # all but wall_s
                == [r[:-1] for r in csv.reader((hardened / run / "eval.csv").open())])
    # Fewer rounds on a rerun: the finished ones are kept, and B_01 becomes the opponent.
    train_hardening(league(rounds=1), 0, out, start, quiet=True, duel_config=DC)
    assert same_weights(weights(out / "opponent.pt"), weights(out / "b_01.pt"))
    assert [r["b"] for r in read_rows(out / "rounds.csv")] == ["b_00", "b_01", ""]


def test_a_rerun_with_other_settings_or_another_start_is_refused(hardened, tmp_path):
    before = (hardened / "hardening.toml").read_bytes()
    start = hardened.parent / "start.pt"
    with pytest.raises(ValueError, match="b_episodes"):
        train_hardening(league(b_episodes=20), 0, hardened, start, quiet=True, duel_config=DC)
    with pytest.raises(ValueError, match="start_weights_sha256"):
        train_hardening(league(), 0, hardened, start_file(tmp_path / "other.pt", seed=1), quiet=True,
                        duel_config=DC)
    assert (hardened / "hardening.toml").read_bytes() == before


def test_the_stop_rule_stops_when_the_exploiters_do_not_win_enough(hardened, tmp_path):
    out = tmp_path / "stopped"
    train_hardening(league(stop_exploiter_win_rate=1.0), 0, out, hardened.parent / "start.pt", quiet=True,
                    duel_config=DC)
    assert [(r["round"], r["b"]) for r in read_rows(out / "rounds.csv")] == [("0", "b_00"), ("1", "")]
    assert not (out / "harden_01" / "b").exists() and not (out / "harden_02").exists()
    assert same_weights(weights(out / "opponent.pt"), weights(out / "b_00.pt"))
    # The exploiters are round 1's of the run that went on: the same seeds against the same B_00.
    assert ((out / "harden_01/exploiters/seed00/train.csv").read_text().splitlines()[1].split(",")[:-1]
            == (hardened / "harden_01/exploiters/seed00/train.csv").read_text().splitlines()[1].split(",")[:-1])



def test_given_exploiters_stand_in_for_round_1s_and_give_the_same_b(hardened, tmp_path):
    """Round 1's own exploiters, given as finished runs, are exactly what the round would have trained:
    the same B_01 bit for bit, and no exploiter is trained again."""
    start, out = hardened.parent / "start.pt", tmp_path / "given"
    runs = [hardened / "harden_01" / "exploiters" / f"seed{e:02d}" for e in (0, 1)]
    train_hardening(league(rounds=1, measure_final=False), 0, out, start, quiet=True, duel_config=DC,
                    exploiters_from=runs)
    assert not (out / "harden_01" / "exploiters").exists()
    assert (out / "b_01.pt").read_bytes() == (hardened / "b_01.pt").read_bytes()
    assert read_rows(out / "rounds.csv")[1] == read_rows(hardened / "rounds.csv")[1]
    manifest = tomllib.loads((out / "hardening.toml").read_text())
    assert manifest["exploiters_from"] == [str(r) for r in runs]
    assert manifest["exploiters_from_sha256"] == [weights_digest(load_policy(r, env_config=DC).actor) for r in runs]
    # Other given exploiters are other settings: a resume with them is refused.
    with pytest.raises(ValueError, match="exploiters_from_sha256"):
        train_hardening(league(rounds=1, measure_final=False), 0, out, start, quiet=True, duel_config=DC,
                        exploiters_from=runs[:1])


def test_given_exploiters_of_another_opponent_or_unfinished_are_refused(hardened, tmp_path, capsys):
    start = hardened.parent / "start.pt"
    of_b1 = hardened / "harden_02" / "exploiters" / "seed00"  # trained against B_01, not the start
    unfinished = tmp_path / "unfinished"
    shutil.copytree(hardened / "harden_01" / "exploiters" / "seed00", unfinished)
    (unfinished / "actor.pt").unlink()
    for run, message in ((of_b1, "not an exploiter of the start"), (unfinished, "unfinished"),
                         (tmp_path, "not a train-ego run directory")):
        with pytest.raises(ValueError, match=message):
            train_hardening(league(rounds=1), 0, tmp_path / "out", start, quiet=True, duel_config=DC,
                            exploiters_from=[run])
    assert not (tmp_path / "out").exists()
    assert main(["train-opponent", "--exploiters", str(of_b1), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "--exploiters needs --start-from" in capsys.readouterr().err

def test_apportion_gives_exact_shares_and_breaks_ties_by_seed():
    rng = np.random.default_rng(0)
    assert list(apportion([0.75, 0.125, 0.125], 16, rng)) == [12, 2, 2]
    assert list(apportion([0.75, 0.125, 0.125], 50, rng)) == [38, 6, 6]  # 37.5 has the largest remainder
    assert list(apportion([1.0, 0.0], 5, rng)) == [5, 0] and list(apportion([1, 1], 0, rng)) == [0, 0]
    ties = {tuple(apportion(np.ones(8), 12, np.random.default_rng(s))) for s in range(20)}
    assert all(sorted(t) == [1] * 4 + [2] * 4 for t in ties) and len(ties) > 1


def test_pfsp_weights_follow_the_exploiters_win_rates():
    np.testing.assert_allclose(exploiter_weights([0.9, 0.3, 0.0], "pfsp", 2.0), [0.81, 0.09, 0.0])
    np.testing.assert_array_equal(exploiter_weights([0.9, 0.3, 0.0], "uniform", 2.0), [1, 1, 1])
    np.testing.assert_array_equal(exploiter_weights([0.0, 0.0], "pfsp", 2.0), [1, 1])  # nothing to prefer


def arenas_by_source(mix, actors):
    """Arenas per source: the index of the actor a member plays, or the scripted partner's class name."""
    counts = {}
    for m, member in enumerate(mix.members):
        if isinstance(member, ActorGroup):
            for j, rows in enumerate(member.rows):
                played = member.net.export(j)
                key = next(i for i, a in enumerate(actors)
                           if all(torch.equal(p, q) for p, q in zip(played.parameters(), a.parameters())))
                counts[key] = counts.get(key, 0) + len(rows)
        else:
            key = type(member).__name__
            counts[key] = counts.get(key, 0) + int(np.sum(mix.assignment == m))
    return counts


def test_an_actor_group_plays_each_row_as_its_actor_alone():
    torch.manual_seed(0)
    actors = [Actor(28, 2, 8, 1), Actor(28, 2, 8, 1)]
    group = ActorGroup(actors, [5, 6], np.array([0, 1, 0]))
    alone = [ActorPolicy(actors[0], seed=5), ActorPolicy(actors[1], seed=6)]
    for _ in range(3):
        obs = np.random.default_rng(0).normal(size=(3, 28)).astype(np.float32)
        actions = group(obs)
        np.testing.assert_allclose(actions[[0, 2]], alone[0](obs[[0, 2]]), atol=1e-6)
        np.testing.assert_allclose(actions[[1]], alone[1](obs[[1]]), atol=1e-6)
    resumed = ActorGroup(actors, [7, 8], np.array([0, 1, 0]))  # built anew on a resume, then set from its state
    load_policy_state(resumed, policy_state(group))
    np.testing.assert_array_equal(resumed(obs), group(obs))


def test_the_mixture_gives_each_pool_its_share_and_each_exploiter_its_weight():
    torch.manual_seed(0)
    exploiters, past = [Actor(28, 2, 8, 1) for _ in range(3)], [Actor(28, 2, 8, 1) for _ in range(2)]
    pools = [Pool(0.75, exploiters, exploiter_weights([0.9, 0.3, 0.0], "pfsp", 1.0)),
             Pool(0.125, past, np.ones(2)), Pool(0.125, ["stationary", "bouncing"], np.ones(2))]
    mix = LeagueMix(pools, seed=0, duel_config=DC)
    actions = mix(np.zeros((16, 28), dtype=np.float32))
    assert actions.shape == (16, 2)
    counts = arenas_by_source(mix.mix, exploiters + past)
    # 12 exploiter arenas: 9 and 3 by the weights 0.9 and 0.3, none for the exploiter that never won.
    assert (counts.get(0), counts.get(1), counts.get(2)) == (9, 3, None)
    assert (counts[3], counts[4], counts["Still"], counts["Bouncing"]) == (1, 1, 1, 1)
    with pytest.raises(ValueError, match="16 arenas"):
        mix(np.zeros((50, 28), dtype=np.float32))
    # An evaluation's 50 arenas: 38, 6 and 6; uniform weights share the exploiters' 38 evenly.
    uniform = LeagueMix([Pool(0.75, exploiters, np.ones(3)), *pools[1:]], seed=1, duel_config=DC)
    uniform.reset(np.ones(50, dtype=bool))
    counts = arenas_by_source(uniform.mix, exploiters + past)
    assert sorted(counts[i] for i in range(3)) == [12, 13, 13]
    assert (counts[3] + counts[4], counts["Still"] + counts["Bouncing"]) == (6, 6)
    resumed = LeagueMix([Pool(0.75, exploiters, np.ones(3)), *pools[1:]], seed=1, duel_config=DC)
    resumed.reset(np.ones(50, dtype=bool))   # a resumed run's partner, laid out for its arenas, then set
    uniform(np.zeros((50, 28), dtype=np.float32))
    load_policy_state(resumed, policy_state(uniform))
    obs = np.random.default_rng(2).normal(size=(50, 28)).astype(np.float32)
    np.testing.assert_array_equal(resumed(obs), uniform(obs))


def test_rounds_zero_leaves_the_curriculum_as_it_was_and_rounds_follow_stage_3(tmp_path):
    tiny = LeagueConfig(CurriculumConfig(stage1_episodes=2, stage2_episodes=2, iterations=2, selfplay_episodes=2),
                        TINY)
    assert tiny.hardening.rounds == 0 and LeagueConfig.from_toml(None).hardening.rounds == 0
    plain = train_league(tiny, seed=0, out=tmp_path / "plain", quiet=True, duel_config=DC)
    assert plain == tmp_path / "plain" / "opponent.pt" and not (tmp_path / "plain" / "hardening").exists()
    with_rounds = LeagueConfig(tiny.curriculum, TINY, HARD.replace(rounds=1, measure_final=False,
                                                                    weighting="pfsp"), TINY)
    hardened = train_league(with_rounds, seed=0, out=tmp_path / "hard", quiet=True, duel_config=DC)
    assert hardened == tmp_path / "hard" / "hardening" / "opponent.pt"
    for name in ("opponent.pt", "snapshot_01.pt", "snapshot_02.pt"):  # stage 3's files are untouched
        assert (tmp_path / "plain" / name).read_bytes() == (tmp_path / "hard" / name).read_bytes(), name
    assert ([r[:-1] for r in csv.reader((tmp_path / "plain" / "stages.csv").open())]
            == [r[:-1] for r in csv.reader((tmp_path / "hard" / "stages.csv").open())])
    assert same_weights(weights(tmp_path / "hard" / "hardening" / "b_00.pt"), weights(plain))
    assert [r["b"] for r in read_rows(tmp_path / "hard" / "hardening" / "rounds.csv")] == ["b_00", "b_01"]


def test_train_opponent_from_a_file_gives_the_same_opponent_twice(tmp_path, capsys):
    start = start_file(tmp_path / "start.pt", config=DuelConfig())
    config = tmp_path / "league.toml"
    config.write_text("[ppo]\nnum_envs = 8\nnum_steps = 32\nminibatch = 64\nepochs = 1\nhidden_units = 16\n"
                      "hidden_layers = 2\neval_every = 5\neval_episodes = 4\n"
                      "[hardening]\nrounds = 1\nexploiters = 1\nexploiter_episodes = 5\nb_episodes = 5\n"
                      "eval_episodes = 4\nmeasure_final = false\nstop_exploiter_win_rate = -1.0\n"
                      "[hardening.exploiter]\nnum_envs = 8\nnum_steps = 32\nminibatch = 64\nepochs = 1\n"
                      "hidden_units = 16\nhidden_layers = 2\neval_every = 5\neval_episodes = 4\n")
    for out in ("a", "b"):
        assert main(["train-opponent", "--config", str(config), "--seed", "3", "--start-from", str(start),
                     "--out", str(tmp_path / out), "--quiet"]) == 0
        assert f"opponent: {tmp_path / out / 'opponent.pt'}" in capsys.readouterr().out
    assert (tmp_path / "a" / "opponent.pt").read_bytes() == (tmp_path / "b" / "opponent.pt").read_bytes()
    assert (tmp_path / "a" / "rounds.csv").read_bytes() == (tmp_path / "b" / "rounds.csv").read_bytes()


@pytest.mark.parametrize("table, key", [
    ("[hardening]\nexploiter_share = 0.9\n", "exploiter_share"),
    ("[hardening]\nweighting = \"best\"\n", "weighting"),
    ("[hardening]\nrounds = -1\n", "rounds"),
    ("[hardening]\npfsp_exponent = 0\n", "pfsp_exponent"),
    ("[hardening]\nexploiter_episodes = 0\n", "exploiter_episodes"),
    ("[hardening]\nexploiter = 3\n", "exploiter"),
    ("[hardening]\nbogus = 1\n", "bogus"),
    ("[hardening.exploiter]\nminibatch = 0\n", "minibatch"),
])
def test_bad_hardening_values_are_refused_by_name(tmp_path, capsys, table, key):
    config = tmp_path / "league.toml"
    config.write_text(table)
    with pytest.raises(ConfigError, match=key):
        LeagueConfig.from_toml(config)
    assert main(["train-opponent", "--config", str(config), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_bad_starts_are_refused_in_one_line(tmp_path, capsys):
    def refused(*extra, start=None):
        argv = ["train-opponent", "--out", str(tmp_path / "out"), "--quiet", *extra]
        if start is not None:
            argv += ["--start-from", str(start)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1
        return err

    small = start_file(tmp_path / "small.pt", config=DuelConfig())
    assert "rounds" in refused(start=small)                                  # rounds = 0 by default
    assert "hidden_units (16 in the file, 128 in [ppo])" in refused("--rounds", "1", start=small)
    assert "not found" in refused("--rounds", "1", start=tmp_path / "missing.pt")
    assert "d_max" in refused("--rounds", "1", start=start_file(tmp_path / "other_env.pt",
                                                                 config=DuelConfig(d_max=5.0)))
    fits = start_file(tmp_path / "fits.pt", config=DuelConfig(), hidden_units=128, hidden_layers=5)  # [ppo]'s
    (tmp_path / "league").mkdir()
    (tmp_path / "league" / "stages.csv").write_text("")
    assert "curriculum directory" in refused("--rounds", "1", "--out", str(tmp_path / "league"), start=fits)
    (tmp_path / "hard").mkdir()
    shutil.copy(fits, tmp_path / "hard" / "opponent.pt")
    assert "overwritten" in refused("--rounds", "1", "--out", str(tmp_path / "hard"),
                                    start=tmp_path / "hard" / "opponent.pt")
    assert not (tmp_path / "out").exists()


def test_exploiters_take_the_paper_presets_hyperparameters():
    exploiter = LeagueConfig.from_toml(CONFIGS / "league.toml").exploiter
    assert exploiter == EgoConfig.from_toml(CONFIGS / "ego.toml").train.replace(precision=PRESETS["paper"].precision)
    assert LeagueConfig.from_toml(None).exploiter == exploiter  # the built-in default is the same


def test_the_tournament_takes_hardened_bs_and_further_files_once_each(tmp_path, capsys):
    league_dir, other = tmp_path / "league", tmp_path / "other"
    for path, seed in ((league_dir / "snapshot_01.pt", 0),
                       (league_dir / "hardening" / "b_00.pt", 0),  # hardening started from snapshot 1: plays once
                       (league_dir / "hardening" / "b_01.pt", 1),
                       (other / "snapshot_01.pt", 2)):             # another league's snapshot of the same name
        start_file(path, seed=seed, config=DuelConfig())
    assert main(["tournament", str(league_dir), "--also", str(other / "snapshot_01.pt"), "--episodes", "1",
                 "--quiet"]) == 0
    assert "the same network as snapshot_01" in capsys.readouterr().err
    names = {r["player"] for r in read_rows(league_dir / "tournament" / "ratings.csv")}
    assert names == {"snapshot_01", "b_01", "other/snapshot_01", "stationary", "bouncing"}
    assert main(["tournament", str(league_dir), "--also", str(tmp_path / "missing.pt"), "--quiet"]) == 2
    assert "not found" in capsys.readouterr().err
