"""``duel2d-league compare``: two studies paired by seed, against numbers known by hand."""

from __future__ import annotations

import pytest

from study.cli import main
from test_study_report import PPO, write_run, write_study_toml


def test_compare_pairs_seeds_and_tests_the_differences(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for root, shift in ((a, 0.0), (b, 0.1)):
        write_study_toml(root, ["ppo"], list(range(10)))
        for seed in range(10):
            write_run(root, "ppo", seed, PPO[seed] + shift + (0.001 * seed if shift else 0.0))
    write_run(b, "ppo", 10, 0.9)  # a seed only B has: left unpaired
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
