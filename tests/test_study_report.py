"""``duel2d-league report`` end to end on synthetic study directories written here.

Every run's eval.csv is made so that its final win rate (the mean of its last 10 evaluation
points) is a number chosen by the test: the earlier points are 0 and the last ten alternate
around the chosen value. The expected Tables 2 and 3 are computed here by hand (the t
quantile for 9 df from a table, exact Wilcoxon p-values from counting sign patterns).
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import pytest

from study.cli import main

T_975_9DF = 2.2621571628
EPISODES, EVERY = 1000, 50
FIGURES = ("win_rate.png", "win_rate_first.png", "win_rate_last.png", "beta.png", "beta_max_sweep.png",
           "j_hat.png")
PPO = [0.30 + 0.02 * s for s in range(10)]
VBRS = [PPO[s] + 0.10 + 0.004 * s for s in range(10)]        # every difference positive, all distinct
BSRS_DIFF = [0.01, 0.02, 0.03, -0.04, 0.05, 0.06, 0.07, -0.08, 0.09, 0.10]
BSRS = [PPO[s] + BSRS_DIFF[s] for s in range(10)]            # T- = 4 + 8 = 12
PBRS = list(PPO)                                             # every difference zero


def write_run(root: Path, group: str, seed: int, final: float, *, last_episode: int = EPISODES,
              beta: float = 0.0) -> Path:
    """A run whose points have loss rate 0.1 and draw rate 0.9 - win: ``final`` + 0.02 must stay <= 0.9."""
    run = root / group / f"seed{seed:02d}"
    run.mkdir(parents=True)
    episodes = list(range(0, last_episode + 1, EVERY))
    with (run / "eval.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["episode", "env_steps", "win_rate", "loss_rate", "draw_rate", "j_hat", "beta", "wall_s"])
        for i, episode in enumerate(episodes):
            from_end = len(episodes) - 1 - i
            win = final + (0.02 if from_end % 2 else -0.02) if from_end < 10 else 0.0
            writer.writerow([episode, episode * 250, win, 0.1, 0.9 - win, win * 5 - 1, beta * i / len(episodes),
                             episode * 0.1])
    return run


def write_study_toml(root: Path, methods: list[str], seeds: list[int], episodes: int = EPISODES) -> None:
    root.mkdir(parents=True, exist_ok=True)
    quoted = ", ".join(f'"{m}"' for m in methods)
    (root / "study.toml").write_text(
        f'preset = "test"\nmethods = [{quoted}]\nseeds = {seeds}\nepisodes = {episodes}\nopponent = "stationary"\n'
        f'config = ""\n[beta_max]\n"vbrs" = 0.01\n"vbrs-beta0.002" = 0.002\n')


def table(text: str, heading: str) -> dict[str, list[str]]:
    """The rows of the markdown table under ``heading``, by their first cell (backticks removed)."""
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0].strip("`")] = cells[1:]
    return rows


def measure_table(text: str, heading: str) -> dict[tuple[str, str], list[str]]:
    """The rows of a table with a row per method and measure (Tables 4 and 5), by (method, measure):
    every cell, the first two included."""
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines() if line.startswith("| `")]
    return {(cells[0].strip("`"), cells[1]): cells for cells in rows}


def number(cell: str) -> float:
    return float(cell)


def interval(cell: str) -> tuple[float, float]:
    low, high = re.fullmatch(r"\[(.+), (.+)\]", cell).groups()
    return float(low), float(high)


def hand_summary(values):
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = T_975_9DF * sd / math.sqrt(n)
    return mean, sd, mean - half, mean + half


def run_report(root: Path, capsys) -> tuple[int, str, str]:
    code = main(["report", str(root)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def full_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    write_study_toml(root, ["ppo", "pbrs", "vbrs", "bsrs", "vbrs-beta0.002"], list(range(10)))
    for seed in range(10):
        write_run(root, "ppo", seed, PPO[seed])
        write_run(root, "pbrs", seed, PBRS[seed])
        write_run(root, "vbrs", seed, VBRS[seed], beta=0.01)
        write_run(root, "bsrs", seed, BSRS[seed])
        write_run(root, "vbrs-beta0.002", seed, PPO[seed] + 0.01, beta=0.002)
    return root


def test_full_study_tables_and_figures(full_study, capsys):
    code, out, err = run_report(full_study, capsys)
    assert code == 0, err
    assert "REPORT.md" in out
    text = (full_study / "REPORT.md").read_text()

    t2 = table(text, "## Table 2")
    for group, values in (("ppo", PPO), ("vbrs", VBRS), ("bsrs", BSRS), ("pbrs", PBRS)):
        mean, sd, low, high = hand_summary(values)
        seeds, shown_mean, shown_interval, shown_sd = t2[group]
        assert seeds == "10"
        assert number(shown_mean) == pytest.approx(mean, abs=6e-4)
        assert number(shown_sd) == pytest.approx(sd, abs=6e-4)
        assert interval(shown_interval) == pytest.approx((low, high), abs=6e-4)

    t3 = table(text, "## Table 3")
    assert "ppo" not in t3
    pairs, diff, w, p, holm, dz, sig = t3["vbrs"]
    differences = [VBRS[s] - PPO[s] for s in range(10)]
    mean_d, sd_d, _, _ = hand_summary(differences)
    assert pairs == "10"
    assert number(diff) == pytest.approx(mean_d, abs=6e-4)
    assert number(w) == 0
    assert number(p) == pytest.approx(2 / 1024, rel=1e-3)
    assert number(dz) == pytest.approx(mean_d / sd_d, abs=6e-3)
    assert sig == "**"

    # Holm over Table 3's three tests (pbrs is skipped): 2/1024 twice (vbrs, vbrs-beta0.002), then 134/1024
    assert number(holm) == pytest.approx(3 * 2 / 1024, rel=1e-3)
    assert number(t3["vbrs-beta0.002"][4]) == pytest.approx(3 * 2 / 1024, rel=1e-3)
    assert "over the family of this table's 3 tests" in text.split("## Table 3", 1)[1].split("## Table 3b", 1)[0]
    pairs, diff, w, p, holm, dz, sig = t3["bsrs"]
    assert number(holm) == pytest.approx(134 / 1024, rel=1e-3)
    mean_d, sd_d, _, _ = hand_summary(BSRS_DIFF)
    assert number(w) == 12
    assert number(p) == pytest.approx(134 / 1024, rel=1e-3)   # 134 of the 1024 sign patterns: see test_study_stats
    assert number(dz) == pytest.approx(mean_d / sd_d, abs=6e-3)
    assert sig == ""

    assert t3["pbrs"][-1] == "skipped"
    assert "`pbrs`: every paired difference is zero: no test possible" in text

    t3b = table(text, "## Table 3b")   # the VBRS variants against dynamic vbrs, not against ppo
    assert set(t3b) == {"vbrs-beta0.002"}
    pairs, diff, w, p, holm, dz, sig = t3b["vbrs-beta0.002"]
    assert holm == p                                              # a family of one
    differences = [PPO[s] + 0.01 - VBRS[s] for s in range(10)]   # all negative, all distinct
    mean_d, sd_d, _, _ = hand_summary(differences)
    assert (pairs, number(w), sig) == ("10", 0, "**")
    assert number(diff) == pytest.approx(mean_d, abs=6e-4)
    assert number(p) == pytest.approx(2 / 1024, rel=1e-3)
    assert number(dz) == pytest.approx(mean_d / sd_d, abs=6e-3)

    t5 = measure_table(text, "## Table 5")
    # write_run makes each point's J_hat 5 x win - 1 and its draw rate 0.9 - win
    _, _, seeds, mean, diff, p, holm, dz, sig = t5[("vbrs", "final J_hat")]
    assert number(mean) == pytest.approx(5 * sum(VBRS) / 10 - 1, abs=6e-4)
    assert number(diff) == pytest.approx(5 * sum(VBRS[s] - PPO[s] for s in range(10)) / 10, abs=6e-4)
    assert (number(p), sig) == (pytest.approx(2 / 1024, rel=1e-3), "**")
    _, _, seeds, mean, diff, p, holm, dz, sig = t5[("vbrs", "final draw rate")]
    assert number(mean) == pytest.approx(0.9 - sum(VBRS) / 10, abs=6e-4)
    assert number(diff) == pytest.approx(-sum(VBRS[s] - PPO[s] for s in range(10)) / 10, abs=6e-4)
    assert t5[("ppo", "final J_hat")][4:] == ["-", "-", "-", "-", ""]

    for name in FIGURES:
        path = full_study / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"]({name})" in text
    assert "Every expected run is present and finished." in text


def test_report_data_at_full_precision(full_study):
    from study.report import write_report
    data = write_report(full_study)
    assert data["final"]["ppo"][3] == pytest.approx(PPO[3])
    assert data["final"]["vbrs"][9] == pytest.approx(VBRS[9])
    test = data["table3"]["vbrs"][1]
    assert test.p_value == pytest.approx(0.001953125, abs=1e-12)
    summary = data["table2"]["ppo"]
    mean, sd, low, high = hand_summary(PPO)
    assert (summary.mean, summary.sd, summary.ci_low, summary.ci_high) == pytest.approx((mean, sd, low, high),
                                                                                          abs=1e-9)


def test_short_runs_scale_the_zoom_and_say_so(tmp_path, capsys):
    root = tmp_path / "short"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1], episodes=1000)
    for seed in (0, 1):
        write_run(root, "ppo", seed, PPO[seed])
        write_run(root, "vbrs", seed, VBRS[seed], beta=0.01)
    assert run_report(root, capsys)[0] == 0
    text = (root / "REPORT.md").read_text()
    # 4,000 of 20,000 scaled to 1,000 episodes, each caption naming its own window
    assert "Zoom on the first 200 training episodes, episodes 0 to 200 of 1,000" in text
    assert "Zoom on the last 200 training episodes, episodes 800 to 1,000 of 1,000" in text
    assert "These runs have 1,000 episodes, shorter than the paper's 20,000" in text
    assert "its first fifth, 200 episodes." in text and "its last fifth, 200 episodes." in text
    assert ("vbrs", "mean win rate, first 200 episodes") in measure_table(text, "## Table 4")

    root = tmp_path / "shorter"    # the quickstart's length
    write_study_toml(root, ["ppo"], [0, 1], episodes=200)
    for seed in (0, 1):
        write_run(root, "ppo", seed, PPO[seed], last_episode=200)
    assert run_report(root, capsys)[0] == 0
    text = (root / "REPORT.md").read_text()
    assert "Zoom on the first 100 training episodes, episodes 0 to 100 of 200" in text
    assert "Zoom on the last 100 training episodes, episodes 100 to 200 of 200" in text
    assert ("would be the same fraction of the run (4,000/20,000): its last fifth, 40 episodes, which hold a single"
            in text)
    assert "it is widened to 100 episodes, so that it holds three." in text
    assert ("ppo", "mean win rate, first 100 episodes") in measure_table(text, "## Table 4")  # not the whole run
    assert "first 200" not in text
    assert "Every run has 5 evaluation points." in text


def test_paper_length_runs_keep_the_first_and_last_4000_episodes(tmp_path):
    from study.report.window import early_window
    from study.studydir import Study
    runs = {"ppo": {0: type("Run", (), {"target": 20_000, "finished": True, "eval_every": 50})()}}
    zoom = early_window(Study(tmp_path, {}, runs, ["ppo"], [0]))
    assert (zoom.width, zoom.length, zoom.first_note, zoom.last_note) == (4000, 20_000, "", "")


def test_partial_study_names_what_is_missing_and_skips_tests(tmp_path, capsys):
    root = tmp_path / "partial"
    write_study_toml(root, ["ppo", "pbrs", "rnd", "vbrs"], [0, 1, 2, 3, 4])
    for seed in (0, 1, 2):
        write_run(root, "ppo", seed, PPO[seed])
    for seed in (1, 2, 3):
        write_run(root, "vbrs", seed, VBRS[seed], beta=0.01)
    write_run(root, "vbrs", 4, 0.85, last_episode=500, beta=0.01)   # half done: left out
    write_run(root, "pbrs", 0, 0.5)
    (root / "pbrs" / "seed03").mkdir()
    (root / "pbrs" / "seed03" / "eval.csv").write_text("")                # just started: no evaluation yet
    (root / "pbrs" / "seed04").mkdir()
    (root / "pbrs" / "seed04" / "eval.csv").write_text("step,score\n1,2\n")   # not an eval.csv: damaged
    code, _, err = run_report(root, capsys)
    assert code == 2 and "pbrs/seed04: eval.csv: not a eval.csv" in err and "--skip-damaged" in err
    code, _, err = main(["report", str(root), "--skip-damaged"]), *capsys.readouterr()
    assert code == 0, err
    text = (root / "REPORT.md").read_text()
    assert "Methods with no runs: `rnd`." in text
    assert "`ppo`: seeds 3, 4 missing." in text
    assert "`vbrs`: seeds 0 missing." in text
    assert "seed 4 at episode 500 of 1000" in text
    assert "`pbrs`: seeds 1, 2 missing." in text
    assert "| `pbrs` | 1 | 0 | seed 3: no evaluation yet | 4 | 1, 2 |" in text
    assert "`pbrs/seed04` left out, damaged (`--skip-damaged`): eval.csv: not a eval.csv" in text

    t2 = table(text, "## Table 2")
    assert t2["vbrs"][0] == "3"                                     # seeds 1, 2, 3; not the unfinished 4
    assert number(t2["vbrs"][1]) == pytest.approx(sum(VBRS[1:4]) / 3, abs=6e-4)
    assert t2["pbrs"][:2] == ["1", "0.500"] and t2["pbrs"][2] == "n/a (1 seed)"
    assert t2["rnd"][0] == "0"

    t3 = table(text, "## Table 3")
    assert t3["vbrs"][0] == "2"                                     # paired by seed number: 1 and 2
    assert number(t3["vbrs"][3]) == pytest.approx(0.5)              # n = 2, both positive: 2 / 2^2
    assert t3["pbrs"][-1] == "skipped" and "`pbrs`: 1 seed(s) paired with `ppo`" in text
    assert t3["rnd"][-1] == "skipped" and "`rnd`: no finished runs" in text
    assert (root / "win_rate.png").exists() and (root / "beta.png").exists()


def test_study_without_ppo_skips_every_test(tmp_path, capsys):
    root = tmp_path / "noppo"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1, 2])
    for seed in range(3):
        write_run(root, "vbrs", seed, VBRS[seed])
    assert run_report(root, capsys)[0] == 0
    text = (root / "REPORT.md").read_text()
    assert table(text, "## Table 3")["vbrs"][-1] == "skipped"
    assert "`vbrs`: no finished `ppo` runs to pair with" in text
    assert "Methods with no runs: `ppo`." in text


def test_run_directories_without_study_toml_are_a_study(tmp_path, capsys):
    root = tmp_path / "bare"
    for seed in range(3):
        write_run(root, "ppo", seed, PPO[seed])
        write_run(root, "vbrs-beta0.05", seed, VBRS[seed], beta=0.05)
    assert run_report(root, capsys)[0] == 0
    text = (root / "REPORT.md").read_text()
    assert "no study.toml" in text
    t2 = table(text, "## Table 2")
    assert set(t2) == {"ppo", "vbrs-beta0.05"}
    assert (root / "beta_max_sweep.png").exists()


@pytest.mark.parametrize("layout", ["empty", "other files", "missing"])
def test_a_directory_that_is_not_a_study_is_refused(tmp_path, capsys, layout):
    root = tmp_path / "notastudy"
    if layout != "missing":
        root.mkdir()
    if layout == "other files":
        (root / "notes.txt").write_text("hello")
        (root / "ppo").mkdir()
        (root / "ppo" / "eval.csv").write_text("episode,win_rate\n0,0.5\n")   # not under seedNN
    code, out, err = run_report(root, capsys)
    assert code == 2
    assert "error:" in err and ("is not a study" in err or "no such directory" in err)
    assert not (root / "REPORT.md").exists()


def write_curve(root: Path, group: str, seed: int, wins: list[float]) -> None:
    run = root / group / f"seed{seed:02d}"
    run.mkdir(parents=True)
    with (run / "eval.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["episode", "env_steps", "win_rate", "loss_rate", "draw_rate", "j_hat", "beta", "wall_s"])
        for i, win in enumerate(wins):
            writer.writerow([i * EVERY, i * 100, win, 0.0, 1.0 - win, 0.0, 0.0, 0.0])


def test_table4_learning_speed_by_hand(tmp_path, capsys):
    root = tmp_path / "speed"
    episodes = 9 * EVERY  # evaluation points at 0, 50, ..., 450
    write_study_toml(root, ["ppo", "pbrs", "vbrs"], [0, 1, 2], episodes=episodes)
    ppo = {0: [0, .2, .4, .6, .8, 1, 1, 1, 1, 1], 1: [0, .2, .4, .6, .8, 1, 1, 1, 1, 1],
           2: [0, 0, .2, .4, .6, .8, 1, 1, 1, 1]}
    # trailing 5-point means of ppo seeds 0, 1 from point 4 (episode 200): .4, .6, .76, .88, .96, 1;
    # seed 2's: .24, .4, .6, .76, .88, .96. So to 0.5: 250, 250, 300; to 0.8: 350, 350, 400; to 0.95: 400, 400, 450
    pbrs = {s: [0.8] * 10 for s in range(3)}                        # mean 0.8 exactly (up to rounding) from point 4
    vbrs = {s: [0, 1, 0, 1, 0, 0, 0, 0, 0, 0] for s in range(3)}    # single points at 1: noise, not "reached"
    for seed in range(3):
        write_curve(root, "ppo", seed, ppo[seed])
        write_curve(root, "pbrs", seed, pbrs[seed])
        write_curve(root, "vbrs", seed, vbrs[seed])
    code, _, err = run_report(root, capsys)
    assert code == 0, err
    text = (root / "REPORT.md").read_text()
    assert "trailing 5-point moving mean of its win rate (that point and the 4 before it, i.e. 250 episodes)" in text
    rows = measure_table(text, "## Table 4")

    def to(group, threshold):
        cells = rows[(group, f"episodes to a win rate of {threshold}")]
        return float(cells[3].replace(",", "")), int(cells[4])

    assert to("ppo", 0.5) == (pytest.approx(800 / 3, abs=0.5), 0)
    assert to("ppo", 0.8) == (pytest.approx(1100 / 3, abs=0.5), 0)
    assert to("ppo", 0.95) == (pytest.approx(1250 / 3, abs=0.5), 0)
    assert to("pbrs", 0.8) == (200, 0) and to("pbrs", 0.95) == (episodes, 3)
    assert to("vbrs", 0.5) == (episodes, 3)                          # the first single 0.5 would say 50
    whole = rows[("vbrs", "mean win rate, whole run")]
    assert float(whole[3]) == pytest.approx(0.2, abs=6e-4)
    vbrs_05 = rows[("vbrs", "episodes to a win rate of 0.5")]
    assert float(vbrs_05[5].replace(",", "")) == pytest.approx(episodes - 800 / 3, abs=0.5)


def test_win_rate_bands_are_clipped_to_the_unit_interval(tmp_path, capsys, monkeypatch):
    from matplotlib.axes import Axes
    root = tmp_path / "wide"
    write_study_toml(root, ["ppo"], [0, 1], episodes=5 * EVERY)
    write_curve(root, "ppo", 0, [0.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    write_curve(root, "ppo", 1, [0.0, 1.0, 0.0, 1.0, 1.0, 1.0])   # two seeds this far apart: t-bands past 0 and 1
    bands = []
    original = Axes.fill_between
    monkeypatch.setattr(Axes, "fill_between", lambda self, x, low, high, **kw: bands.append((low, high))
                        or original(self, x, low, high, **kw))
    code, _, err = run_report(root, capsys)
    assert code == 0, err
    assert bands and all(low.min() >= 0.0 and high.max() <= 1.0 for low, high in bands)


def test_confidence_of_dynamic_vbrs_is_drawn_from_train_csv(tmp_path, capsys):
    root = tmp_path / "conf"
    write_study_toml(root, ["vbrs"], [0, 1])
    for seed in (0, 1):
        run = write_run(root, "vbrs", seed, 0.5, beta=0.01)
        with (run / "train.csv").open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["iteration", "episodes", "confidence"])
            for i in range(1, 41):
                writer.writerow([i, 25 * i, 0.5 + 0.01 * i])
    code, _, err = run_report(root, capsys)
    assert code == 0, err
    assert (root / "confidence.png").exists()
    text = (root / "REPORT.md").read_text()
    assert "confidence.png" in text
    # c_k at the evaluation episodes 0, 50, ..., 1000: 0.5 + episode / 2500, held at 0.51 before episode 25
    mean_c = (0.51 + sum(0.5 + 50 * k / 2500 for k in range(1, 21))) / 21
    beta_max, runs, first, whole, share = table(text, "## The dynamic schedule")["vbrs"]
    assert (beta_max, runs) == ("0.01", "2")
    assert number(whole) == pytest.approx(mean_c, abs=6e-4)
    # the first fifth of 1,000 episodes, as Table 4 and the zoom: episodes 0 to 200
    assert number(first) == pytest.approx((0.51 + sum(0.5 + 50 * k / 2500 for k in range(1, 5))) / 5, abs=6e-4)
    assert number(share) == pytest.approx(10 / 21, abs=6e-4)   # write_run's beta: beta_max * i / 21, i = 0..20


def test_aggregate_view_iqm_and_probability_of_improvement(full_study, capsys):
    pytest.importorskip("rliable")
    code, _, err = run_report(full_study, capsys)
    assert code == 0, err
    text = (full_study / "REPORT.md").read_text()
    section = table(text, "## Aggregate view")
    iqm, low, high = float(section["ppo"][1]), *interval(section["ppo"][2])
    ordered = sorted(PPO)
    assert iqm == pytest.approx(sum(ordered[2:8]) / 6, abs=6e-4)   # the middle half of 10 runs (2.5 trimmed each side)
    assert low <= iqm <= high
    assert float(section["vbrs"][3]) == pytest.approx(
        sum((v > p) + 0.5 * (v == p) for v in VBRS for p in PPO) / 100, abs=6e-4)
    assert section["ppo"][3] == "-"
    assert (full_study / "REPORT.md").read_text() == text  # seeded: the same report twice


def test_wall_time_of_a_method_is_its_slowest_finished_run(tmp_path, capsys):
    root = tmp_path / "wall"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1])
    walls = {("ppo", 0): 1200.0, ("ppo", 1): 3600.0, ("vbrs", 0): 5430.0}
    for (group, seed), wall in walls.items():
        run = write_run(root, group, seed, 0.5)
        (run / "train.csv").write_text(f"iteration,episodes,wall_s\n1,500,{wall / 2}\n2,1000,{wall}\n")
    write_run(root, "vbrs", 1, 0.5, last_episode=500)   # unfinished: not counted
    code, _, err = run_report(root, capsys)
    assert code == 0, err
    rows = table((root / "REPORT.md").read_text(), "## Wall time")
    assert rows["ppo"] == ["2", "1:00:00"]
    assert rows["vbrs"] == ["1", "1:30:30"]
    assert "Sum over methods: 2:30:30" in (root / "REPORT.md").read_text()


def test_machines_name_where_each_groups_runs_trained(tmp_path, capsys):
    from agents.run.provenance import append_segment
    from agents.run.record import Segment
    root = tmp_path / "machines"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1, 2])
    zen5 = dict(commit="a" * 40, torch="2.13.0+cpu", numpy="2.4.6", cpu="AMD EPYC", cpu_family="26", cpu_model="2",
                cpu_flags=("avx512_bf16", "avx512f", "avx2"), bf16_path="native")
    zen3 = {**zen5, "cpu_family": "25", "cpu_model": "1", "cpu_flags": ("avx2",), "bf16_path": "fp32"}
    for seed in (0, 1, 2):
        append_segment(write_run(root, "ppo", seed, 0.5), Segment(0, 0, **zen5, cohort_size=3))
    for seed in (0, 1):
        append_segment(write_run(root, "vbrs", seed, 0.6), Segment(0, 0, **zen5, cohort_size=2))
    append_segment(root / "vbrs" / "seed01", Segment(40, 0, **{**zen3, "commit": "b" * 40}, cohort_size=1))
    write_run(root, "vbrs", 2, 0.6)   # from before provenance.toml
    code, _, err = run_report(root, capsys)
    assert code == 0, err
    section = (root / "REPORT.md").read_text().split("## Machines", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines() if line.startswith("| `")]
    by_cpu = {(r[0], r[2]): r for r in rows}
    assert by_cpu["`ppo`", "AMD EPYC (family 26, model 2; avx512_bf16 avx512f avx2)"] == [
        "`ppo`", "0-2", "AMD EPYC (family 26, model 2; avx512_bf16 avx512f avx2)", "native", "2.13.0+cpu", "2.4.6",
        "a" * 12, "3"]
    assert by_cpu["`vbrs`", "AMD EPYC (family 26, model 2; avx512_bf16 avx512f avx2)"][1] == "0-1"
    resumed = by_cpu["`vbrs`", "AMD EPYC (family 25, model 1; avx2)"]   # seed 1, resumed on another CPU
    assert resumed[1] == "1" and resumed[3] == "fp32" and resumed[6:] == ["b" * 12, "1"]
    assert by_cpu["`vbrs`", "unknown"][1] == "2" and by_cpu["`vbrs`", "unknown"][3:] == ["unknown"] * 5
    assert len(rows) == 4


def write_opponent(run: Path, opponent: str, sha: str | None) -> None:
    key = "" if sha is None else f'opponent_sha256 = "{sha}"\n'
    (run / "config.toml").write_text(f'eval_every = {EVERY}\n[run]\nopponent = "{opponent}"\n{key}'
                                     f'episodes = {EPISODES}\n')


def test_the_report_names_the_opponent_and_refuses_runs_of_two(tmp_path, capsys):
    root = tmp_path / "opponents"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1])
    runs = {(g, s): write_run(root, g, s, 0.5) for g in ("ppo", "vbrs") for s in (0, 1)}
    for run in runs.values():
        write_opponent(run, "b.pt", "aa11")
    assert run_report(root, capsys)[0] == 0
    assert "Opponent of every run in the tables: `b.pt` (weights sha256 aa11)" in (root / "REPORT.md").read_text()

    write_opponent(runs[("vbrs", 1)], "b.pt", "bb22")              # the same name, other weights
    code, _, err = run_report(root, capsys)
    assert code == 2
    assert err.count("\n") == 1 and "2 opponents; refusing to mix them" in err
    assert ("`b.pt` (weights sha256 aa11): ppo/seed00, ppo/seed01, vbrs/seed00; "
            "`b.pt` (weights sha256 bb22): vbrs/seed01") in err

    write_opponent(runs[("vbrs", 1)], "b.pt", None)                # a run from before the hash was recorded
    code, _, err = run_report(root, capsys)
    assert code == 2 and "`b.pt` (no sha256 recorded): vbrs/seed01" in err

    for run in runs.values():
        write_opponent(run, "stationary", "")
    assert run_report(root, capsys)[0] == 0
    assert "Opponent of every run in the tables: `stationary`, from each" in (root / "REPORT.md").read_text()


def test_the_report_names_a_team_game_and_refuses_runs_of_two_games(tmp_path, capsys):
    root = tmp_path / "teams"
    write_study_toml(root, ["ppo", "vbrs"], [0, 1])
    runs = {(g, s): write_run(root, g, s, 0.5) for g in ("ppo", "vbrs") for s in (0, 1)}
    for run in runs.values():
        write_opponent(run, "stationary", "")
    assert run_report(root, capsys)[0] == 0
    assert "Game:" not in (root / "REPORT.md").read_text()          # a duel study's report, as it always was

    for run in runs.values():
        (run / "config.toml").write_text("team_size = 2\n" + (run / "config.toml").read_text())
    assert run_report(root, capsys)[0] == 0
    assert "Game: team duels, 2 vs 2 (teams_v0), from each run's `config.toml`" in (root / "REPORT.md").read_text()

    config = runs[("vbrs", 1)] / "config.toml"
    config.write_text(config.read_text().replace("team_size = 2", "team_size = 3"))
    code, _, err = run_report(root, capsys)
    assert code == 2 and err.count("\n") == 1 and "2 games; refusing to mix them" in err
    assert ("team duels, 2 vs 2 (teams_v0): ppo/seed00, ppo/seed01, vbrs/seed00; "
            "team duels, 3 vs 3 (teams_v0): vbrs/seed01") in err


def test_ablation_groups_sit_beside_vbrs_in_table_3b_and_their_own_figure(tmp_path):
    root = tmp_path / "study"
    groups = ["ppo", "vbrs", "vbrs-l0=0.1", "vbrs-beta0=beta_max"]
    write_study_toml(root, groups, list(range(10)))
    for seed in range(10):
        write_run(root, "ppo", seed, PPO[seed])
        write_run(root, "vbrs", seed, VBRS[seed])
        write_run(root, "vbrs-l0=0.1", seed, PPO[seed])              # every seed below its vbrs pair
        write_run(root, "vbrs-beta0=beta_max", seed, BSRS[seed])
    assert main(["report", str(root)]) == 0
    text = (root / "REPORT.md").read_text()
    against_vbrs = table(text, "## Table 3b")
    assert set(against_vbrs) == {"vbrs-l0=0.1", "vbrs-beta0=beta_max"}
    assert number(against_vbrs["vbrs-l0=0.1"][1]) == pytest.approx(-(0.10 + 0.004 * 4.5), abs=1e-3)
    assert (root / "ablations.png").exists() and "ablations.png" in text
    assert set(table(text, "## Table 3: ")) == {"vbrs", "vbrs-l0=0.1", "vbrs-beta0=beta_max"}
