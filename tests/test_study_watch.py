"""``duel2d-league gifs``: each method's seed-0 final actor against the study's opponent, linked by the report.

A synthetic study of tiny untrained actors (as in tests/test_study_crossplay.py): ``ppo`` and
``vbrs`` seeds 0 and 1 with their ``actor.pt``, ``rnd`` seed 0 without one, every run trained
against the opponent file ``opp.pt``.
"""

from __future__ import annotations

import contextlib
import io

import pytest
from PIL import Image
from studyfiles import tiny_actor, write_run

from agents.networks import weights_digest
from duel2d.physics import DuelConfig
from league.play import play
from league.policy import save_policy
from study.cli import main
from study.report import write_report


@pytest.fixture()
def study(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # the runs record their opponent by a path relative to where they ran
    opponent = tiny_actor(100)
    save_policy(tmp_path / "opp.pt", opponent, DuelConfig(), kind="opponent", stage=3, iteration=1, episodes=1)
    root = tmp_path / "study"
    for group in ("ppo", "vbrs"):
        for seed in (0, 1):
            write_run(root, group, seed, "opp.pt", weights_digest(opponent), tiny_actor(10 * seed + len(group)))
    write_run(root, "rnd", 0, "opp.pt", weights_digest(opponent), None)
    return root


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_each_method_with_a_final_actor_gets_a_gif_of_its_seed_0_run_against_the_opponent(study):
    code, out, err = run_cli("gifs", str(study), "--episodes", "2")
    assert code == 0, err
    assert sorted(p.name for p in (study / "gifs").iterdir()) == ["ppo.gif", "vbrs.gif"]   # rnd has no actor
    for group in ("ppo", "vbrs"):
        expected = play(str(study / group / "seed00"), "opp.pt", arena=DuelConfig(), episodes=2, seed=0)
        tally = f"{expected.tally['win']} won, {expected.tally['lose']} lost, {expected.tally['draw']} drawn"
        assert f"gifs: {group}: {tally} -> {study / 'gifs' / f'{group}.gif'}" in out
        with Image.open(study / "gifs" / f"{group}.gif") as gif:
            assert gif.n_frames > 2   # every step of two episodes


def test_the_report_links_the_gifs_that_exist(study):
    assert "## Watch them" not in write_report(study)["text"]
    assert run_cli("gifs", str(study), "--episodes", "1")[0] == 0
    text = write_report(study)["text"]
    assert "## Watch them" in text
    links = [line for line in text.splitlines() if line.startswith("- `") and ".gif" in line]
    assert links == ["- `ppo`: [gifs/ppo.gif](gifs/ppo.gif)", "- `vbrs`: [gifs/vbrs.gif](gifs/vbrs.gif)"]


def test_another_seed_plays_that_seeds_runs(study):
    gifs = {}
    for seed in (0, 1):
        assert run_cli("gifs", str(study), "--seed", str(seed), "--episodes", "1")[0] == 0
        gifs[seed] = (study / "gifs" / "ppo.gif").read_bytes()
    assert gifs[0] != gifs[1]   # another actor, other moves
    assert run_cli("gifs", str(study), "--episodes", "1")[0] == 0
    assert (study / "gifs" / "ppo.gif").read_bytes() == gifs[0]   # fixed env seeds: the same GIF again


def test_a_seed_without_a_finished_run_is_refused_in_one_line(study):
    code, _, err = run_cli("gifs", str(study), "--seed", "5")
    assert code == 2 and err.count("\n") == 1
    assert "no finished run of seed 5 with its final actor (actor.pt)" in err
    assert not (study / "gifs").exists()


def test_zero_episodes_is_a_usage_error(study):
    with pytest.raises(SystemExit) as exit_info, contextlib.redirect_stderr(io.StringIO()):
        main(["gifs", str(study), "--episodes", "0"])
    assert exit_info.value.code == 2
    assert not (study / "gifs").exists()


def test_a_missing_opponent_file_is_named(study, tmp_path):
    (tmp_path / "opp.pt").unlink()
    code, _, err = run_cli("gifs", str(study))
    assert code == 2 and "its opponent opp.pt is not found from here; run from where the sweep ran" in err
