"""Nothing may claim a provenance it does not have (issue 28 §1): a league rerun with other budgets, a report
of runs whose directories misname them, one test of damage, opponents known by their weights, hand-made CSVs."""

import re
import shutil

import pytest
import torch
from studyfiles import tiny_actor, write_run

from agents.config import TrainConfig
from agents.methods import RunSpec, TrainError
from agents.networks import weights_digest
from agents.run.record import RunRecord
from agents.run.rundir import EVAL_COLUMNS, RunDir, resume_differences, save_actor
from agents.run.storage import DamagedFileError
from agents.runaxis import derive_seed
from duel2d.physics import DuelConfig
from league.config import CurriculumConfig, LeagueConfig
from league.curriculum import train_league
from league.policy import OpponentFileError, load_policy, save_policy
from study import crossplay as crossplay_module
from study.cli import main
from study.grid import SweepError, make_grid, merge_study, render_study
from study.studydir import check_one_opponent, damaged_runs, load_study, opponents

TINY_PPO = TrainConfig(num_envs=4, num_steps=32, minibatch=64, epochs=1, hidden_units=16, hidden_layers=2,
                       eval_every=1000, eval_episodes=2)


def tiny_league(s1=2, s2=2, s3=2, iterations=1):
    return LeagueConfig(CurriculumConfig(stage1_episodes=s1, stage2_episodes=s2, iterations=iterations,
                                         selfplay_episodes=s3), TINY_PPO)


def files_of(root):
    """Every file under ``root`` (but the lock, which each attempt takes) with its bytes and mtime."""
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != ".league.lock"}


@pytest.fixture(scope="module")
def finished_league(tmp_path_factory):
    out = tmp_path_factory.mktemp("league")
    train_league(tiny_league(), seed=1, out=out, duel_config=DuelConfig(), quiet=True)
    return out


@pytest.mark.parametrize("budgets, option", [((3, 2, 2), "--stage-episodes S1"), ((2, 3, 2), "--stage-episodes S2"),
                                             ((2, 2, 3), "--stage-episodes S3")])
def test_a_league_rerun_with_other_stage_budgets_is_refused_before_anything_is_written(finished_league, budgets,
                                                                                       option):
    before = files_of(finished_league)
    with pytest.raises(TrainError, match=re.escape(option)) as refused:
        train_league(tiny_league(*budgets), seed=1, out=finished_league, duel_config=DuelConfig(), quiet=True)
    assert "\n" not in str(refused.value)
    assert files_of(finished_league) == before
    # and the original command still finds its league intact: nothing trains, the same files come out
    train_league(tiny_league(), seed=1, out=finished_league, duel_config=DuelConfig(), quiet=True)
    assert {p: data for p, (data, _) in files_of(finished_league).items()} == \
        {p: data for p, (data, _) in before.items()}


def test_a_league_rerun_with_another_seed_names_the_users_seed_not_a_derived_one(finished_league):
    before = files_of(finished_league)
    with pytest.raises(TrainError, match=r"--seed \(seed: stored 1, requested 2\)") as refused:
        train_league(tiny_league(), seed=2, out=finished_league, duel_config=DuelConfig(), quiet=True)
    derived = [str(derive_seed(s, 0) % 2**31) for s in (1, 2)]
    assert not any(d in str(refused.value) for d in derived)
    assert files_of(finished_league) == before


def test_a_league_from_before_its_manifest_is_checked_by_its_stages(finished_league, tmp_path):
    copy = tmp_path / "old"
    shutil.copytree(finished_league, copy)
    (copy / "league.toml").unlink()
    before = files_of(copy)
    with pytest.raises(TrainError, match=r"--stage-episodes S1 \(curriculum.stage1_episodes: stage1 was trained 2 "):
        train_league(tiny_league(3, 2, 2), seed=1, out=copy, duel_config=DuelConfig(), quiet=True)
    with pytest.raises(TrainError, match=r"--seed \(seed: stage1 was trained with another seed than 2\)"):
        train_league(tiny_league(), seed=2, out=copy, duel_config=DuelConfig(), quiet=True)
    assert files_of(copy) == before


def test_more_iterations_are_no_other_settings(finished_league):
    class Reached(Exception):
        pass

    def stop(stage, trained):
        raise Reached(stage.name)

    with pytest.raises(Reached, match="stage1"):  # past the check, at the first stage (read back, not trained)
        train_league(tiny_league(iterations=2), seed=1, out=finished_league, duel_config=DuelConfig(), quiet=True,
                     on_stage=stop)


# --- hand-made CSVs -------------------------------------------------------------------

def hand_made_eval(root, rates):
    """A run directory holding only an eval.csv with two evaluation points, the second of these rates."""
    root.mkdir()
    rows = [",".join(EVAL_COLUMNS), "0,0,0.0,0.0,1.0,0.0,0.0", f"50,400,{','.join(rates)},0.0,0.0"]
    (root / "eval.csv").write_text("\n".join(rows) + "\n")
    return RunDir(root)


