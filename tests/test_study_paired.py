"""``duel2d-league paired``: one seed-paired test over seeds spread across studies, against numbers known
by hand (test_study_report's runs: a final win rate chosen per run)."""

from __future__ import annotations

import pytest
from test_study_report import EPISODES, EVERY, PPO, T_975_9DF, VBRS, write_run, write_study_toml

from study.cli import main

ZEN5 = ('cpu = "AMD EPYC"\ncpu_family = "26"\ncpu_model = "2"\ncpu_flags = ["avx512_bf16", "avx512f", "avx2"]\n'
        'bf16_path = "native"\n')
SPR = ('cpu = "Intel(R) Xeon(R) Platinum 8480+"\ncpu_family = "6"\ncpu_model = "143"\n'
       'cpu_flags = ["amx_tile", "avx512_bf16", "avx512f", "avx2"]\nbf16_path = "native"\n')


def two_studies(tmp_path, split: int = 5):
    """Seeds 0..split-1 of ppo and vbrs in study a, the rest of 0-9 in study b."""
    a, b = tmp_path / "a", tmp_path / "b"
    write_study_toml(a, ["ppo", "vbrs"], list(range(split)))
    write_study_toml(b, ["ppo", "vbrs"], list(range(split, 10)))
    for seed in range(10):
        root = a if seed < split else b
        write_run(root, "ppo", seed, PPO[seed])
        write_run(root, "vbrs", seed, VBRS[seed])
    return a, b


def provenance(run, cpu: str) -> None:
    (run / "provenance.toml").write_text("[[segment]]\nfrom_iteration = 0\nfrom_episode = 0\n" + cpu)


def result_row(out: str) -> list[str]:
    line = out.split("| --- |", 1)[1].splitlines()[1]
    return [c.strip() for c in line.strip("|").split("|")]


def test_seeds_of_two_studies_pool_into_one_test(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 0
    out = capsys.readouterr().out
    assert f"Studies: `{a}` (seeds 0-4); `{b}` (seeds 5-9)." in out
    pairs, mean_ppo, mean_vbrs, diff, p, _, interval = result_row(out)
    assert pairs == "10"
    assert float(mean_ppo) == pytest.approx(sum(PPO) / 10, abs=6e-4)
    assert float(diff) == pytest.approx(0.10 + 0.004 * 4.5, abs=6e-4)
    assert float(p) == pytest.approx(2 / 1024, rel=1e-3)     # ten positive differences: exact Wilcoxon
    sd = 0.004 * (sum((s - 4.5) ** 2 for s in range(10)) / 9) ** 0.5
    low, high = (float(x) for x in interval.strip("[]").split(","))
    assert low == pytest.approx(0.118 - T_975_9DF * sd / 10 ** 0.5, abs=6e-4)
    assert high == pytest.approx(0.118 + T_975_9DF * sd / 10 ** 0.5, abs=6e-4)
    assert out.count("| `") >= 10 and f"| 7 | `{b}` | {PPO[7]:.3f} | {VBRS[7]:.3f} | +0.128 |" in out


def test_pairs_are_split_by_the_machine_both_runs_trained_on(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    for seed in range(10):
        root = a if seed < 5 else b
        for group in ("ppo", "vbrs"):
            cpu = SPR if (seed >= 8 or (seed == 7 and group == "vbrs")) else ZEN5
            provenance(root / group / f"seed{seed:02d}", cpu)
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 0
    rows = {line.split("|")[3].strip(): line for line in capsys.readouterr().out.split("## By machine")[1]
            .split("## Per seed")[0].splitlines() if line.startswith("| ") and "---" not in line
            and "CPU of both" not in line}
    assert set(rows) == {"0-6", "7", "8-9"}
    assert rows["0-6"].startswith("| AMD EPYC (family 26, model 2; avx512_bf16 avx512f avx2) | native | 0-6 | 7 |")
    assert rows["7"].startswith("| (the two runs trained on different machines")
    assert "| 8-9 | 2 |" in rows["8-9"] and "Platinum 8480+" in rows["8-9"]


def test_the_plot_is_a_png_of_the_pairs(tmp_path, capsys):
    import matplotlib.image

    a, b = two_studies(tmp_path)
    plot = tmp_path / "primary.png"
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo", "--plot", str(plot)]) == 0
    image = matplotlib.image.imread(plot)
    assert image.shape[:2] == (495, 990)                        # 9 x 4.5 inches at 110 dpi
    assert (image[..., :3] < 0.5).any() and (image[..., :3] > 0.9).any()   # drawn on, not blank
    assert result_row(capsys.readouterr().out)[0] == "10"       # the markdown is written all the same


def test_unpaired_seeds_are_named_and_left_out(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    write_run(b, "vbrs", 12, 0.5)
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 0
    out = capsys.readouterr().out
    assert result_row(out)[0] == "10" and "Unpaired, left out: `vbrs` seeds 12." in out


def test_a_seed_in_two_studies_is_refused(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    write_run(b, "ppo", 3, 0.5)
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 2
    assert "`ppo` seed 3 is in both" in capsys.readouterr().err


def test_studies_of_two_grids_are_refused(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    write_study_toml(b, ["ppo", "vbrs"], list(range(5, 10)), episodes=EPISODES * 2)
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 2
    assert "not studies of the same grid" in capsys.readouterr().err


def test_a_run_of_another_config_is_refused(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    for seed in range(10):
        root, gamma = (a, 0.99) if seed < 5 else (b, 0.9 if seed == 6 else 0.99)
        (root / "vbrs" / f"seed{seed:02d}" / "config.toml").write_text(
            f'gamma = {gamma}\neval_every = {EVERY}\n[run]\nmethod = "vbrs"\nseed = {seed}\nepisodes = {EPISODES}\n')
    assert main(["paired", str(a), str(b), "--method", "vbrs", "--baseline", "ppo"]) == 2
    err = capsys.readouterr().err
    assert "two runs of `vbrs`, differ in" in err and "gamma (0.99, 0.9)" in err


def test_a_group_against_itself_or_too_few_pairs_is_refused(tmp_path, capsys):
    a, b = two_studies(tmp_path)
    assert main(["paired", str(a), "--method", "vbrs", "--baseline", "vbrs"]) == 2
    assert "both `vbrs`" in capsys.readouterr().err
    c = tmp_path / "c"
    write_study_toml(c, ["ppo", "vbrs"], [0])
    write_run(c, "ppo", 0, 0.5)
    write_run(c, "vbrs", 0, 0.6)
    assert main(["paired", str(c), "--method", "vbrs", "--baseline", "ppo"]) == 2
    assert "a test needs 2" in capsys.readouterr().err
