"""``duel2d-league compare``: two studies paired by seed, against numbers known by hand."""

from __future__ import annotations

import pytest

from study.cli import main
from test_study_report import EPISODES, PPO, write_run, write_study_toml


def test_compare_pairs_seeds_and_tests_the_differences(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for root, shift in ((a, 0.0), (b, 0.1)):
        write_study_toml(root, ["ppo"], list(range(10)))
        for seed in range(10):
            write_run(root, "ppo", seed, PPO[seed] + shift + (0.001 * seed if shift else 0.0))
    write_run(b, "ppo", 10, 0.85)  # a seed only B has: left unpaired
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    final = next(line for line in out.splitlines() if "final win rate" in line)
    cells = [c.strip() for c in final.strip("|").split("|")]
    assert cells[:3] == ["`ppo`", "final win rate", "10"]
    assert float(cells[5]) == pytest.approx(0.1045, abs=1e-3)    # 0.1 + 0.001 * mean(seed)
    assert float(cells[6]) == pytest.approx(2 / 1024, rel=1e-3)   # every difference positive: exact Wilcoxon
    assert "mean win rate over the run" in out


def test_compare_refuses_a_directory_that_is_no_study(tmp_path, capsys):
    assert main(["compare", str(tmp_path), str(tmp_path)]) == 2
    assert "not a study" in capsys.readouterr().err


def test_compare_up_to_an_episode_sets_a_long_study_against_a_short_one(tmp_path, capsys):
    # write_run's curves are 0 before their last 10 points: up to the short study's end (episode 500),
    # the long one's final points are still 0 and its J_hat -1 (j_hat = 5 win - 1).
    short, long = tmp_path / "short", tmp_path / "long"
    write_study_toml(short, ["ppo"], list(range(10)), episodes=EPISODES // 2)
    write_study_toml(long, ["ppo"], list(range(10)))
    for seed in range(10):
        write_run(short, "ppo", seed, 0.5 + 0.01 * seed, last_episode=EPISODES // 2)
        write_run(long, "ppo", seed, 0.88)
    assert main(["compare", str(short), str(long), "--episodes", str(EPISODES // 2)]) == 0
    rows = {line.split("|")[2].strip(): [c.strip() for c in line.strip("|").split("|")]
            for line in capsys.readouterr().out.splitlines() if line.startswith("| `ppo`")}
    assert float(rows["final win rate"][3]) == pytest.approx(0.545, abs=0.01)  # 0.5 + 0.01 * mean(seed)
    assert float(rows["final win rate"][4]) == 0.0
    assert float(rows["final J_hat"][4]) == pytest.approx(-1.0)
    assert float(rows["final draw rate"][4]) == pytest.approx(0.9)  # write_run: draws = 0.9 - win
    assert main(["compare", str(short), str(long)]) == 0
    rows = {line.split("|")[2].strip(): [c.strip() for c in line.strip("|").split("|")]
            for line in capsys.readouterr().out.splitlines() if line.startswith("| `ppo`")}
    assert float(rows["final win rate"][4]) == pytest.approx(0.88, abs=0.01)
    assert float(rows["final J_hat"][4]) == pytest.approx(3.4, abs=0.05)