@pytest.mark.parametrize("rates", [("0.310100", "0.344950", "0.344950"), ("0.333334", "0.333334", "0.333333"),
                                   ("0.334", "0.333", "0.334")])
def test_rates_written_to_a_few_decimals_sum_to_one(tmp_path, rates):
    run = hand_made_eval(tmp_path / "run", rates)
    assert run.read_eval()["win_rate"][-1] == float(rates[0])
    assert run.status().kind == "done"


def test_rates_that_do_not_sum_to_one_are_refused_with_the_gap_in_digits(tmp_path):
    run = hand_made_eval(tmp_path / "run", ("0.5", "0.3", "0.197"))
    with pytest.raises(DamagedFileError,
                       match=r"line 3: win, loss and draw rates sum to 0\.997, not 1 \(off by 0\.003;"):
        run.read_eval()


# --- an opponent taken from a run directory ------------------------------------------

def test_an_opponent_taken_from_a_run_directory_plays_in_the_runs_own_arena(tmp_path):
    arena = DuelConfig(eta=0.5)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(RunRecord(RunSpec(method="ppo", episodes=50), TINY_PPO, None, arena).to_toml())
    save_actor(run / "actor.pt", tiny_actor(0), episodes=50)
    assert load_policy(run, env_config=arena).info["episodes"] == 50
    with pytest.raises(OpponentFileError, match="differs in eta"):
        load_policy(run, env_config=DuelConfig())


# --- a report trusts the runs' configs, not their directory names ---------------------

def study_of(root, groups=("ppo", "vbrs"), seeds=(0, 1), episodes=50):
    """A finished study of hand-made runs (tests/studyfiles.py), each with an eval.csv of its own (its wall times)."""
    for group in groups:
        for seed in seeds:
            eval_csv = write_run(root, group, seed, "stationary", "", None) / "eval.csv"
            rows = eval_csv.read_text().splitlines()
            wall = len(groups) * seed + groups.index(group)
            eval_csv.write_text("\n".join([rows[0] + ",wall_s"] + [f"{row},{wall}.{i}" for i, row in
                                                                   enumerate(rows[1:])]) + "\n")
    (root / "study.toml").write_text(f"methods = {list(groups)}\nseeds = {list(seeds)}\nepisodes = {episodes}\n"
                                     f'opponent = "stationary"\n')
    return root


def copy_run(root, source, target, edit=None):
    shutil.copytree(root / source, root / target)
    if edit is not None:
        config = root / target / "config.toml"
        config.write_text(edit(config.read_text()))


@pytest.mark.parametrize("source, target, edit, why", [
    ("vbrs/seed00", "ppo/seed07", None, r"trains 'vbrs', not ppo's ppo"),
    ("ppo/seed00", "ppo/seed05", None, r"trains seed 0, not 5"),
    ("ppo/seed01", "ppo/seed03", lambda text: text.replace("seed = 1", "seed = 3").replace("episodes = 50",
                                                                                          "episodes = 150"),
     r"trains 150 episodes, more than the study's 50"),
    ("ppo/seed01", "ppo-rerun/seed01", None, r"a copy of ppo/seed01 \(the same config.toml and eval.csv\)"),
])
def test_a_run_its_directory_misnames_is_damage_not_another_seed(tmp_path, capsys, source, target, edit, why):
    root = study_of(tmp_path / "study")
    copy_run(root, source, target, edit)
    study = load_study(root)
    assert {g: sorted(study.finished(g)) for g in ("ppo", "vbrs")} == {"ppo": [0, 1], "vbrs": [0, 1]}
    [(name, note)] = damaged_runs(study)
    assert name == target and re.search(why, note), note
    assert main(["report", str(root)]) == 2
    assert re.search(rf"1 damaged run, nothing written: {re.escape(target)}: .*{why}", capsys.readouterr().err)


@pytest.mark.parametrize("shared", ["", "[hyperparameters]\nteam_size = 2\n"], ids=["duel", "teams"])
def test_a_run_of_another_groups_table_is_damage(tmp_path, shared):
    """Also in a study of team runs, whose hyperparameters hold a team's keys."""
    root = study_of(tmp_path / "study", groups=("vbrs", "vbrs-beta0.05"), seeds=(0,))
    hyper = shared + '[hyperparameters.vbrs]\nbeta_max = 0.01\n'
    (root / "study.toml").write_text((root / "study.toml").read_text() + hyper)
    for group, beta in (("vbrs", 0.01), ("vbrs-beta0.05", 0.002)):   # the second was run with the wrong beta_max
        config = root / group / "seed00" / "config.toml"
        config.write_text(config.read_text().replace('"vbrs-beta0.05"', '"vbrs"') + f"[vbrs]\nbeta_max = {beta}\n")
    study = load_study(root)
    assert sorted(study.finished("vbrs")) == [0]
    assert damaged_runs(study) == [("vbrs-beta0.05/seed00", "its config.toml [vbrs] is not vbrs-beta0.05's: "
                                                            "beta_max 0.002, not 0.05")]


def test_a_run_shorter_than_the_study_is_unfinished(tmp_path):
    root = study_of(tmp_path / "study", episodes=100)   # the runs trained 50: a longer sweep has yet to extend them
    study = load_study(root)
    assert study.finished("ppo") == {} and study.runs["ppo"][0].target == 100


# --- opponents are known by their weights ------------------------------------------------

def test_a_run_resumes_against_its_opponent_file_under_another_spelling_but_not_other_weights():
    stored = {"run": {"opponent": "r1", "opponent_sha256": "a" * 64, "episodes": 50}}
    for spelling in ("./r1", "r1/", "/elsewhere/r1"):
        assert resume_differences(stored, {"run": {**stored["run"], "opponent": spelling}}) == ([], False)
    differences, _ = resume_differences(stored, {"run": {**stored["run"], "opponent": "./r1",
                                                         "opponent_sha256": "b" * 64}})
    assert any(d.startswith("run.opponent_sha256") for d in differences)
    scripted = {"run": {"opponent": "chase", "opponent_sha256": "", "episodes": 50}}
    assert resume_differences(scripted, {"run": {**scripted["run"], "opponent": "random"}})[0]


def opponent_file(path, seed):
    save_policy(path, tiny_actor(seed), DuelConfig(), kind="opponent", stage=3, iteration=1, episodes=1)
    return path


def test_a_sweep_merges_its_study_with_the_same_opponent_spelled_another_way(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    opponent_file(tmp_path / "r1.pt", 0)
    out = tmp_path / "study"
    out.mkdir()

    def grid(opponent):
        return make_grid("quick", opponent=opponent, methods=["ppo"], seeds=[0], episodes=50)

    (out / "study.toml").write_text(render_study(merge_study(out, grid("r1.pt"))))
    for spelling in ("./r1.pt", str(tmp_path / "r1.pt")):
        assert merge_study(out, grid(spelling))["opponent"] == spelling   # where it is found from now
    opponent_file(tmp_path / "r1.pt", 1)
    with pytest.raises(SweepError, match=r"opponent_sha256 .*the opponent file holds other weights"):
        merge_study(out, grid("./r1.pt"))


@pytest.fixture
def moved_study(tmp_path, monkeypatch):
    """A study whose runs trained against ``r1.pt`` (a relative path) and a directory where ``r1.pt`` is another
    network, the working directory."""
    trained = opponent_file(tmp_path / "where-it-ran" / "r1.pt", 0)
    sha = weights_digest(tiny_actor(0))
    root = tmp_path / "study"
    for seed in (0, 1):
        write_run(root, "ppo", seed, "r1.pt", sha, tiny_actor(10 + seed))
    (root / "study.toml").write_text(f'methods = ["ppo"]\nseeds = [0, 1]\nepisodes = 50\nopponent = "r1.pt"\n'
                                     f'opponent_sha256 = "{sha}"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    opponent_file(elsewhere / "r1.pt", 1)
    monkeypatch.chdir(elsewhere)
    return {"root": root, "trained": trained}


@pytest.mark.parametrize("command", [["report"], ["gifs", "--episodes", "1"],
                                     ["crossplay", "--no-scripted", "--field", "r1.pt", "--episodes", "1"]])
def test_a_command_that_finds_another_network_at_the_recorded_path_refuses_in_one_line(moved_study, capsys, command):
    assert main([command[0], str(moved_study["root"]), *command[1:]]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "its opponent r1.pt holds other weights here" in err
    assert not (moved_study["root"] / "gifs").exists() and not (moved_study["root"] / "crossplay").exists()


def test_the_recorded_opponent_found_where_it_ran_is_accepted(moved_study, monkeypatch):
    monkeypatch.chdir(moved_study["trained"].parent)
    check_one_opponent(load_study(moved_study["root"]))


def test_runs_that_spelled_one_opponent_file_two_ways_have_one_opponent(moved_study):
    config = moved_study["root"] / "ppo" / "seed01" / "config.toml"
    config.write_text(config.read_text().replace('"r1.pt"', '"./r1.pt"'))
    study = load_study(moved_study["root"])
    assert list(opponents(study).values()) == [["ppo/seed00", "ppo/seed01"]]


# --- crossplay counts its games and plays on one thread -----------------------------------

def test_crossplay_says_how_many_games_it_will_play_before_playing_them_on_one_thread(tmp_path, monkeypatch):
    root = tmp_path / "study"
    for seed in (0, 1):
        write_run(root, "ppo", seed, "stationary", "", tiny_actor(seed))
    told: list[str] = []
    real = crossplay_module.play_episodes

    def play(*args, **kwargs):
        told.append(f"playing on {torch.get_num_threads()} thread(s)")
        return real(*args, **kwargs)

    monkeypatch.setattr(crossplay_module, "play_episodes", play)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        crossplay_module.crossplay(root, [], episodes=3, seed=0, message=told.append)
    finally:
        torch.set_num_threads(threads)
    # 2 runs x the 5 scripted field members but stationary, the one they trained against: 8 pairings of 3 games
    assert told[0] == "crossplay: 24 games to play: 8 pairings of 2 runs and 5 field members, 3 games each"
    assert told[1:] == ["playing on 1 thread(s)"] * 4
