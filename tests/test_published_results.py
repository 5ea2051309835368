"""Published numbers never drift from their data.

- Every study committed under results/ is reported again from its committed CSVs, and its REPORT.md
  must read exactly as the committed one, every section and table of it.
- A published cross-play is its crossplay.csv and the command it names; a published comparison is
  ``compare`` of the two studies it names.
- A hardening arm's rounds.csv is its exploiters' evaluations and its B files, every column of it.
- A study's opponent is named by the sha256 of its weights, in study.toml and in every run's config.
- The figures that the README and the study pages of the documentation (docs/studies/) give of the
  hard study, its opponent's tournament and its judges, and the README's verdicts of every study, are
  those of the reports and data they quote; where a page gives a number no report prints (a paired
  interval), it is computed again here from the same data.
"""

from __future__ import annotations

import argparse
import csv
import functools
import itertools
import re
import shutil
import tomllib
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest

from agents.networks import weights_digest
from agents.opponents import opponent_identity
from duel2d.physics import DuelConfig
from league.policy import load_opponent, load_policy
from study import stats
from study.crossplay import CSV_FILE, field_rates, read_played
from study.report import write_report
from study.report.speed import speed_measures
from study.report.tables import BASELINE, final_rates
from study.report.window import early_window
from study.studydir import Study, load_study

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
README = ROOT / "README.md"
HARD_PAGE = ROOT / "docs" / "studies" / "hard.md"   # the hard study and its opponent, docs/studies/hard.md
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]   # every text that may quote a published number
HARD = RESULTS / "hard"
OPPONENTS = HARD / "opponent"
STUDIES = sorted(p.parent for p in RESULTS.glob("**/study.toml") if (p.parent / "REPORT.md").exists())
NUMBER = r"[+-]?\d+(?:\.\d+)?"
INTERVAL = rf"({NUMBER}) \[({NUMBER}), ({NUMBER})\]"   # a paired difference and its 95% t interval
ARENA = DuelConfig()   # the published files' arena: configs/duel2d.toml's


def sections(text: str) -> dict[str, str]:
    """A markdown text by its ``## `` sections, each keyed by its heading line (the text before the first
    by its title line)."""
    head, *rest = text.split("\n## ")
    return {head.split("\n", 1)[0]: head, **{"## " + part.split("\n", 1)[0]: part for part in rest}}


def section(parts: dict[str, str], prefix: str) -> str:
    """The one section whose heading starts with ``prefix``."""
    [found] = [text for heading, text in parts.items() if heading.startswith(prefix)]
    return found


def table(text: str, first_header: str) -> list[dict[str, str]]:
    """The rows of the markdown table whose header row starts ``| first_header |``, by header."""
    lines = (line.strip() for line in text[text.index(f"| {first_header} |"):].splitlines())
    header, _, *body = ([cell.strip() for cell in line.strip("|").split("|")]
                        for line in itertools.takewhile(lambda line: line.startswith("|"), lines))
    return [dict(zip(header, cells)) for cells in body]


def named(cell: str) -> str:
    """A method or player as a table names it, without its backticks."""
    return cell.strip("`")


def by_method(rows: list[dict[str, str]]) -> dict[str, dict[str, str]]:
    return {named(row["method"]): row for row in rows}


def matched(pattern: str, text: str) -> tuple[str, ...]:
    found = re.match(pattern, text)
    assert found, f"{text!r} does not read {pattern!r}"
    return found.groups()


def flat(text: str) -> str:
    """Markdown prose with its line breaks and indentation folded into single spaces, so a pattern
    matches a sentence wherever a page wraps it."""
    return " ".join(text.split())


def claims(pattern: str, text: str) -> list[tuple[str, ...]]:
    """Every match of ``pattern`` in ``text``; at least one, so that a claim reworded out of the pattern
    fails here instead of going unchecked."""
    found = [match.groups() for match in re.finditer(pattern, text)]
    assert found, f"no claim matching {pattern!r}"
    return found


def assert_reads(claimed: str, value: float, what: object) -> None:
    """``claimed``, a decimal as a page writes it, is ``value`` to as many decimals (1e-9 spare for the
    float error of a value half-way between two)."""
    decimals = len(claimed.partition(".")[2])
    assert abs(float(claimed) - value) <= 0.5 * 10.0 ** -decimals + 1e-9, f"{what}: written {claimed}, source {value!r}"


def assert_all_read(claimed: Iterable[str], values: Iterable[float], what: object) -> None:
    for one, value in zip(claimed, values, strict=True):
        assert_reads(one, value, what)


def page_section(heading: str, page: Path = HARD_PAGE) -> str:
    """The section of a markdown page under ``heading`` (a heading line's start, ``## ...``), up to the next
    heading of its level or above; its subsections are part of it."""
    text = page.read_text()
    start = text.index(heading)
    level = len(heading) - len(heading.lstrip("#"))
    end = re.search(rf"\n#{{1,{level}}} ", text[start + len(heading):])
    return text[start:start + len(heading) + end.start()] if end else text[start:]


@functools.cache
def study_data(root: Path) -> Study:
    return load_study(root)


def finals(root: Path, column: str = "win_rate") -> dict[str, dict[int, float]]:
    """Group -> seed -> final value of ``column``, as the report computes it."""
    return final_rates(study_data(root), stats.FINAL_POINTS, column)


def mean(by_seed: dict[int, float]) -> float:
    return float(np.mean(list(by_seed.values())))


def paired(method: dict[int, float], baseline: dict[int, float]) -> tuple[float, float, float]:
    """The mean seed-paired difference ``method - baseline`` and its 95% t interval."""
    differences = [method[seed] - baseline[seed] for seed in sorted(baseline)]
    return (float(np.mean(differences)), *stats.t_interval(differences))


# --- the reports -------------------------------------------------------------------------------------

@pytest.mark.parametrize("study", STUDIES, ids=[str(s.relative_to(RESULTS)) for s in STUDIES])
def test_committed_report_regenerates_from_committed_csvs(study, tmp_path, monkeypatch):
    """The whole REPORT.md, not only some of its tables: a number anywhere in it is the code's."""
    relative = study.relative_to(ROOT)
    shutil.copytree(study, tmp_path / relative, ignore=shutil.ignore_patterns("*.png", "REPORT.md"))
    monkeypatch.chdir(tmp_path)   # the report names its study by the path it is given: the committed one's
    write_report(relative)
    committed = sections((study / "REPORT.md").read_text())
    regenerated = sections((tmp_path / relative / "REPORT.md").read_text())
    for heading in committed.keys() | regenerated.keys():
        assert regenerated.get(heading) == committed.get(heading), heading


def test_there_are_published_studies_to_check():
    assert STUDIES, "results/ holds no study with a REPORT.md"


COMPARISONS = sorted(RESULTS.glob("**/COMPARE.md"))


@pytest.mark.parametrize("path", COMPARISONS, ids=[str(p.relative_to(RESULTS)) for p in COMPARISONS])
def test_a_published_comparison_is_what_compare_writes_of_the_studies_it_names(path, monkeypatch):
    """COMPARE.md is ``duel2d-league compare`` of the two studies it names, over the episodes and with the
    mismatches it says, written again from their committed CSVs."""
    from study.compare import compare

    committed = path.read_text()
    [(a, b, episodes)] = claims(r"Paired by seed: A = `([^`]+)`, B = `([^`]+)`; difference B - A; Wilcoxon "
                                r"two-sided(?:; evaluations up to episode ([\d,]+))?\.", committed)
    monkeypatch.chdir(ROOT)   # the studies are named from the repository's root
    written = compare(a, b, episodes=int(episodes.replace(",", "")) if episodes else None,
                      allow_mismatch=committed.startswith("Mismatches allowed"))
    assert written + "\n" == committed


PAIRED_TESTS = sorted(RESULTS.glob("**/PRIMARY.md"))


def test_the_hard_study_has_its_primary_test():
    assert RESULTS / "hard-primary" / "PRIMARY.md" in PAIRED_TESTS


@pytest.mark.parametrize("path", PAIRED_TESTS, ids=[str(p.relative_to(RESULTS)) for p in PAIRED_TESTS])
def test_a_published_paired_test_is_what_paired_writes_of_the_studies_it_names(path, monkeypatch):
    """PRIMARY.md is ``duel2d-league paired`` of the studies and groups it names, written again from their
    committed CSVs."""
    from study.cli.study import add_paired_parser
    from study.paired import paired as paired_test

    committed = path.read_text()
    [(command,)] = claims(r"Written by `duel2d-league paired ([^`]+)`\.", committed)
    parser = argparse.ArgumentParser()
    add_paired_parser(parser.add_subparsers())
    args = parser.parse_args(["paired", *command.split()])
    monkeypatch.chdir(ROOT)   # the studies are named from the repository's root
    assert paired_test(args.studies, args.method, args.baseline, args.last) == committed


CROSSPLAYS = sorted(RESULTS.glob("**/crossplay/CROSSPLAY.md"))


@pytest.mark.parametrize("path", CROSSPLAYS, ids=[str(p.relative_to(RESULTS)) for p in CROSSPLAYS])
def test_a_published_crossplay_is_its_csv_and_the_command_it_names(path, tmp_path, monkeypatch):
    """The command CROSSPLAY.md names, given the committed crossplay.csv, plays no game (every row's games
    are those of a run and field member of that command) and writes the committed CROSSPLAY.md again.
    Groups that came into the study after the cross-play are left out: it covers the groups it played."""
    import shlex

    from study import crossplay as crossplay_module
    from study.crossplay import crossplay
    from study.report.crossplay import write_crossplay

    with (path.parent / CSV_FILE).open(newline="") as fh:
        played = {row["group"] for row in csv.DictReader(fh)}

    def runs_it_played(study: Study):
        runs, skipped = collect_runs(study)
        return [run for run in runs if run.group in played], skipped

    collect_runs = crossplay_module.collect_runs
    monkeypatch.setattr(crossplay_module, "collect_runs", runs_it_played)
    committed = path.read_text()
    [written_by] = claims(r"Written by `(duel2d-league crossplay [^`]*)`", committed)
    command = shlex.split(written_by[0])
    field = command[command.index("--field") + 1:command.index("--episodes")] if "--field" in command else []
    out = tmp_path / "crossplay"
    out.mkdir()
    shutil.copy(path.parent / CSV_FILE, out / CSV_FILE)
    monkeypatch.chdir(ROOT)        # where the sweep ran: the runs' opponent files are found from there
    result = crossplay(command[2], field, out=out, scripted="--no-scripted" not in command,
                       episodes=int(command[command.index("--episodes") + 1]),
                       seed=int(command[command.index("--seed") + 1]))
    assert result.reused == len(result.rows)
    assert (out / CSV_FILE).read_bytes() == (path.parent / CSV_FILE).read_bytes()
    assert write_crossplay(result) == committed


# --- the hardening rounds ----------------------------------------------------------------------------

HARDENING = sorted(p.parent for p in OPPONENTS.glob("*/rounds.csv"))
RATES = ("win_rate", "loss_rate", "draw_rate")
CONTROL = "ppo-rerun"   # docs/model.md §4.1's fourth amendment: ppo trained again, the null check of the procedure
PARTNERS = ("start", "stationary", "bouncing")   # league.harden_table.PARTNERS


def rounds(arm: Path) -> list[dict[str, str]]:
    with (arm / "rounds.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def hardening(arm: Path) -> dict:
    return tomllib.loads((arm / "hardening.toml").read_text())


def final_eval_rates(path: Path) -> dict[str, float]:
    """An exploiter's final rates: the means of its last 10 evaluation points (league.harden_train)."""
    with path.open(newline="") as fh:
        points = list(csv.DictReader(fh))[-stats.FINAL_POINTS:]
    return {rate: float(np.mean([float(point[rate]) for point in points])) for rate in RATES}


@pytest.mark.parametrize("arm", HARDENING, ids=[p.name for p in HARDENING])
def test_the_hardening_rounds_agree_with_their_exploiters_evaluations(arm):
    """rounds.csv's exploiter columns are, over a round's exploiters, the mean of each one's final win,
    loss and draw rate (the mean of its last 10 evaluation points) and the least and most final win
    rate, read from their committed eval.csv (round 1's from the runs that ``hardening.toml`` names,
    where they were given with ``--exploiters``)."""
    measured = [row for row in rounds(arm) if row["exploiters"]]
    given = hardening(arm).get("exploiters_from", [])
    assert measured
    for row in measured:
        runs = sorted((arm / f"harden_{int(row['round']):02d}" / "exploiters").glob("seed*/eval.csv"))
        if row["round"] == "1" and given:
            runs = [ROOT / run / "eval.csv" for run in given]
        assert len(runs) == int(row["exploiters"])
        exploiters = [final_eval_rates(path) for path in runs]
        for rate in RATES:
            assert float(row[f"exploiter_{rate}"]) == pytest.approx(np.mean([e[rate] for e in exploiters]),
                                                                     abs=1e-12), (row["round"], rate)
        wins = [e["win_rate"] for e in exploiters]
        assert float(row["exploiter_win_min"]) == pytest.approx(min(wins), abs=1e-12), row["round"]
        assert float(row["exploiter_win_max"]) == pytest.approx(max(wins), abs=1e-12), row["round"]


@pytest.mark.parametrize("arm", HARDENING, ids=[p.name for p in HARDENING])
def test_the_hardening_rounds_are_the_b_files_they_name(arm):
    """Rounds run 0, 1, ...; a round's ``b`` is the committed B file of that round (every such file has its
    row), B_0 is the start ``hardening.toml`` names, and ``b_episodes`` is the file's training episodes, the
    start's plus M per round; only a last round, which measures the final B, trains none."""
    rows, manifest = rounds(arm), hardening(arm)
    assert [int(row["round"]) for row in rows] == list(range(len(rows)))
    trained = [row for row in rows if row["b"]]
    assert trained == rows[:len(trained)] and len(rows) - len(trained) <= 1
    assert [row["b"] for row in trained] == [f"b_{int(row['round']):02d}" for row in trained]
    assert sorted(p.stem for p in arm.glob("b_*.pt")) == [row["b"] for row in trained]
    files = {row["b"]: load_policy(arm / f"{row['b']}.pt", env_config=ARENA) for row in trained}
    assert weights_digest(files["b_00"].actor) == manifest["start_weights_sha256"]
    start_episodes = files["b_00"].info["episodes"]
    for row in trained:
        episodes = start_episodes + int(row["round"]) * manifest["hardening"]["b_episodes"]
        assert int(row["b_episodes"]) == files[row["b"]].info["episodes"] == episodes, row["b"]


def test_the_hardening_rounds_evaluations_are_whole_games_that_agree_across_arms():
    """A B's rates against the start and each scripted partner count ``eval_episodes`` fixed-seed games
    (league.harden_table.b_row) and sum to all of them; and a B against a partner that another row also
    evaluates (the arms share B_0 and B_1, the strong arm starts from the uniform B_2) has the same rates
    there, since those games are fixed by the two networks and the arenas' seeds alone. Playing the games
    again instead would take about half a minute a B, and need not give them back bit for bit on another
    machine or after a change to the arena."""
    evaluations: dict[tuple[str, str, int], list[tuple[str, dict[str, str]]]] = {}
    for arm in HARDENING:
        manifest = hardening(arm)
        episodes = manifest["hardening"]["eval_episodes"]
        for row in (row for row in rounds(arm) if row["b"]):
            b = weights_digest(load_policy(arm / f"{row['b']}.pt", env_config=ARENA).actor)
            for partner in PARTNERS:
                rates = {rate: row[f"vs_{partner}_{rate}"] for rate in RATES}
                counts = [float(rates[rate]) * episodes for rate in RATES]
                assert np.allclose(counts, np.round(counts), atol=1e-6) and round(sum(counts)) == episodes, \
                    (arm.name, row["b"], partner)
                against = manifest["start_weights_sha256"] if partner == "start" else partner
                evaluations.setdefault((b, against, episodes), []).append((f"{arm.name}/{row['b']}", rates))
    repeated = [found for found in evaluations.values() if len(found) > 1]
    assert repeated, "no B evaluated twice against one partner: nothing to agree"
    for found in repeated:
        assert all(rates == found[0][1] for _, rates in found), found


def test_the_hard_study_page_rounds_table_is_the_rounds_csv():
    """The hard study page's table of the two arms' rounds: each arm's exploiters' mean final win rate (min-max),
    and the uniform B_k's win and loss rates against the start and the scripted partners."""
    uniform, pfsp = rounds(OPPONENTS / "uniform"), rounds(OPPONENTS / "pfsp")
    rows = table(page_section(HARDENED_HEADING), "round k")
    assert [int(row["round k"].split()[0]) for row in rows] == list(range(len(uniform)))
    exploiter_columns = ("exploiter_win_rate", "exploiter_win_min", "exploiter_win_max")

    def same_exploiters(cell: str, row: dict[str, str], where: str) -> None:
        claimed = matched(r"(\d\.\d+)(?: \((\d\.\d+)-(\d\.\d+)\))?", cell)
        for one, column in zip(claimed, exploiter_columns, strict=True):
            if one is not None:
                assert_reads(one, float(row[column]), (where, column))

    for k, row in enumerate(rows):
        # by position: the uniform arm's exploiters, the pfsp arm's, then the uniform B_k against each partner
        uniform_cell, pfsp_cell, *partner_cells = list(row.values())[1:]
        if uniform[k]["exploiters"]:
            same_exploiters(uniform_cell, uniform[k], f"round {k}, uniform")
        if pfsp_cell == "the same":
            assert all(pfsp[k][column] == uniform[k][column] for column in exploiter_columns), k
        elif pfsp_cell:
            same_exploiters(pfsp_cell, pfsp[k], f"round {k}, pfsp")
        for cell, partner in zip(partner_cells, PARTNERS, strict=True):
            if cell:
                win, loss = matched(rf"({NUMBER}) / ({NUMBER})", cell)
                assert_reads(win, float(uniform[k][f"vs_{partner}_win_rate"]), (k, partner, "win rate"))
                assert_reads(loss, float(uniform[k][f"vs_{partner}_loss_rate"]), (k, partner, "loss rate"))


MIXTURES = sorted(OPPONENTS.glob("**/mixture.pt"))


@pytest.mark.parametrize("path", MIXTURES, ids=[str(p.relative_to(RESULTS)) for p in MIXTURES])
def test_a_published_mixture_holds_the_files_it_names(path):
    """A mixture's members are the committed files it names (their weights), with uniform probabilities."""
    from league.policy import MixturePolicy, load_opponent_policy

    mixture = load_opponent_policy(path, env_config=ARENA)
    assert isinstance(mixture, MixturePolicy)
    assert [weights_digest(m.actor) for m in mixture.members] == [
        weights_digest(load_policy(ROOT / name, env_config=ARENA).actor) for name in mixture.info["members"]]
    np.testing.assert_array_equal(mixture.weights, np.full(len(mixture.members), 1 / len(mixture.members)))


# --- the studies' opponents --------------------------------------------------------------------------

OPPONENT_STUDIES = sorted(p.parent for p in RESULTS.glob("**/study.toml")
                          if tomllib.loads(p.read_text())["opponent_sha256"])


def identity(path: Path) -> str:
    """The opponent sha256 a sweep records for an opponent file (study.grid, loading it once)."""
    return opponent_identity(functools.partial(load_opponent, path, arena=ARENA))


@functools.cache
def committed_opponents() -> frozenset[str]:
    """The identities of the committed opponent files: the league's snapshots and opponent, each arm's Bs,
    the mixture and the published hard opponent (the judges' runs below opponent/ hold no opponent file)."""
    files = [*RESULTS.glob("*/opponent/*.pt"), *RESULTS.glob("*/opponent/*/*.pt")]
    return frozenset(identity(path) for path in files)


@pytest.mark.parametrize("study", OPPONENT_STUDIES, ids=[str(s.relative_to(RESULTS)) for s in OPPONENT_STUDIES])
def test_a_study_names_its_opponent_by_the_weights_it_trained_against(study):
    """Every run's config.toml names study.toml's opponent and its sha256. A study that publishes its
    opponent (the file lies in the study's directory: the paper study's, the hard study's) holds exactly
    those weights there; any other study's are those of a committed opponent file (a gate ran against a
    path that was later given the next candidate, docs/studies/hard.md)."""
    meta = tomllib.loads((study / "study.toml").read_text())
    configs = sorted(study.glob("*/seed*/config.toml"))
    assert configs
    for config in configs:
        run = tomllib.loads(config.read_text())["run"]
        assert (run["opponent"], run["opponent_sha256"]) == (meta["opponent"], meta["opponent_sha256"]), config
    opponent = ROOT / meta["opponent"]
    holds_it = opponent.is_file() and identity(opponent) == meta["opponent_sha256"]
    if opponent.resolve().is_relative_to(study.resolve()):
        assert holds_it, f"{opponent} is not the opponent {study} names"
    else:
        assert holds_it or meta["opponent_sha256"] in committed_opponents(), f"{study}: no committed file holds it"


# --- the hard study's page (docs/studies/hard.md) -------------------------------------------------

HARD_HEADING = "## The groups"                  # docs/studies/hard.md: the study's groups and how they trained
CROSSPLAY_HEADING = "## Cross-play"             # docs/studies/hard.md: the groups against the field
HARDENED_HEADING = "## The hardened opponent"   # docs/studies/hard.md: its opponent's rounds, judges, tournament


def hard_report() -> dict[str, str]:
    return sections((HARD / "REPORT.md").read_text())


def crossplay_report() -> dict[str, str]:
    return sections((HARD / "crossplay" / "CROSSPLAY.md").read_text())


@functools.cache
def field_rates_by_run() -> dict[str, dict[str, dict[int, float]]]:
    """``win_rate`` / ``loss_rate`` -> group -> seed -> a run's rate over all its field games (crossplay.csv)."""
    played, _ = read_played(HARD / "crossplay" / CSV_FILE)
    rows = list(played.values())
    return field_rates(rows, sorted({row.group for row in rows}))


def test_the_hard_study_page_table_is_its_reports():
    """Every row of the hard study page's table of its results: Tables 2 and 3 of REPORT.md, the final loss rate
    (from the runs' eval.csv: the report has no table of it), Table 5's draw rate, and CROSSPLAY.md's
    field rates with their p."""
    report, crossplay = hard_report(), crossplay_report()
    summary = by_method(table(section(report, "## Table 2"), "method"))
    against = by_method(table(section(report, "## Table 3:"), "method"))
    draws = by_method([row for row in table(section(report, "## Table 5"), "method")
                       if row["measure"] == "final draw rate"])
    loss = finals(HARD, "loss_rate")
    field = {rate: (by_method(table(crossplay[f"## Field {rate}"], "method")),
                    by_method(table(crossplay[f"## Field {rate}: each method against `{BASELINE}`"], "method")))
             for rate in ("win rate", "loss rate")}
    rows = by_method(table(page_section(HARD_HEADING), "method"))
    assert BASELINE in rows
    for method, row in rows.items():
        assert row["final win rate [95% t]"] == f"{summary[method]['mean']} {summary[method]['95% t-interval']}"
        assert row["SD"] == summary[method]["SD"], method
        loss_claim, draw_claim = row["final loss / draw rate"].split(" / ")
        assert_reads(loss_claim, mean(loss[method]), (method, "final loss rate"))
        assert draw_claim == draws[method]["mean"], method
        difference = row[f"against `{BASELINE}`: difference, p"]
        if method == BASELINE:
            assert difference == "", method
        else:
            claimed_difference, claimed_p = difference.split(", ")
            assert claimed_difference == against[method]["mean difference"], method
            assert_reads(claimed_p, float(against[method]["p (two-sided)"]), (method, "p"))
        for rate, (means, tests) in field.items():
            claimed_mean, claimed_p = matched(rf"({NUMBER})(?: \(({NUMBER})\))?$", row[f"field {rate} (p)"])
            assert claimed_mean == means[method]["mean"], (method, rate)
            assert (claimed_p is None) == (method == BASELINE), (method, rate)
            if claimed_p is not None:
                assert_reads(claimed_p, float(tests[method]["p (two-sided)"]), (method, rate, "p"))


def method_bullets(text: str) -> dict[str, str]:
    """A page section's bullets that open with a method's name in bold (``**PBRS ...**``), by method."""
    found = {}
    for bullet in flat(text).split(" - **")[1:]:
        method = named(bullet.split()[0]).lower()
        if method in study_data(HARD).groups:
            found[method] = bullet
    return found


def test_the_hard_study_page_prose_is_its_reports_and_data():
    """The hard study's bullets: PPO's own final rates; each method's difference to ``ppo`` with the 95% t
    interval of its seed-paired differences (from the runs' eval.csv) and Table 3's p, and the whole-run
    win rate (Table 4) and draw rate (Table 5) against ``ppo``'s; the table of how they trained: the
    report's wall times."""
    text = flat(page_section(HARD_HEADING))
    report = hard_report()
    win, loss, draw = (finals(HARD, rate) for rate in RATES)
    against = by_method(table(section(report, "## Table 3:"), "method"))

    [(ppo, paper_ppo, ppo_loss, ppo_draw)] = claims(
        rf"PPO ends at ({NUMBER}) here \(({NUMBER}) against the stage-3 opponent\), losing ({NUMBER}) and "
        rf"drawing ({NUMBER})", text)
    assert_all_read((ppo, paper_ppo, ppo_loss, ppo_draw),
                    (mean(win[BASELINE]), mean(finals(RESULTS / "paper")[BASELINE]), mean(loss[BASELINE]),
                     mean(draw[BASELINE])), "PPO's final win rate, the paper study's, PPO's loss and draw rates")

    bullets = method_bullets(page_section(HARD_HEADING))
    assert bullets
    against_ppo = {"whole-run mean win rate": ("## Table 4", "mean win rate, whole run"),
                   "draws less": ("## Table 5", "final draw rate")}
    for method, bullet in bullets.items():
        [(difference, low, high, p)] = claims(rf"\*\* \({INTERVAL}, p = ({NUMBER})", bullet)
        assert_all_read((difference, low, high), paired(win[method], win[BASELINE]), (method, "against ppo"))
        assert_reads(p, float(against[method]["p (two-sided)"]), (method, "p"))
        for phrase, (heading, measure) in against_ppo.items():
            rows = by_method([row for row in table(section(report, heading), "method") if row["measure"] == measure])
            pattern = rf"{phrase} [^(]*\(({NUMBER}) against ({NUMBER}), p = ({NUMBER}) raw"
            for value, baseline, p in re.findall(pattern, bullet):
                assert value == rows[method]["mean"] and baseline == rows[BASELINE]["mean"], (method, phrase)
                assert_reads(p, float(rows[method]["p"]), (method, phrase, "p"))

    trained = by_method(table(page_section("### How they trained"), "method"))
    wall = by_method(table(section(report, "## Wall time"), "method"))
    assert sorted(trained) == sorted(wall)
    for method, row in trained.items():
        assert row["wall time of the slowest run"] == wall[method]["wall time of its slowest run"], method


def test_the_hard_study_crossplay_is_its_reports_and_data():
    """The cross-play section: the field (the players every run played, those left out), PPO's field rates,
    and its table: each method's field win and loss rate (CROSSPLAY.md), the seed-paired difference from
    ``ppo``'s with its 95% t interval (from crossplay.csv) and CROSSPLAY.md's raw and Holm p, and, outside
    the registered family, the same against the control ``ppo-rerun`` with its raw Wilcoxon p."""
    text = flat(page_section(CROSSPLAY_HEADING))
    crossplay = crossplay_report()
    runs = table(section(crossplay, "## What each run played"), "run")
    [(plays, size, left_out)] = claims(r"each final actor against the (\d+) players of the (\d+)-player field "
                                       r"that it never trained against, the mixture's two members, (.*?), left out",
                                       text)
    assert {row["opponents"] for row in runs} == {plays}
    assert len(table(section(crossplay, "## The field"), "#")) == int(size)
    names = set(re.findall(r"`([^`]+)`", left_out))
    assert all(set(re.findall(r"`([^`]+)`", row["left out: its training opponent"])) == names for row in runs)

    field = field_rates_by_run()
    [(ppo_field_win, ppo_field_loss)] = claims(rf"PPO's runs, trained against the mixture, win ({NUMBER}) and "
                                               rf"lose ({NUMBER}) of those games", text)
    assert_reads(ppo_field_win, mean(field["win_rate"][BASELINE]), "ppo's field win rate")
    assert_reads(ppo_field_loss, mean(field["loss_rate"][BASELINE]), "ppo's field loss rate")

    rows = by_method(table(page_section(CROSSPLAY_HEADING), "method"))
    assert sorted(rows) == sorted(field["win_rate"])
    for rate in ("win", "loss"):
        means = by_method(table(crossplay[f"## Field {rate} rate"], "method"))
        tests = by_method(table(crossplay[f"## Field {rate} rate: each method against `{BASELINE}`"], "method"))
        by_seed = field[f"{rate}_rate"]
        for method, row in rows.items():
            assert row[f"field {rate} rate"] == means[method]["mean"], (method, rate)
            for baseline, column in ((BASELINE, f"{rate}: - `{BASELINE}` [95% t], p (Holm)"),
                                     (CONTROL, f"{rate}: - `{CONTROL}` [95% t], p")):
                if method == baseline:
                    assert row[column] == "", (method, column)
                    continue
                difference, low, high, p, *holm = matched(rf"{INTERVAL}, ({NUMBER})(?: \(({NUMBER})\))?$",
                                                          row[column])
                assert_all_read((difference, low, high), paired(by_seed[method], by_seed[baseline]), (method, column))
                if baseline == BASELINE:
                    assert_reads(p, float(tests[method]["p (two-sided)"]), (method, column))
                    assert_reads(holm[0], float(tests[method]["p (Holm)"]), (method, column, "Holm"))
                else:
                    seeds = sorted(by_seed[baseline])
                    test = stats.paired_test([by_seed[method][s] for s in seeds], [by_seed[baseline][s] for s in seeds])
                    assert_reads(p, test.p_value, (method, column))
                    assert holm == [None], (method, column, "outside the registered family: no Holm p")
    [(low, high)] = claims(rf"The field loss rates lie within ({NUMBER})-({NUMBER})", text)
    losses = [mean(by_seed) for by_seed in field["loss_rate"].values()]
    assert_all_read((low, high), (min(losses), max(losses)), "the field loss rates' range")
    lead = verdicts("hard.md")[1]
    [(vbrs, ppo, *difference)] = claims(rf"dynamic VBRS's field win rate is ({NUMBER}) against PPO's ({NUMBER}) "
                                        rf"\(seed-paired {INTERVAL}\)", lead)
    by_seed = field["win_rate"]
    assert_all_read((vbrs, ppo), (mean(by_seed["vbrs"]), mean(by_seed[BASELINE])), "the lead's field win rates")
    assert_all_read(difference, paired(by_seed["vbrs"], by_seed[BASELINE]), "the lead's field win rate difference")


CLAIMS_HEADING = "## The paper's claims at 10 seeds"   # docs/studies/hard.md: a test per claim
REPORT_FAMILIES = {"Table 3": ("## Table 3:", BASELINE), "Table 3b": ("## Table 3b", "vbrs"),
                   "Table 4": ("## Table 4", BASELINE), "Table 5": ("## Table 5", BASELINE)}


def per_run(root: Path, measure: str) -> dict[str, dict[int, float]]:
    """Group -> seed -> a run's value of one measure as the claims table names it (the report's definitions)."""
    if measure == "final win rate":
        return finals(root)
    if measure == "final J_hat":
        return finals(root, "j_hat")
    study = study_data(root)
    window = early_window(study).width
    names = {f"mean win rate, first {window:,.0f} episodes": "auc_first", "mean win rate, whole run": "auc_all",
             "episodes to a win rate of 0.95": "to_0.95"}
    return speed_measures(study, window)[names[measure]]


def test_the_hard_study_claims_table_is_its_runs():
    """Each row of the claims table: the seed-paired difference of its measure with its 95% t interval and
    the raw Wilcoxon p, computed again from the runs; the Holm p of a report row is that table's, whose
    baseline is the row's; a row outside the report sets no group against a report table's baseline."""
    rows = table(page_section(CLAIMS_HEADING), "claim")
    assert len(rows) >= 10
    for row in rows:
        a, b, where = matched(r"`([^`]+)` - `([^`]+)`(, the paper study)?$", row["comparison"])
        root = RESULTS / "paper" if where else HARD
        values = per_run(root, row["measure"])
        difference, low, high = matched(rf"{INTERVAL}$", row["difference [95% t]"])
        assert_all_read((difference, low, high), paired(values[a], values[b]), row["claim"])
        seeds = sorted(values[b])
        test = stats.paired_test([values[a][s] for s in seeds], [values[b][s] for s in seeds])
        assert_reads(row["p"], test.p_value, (row["claim"], "p"))
        if row["p (Holm)"] == "not in the report":
            assert b not in (BASELINE, "vbrs"), row["claim"]
            continue
        holm, family = matched(rf"({NUMBER}) \((?:its )?(Table \w+)\)$", row["p (Holm)"])
        heading, baseline = REPORT_FAMILIES[family]
        assert b == baseline, row["claim"]
        report_rows = table(section(sections((root / "REPORT.md").read_text()), heading), "method")
        [reported] = [r for r in report_rows if named(r["method"]) == a
                      and r.get("measure", row["measure"]) == row["measure"]]
        assert_reads(holm, float(reported["p (Holm)"]), (row["claim"], "Holm p"))


def test_the_hard_study_claims_name_the_schedules_the_report_measured():
    """The claims' mean c_k over the run of each dynamic group: the report's table of the schedule."""
    text = flat(page_section(CLAIMS_HEADING))
    schedule = by_method(table(section(hard_report(), "## The dynamic schedule"), "method"))
    [(plain, l0_1, l0_03)] = claims(rf"its mean over the run is ({NUMBER}) for `vbrs`, ({NUMBER}) with L_0 = 0.1 "
                                    rf"and ({NUMBER}) with L_0 = 0.03", text)
    [(ramp,)] = claims(rf"Starting beta at beta_max \(c_k averaging ({NUMBER})\)", text)
    quoted = {"vbrs": plain, "vbrs-l0=0.1": l0_1, "vbrs-l0=0.03": l0_03, "vbrs-beta0=beta_max": ramp}
    for group, claimed in quoted.items():
        assert claimed == schedule[group]["mean c_k, whole run"], group


def test_the_pages_quote_the_hard_ppo_group_as_published():
    """Wherever else the README and the documentation give the hard study's ``ppo`` group (the README's
    summary at its top, the gate on the hard study's page):
    its mean, interval, SD and seeds' final win rates, its loss and draw rates, and the figures it is set
    beside (the gate against B_2 alone, the paper study's ``ppo``)."""
    text = flat("\n".join(page.read_text() for page in PAGES))
    win, loss, draw = (finals(HARD, rate) for rate in RATES)
    seeds = sorted(win[BASELINE])
    summary = stats.summarize([win[BASELINE][seed] for seed in seeds])
    gate = OPPONENTS / "judge" / "gate-uniform-b02"
    for (claimed,) in claims(rf"brings PPO down to ({NUMBER}) \(", text) + claims(
            rf"PPO ends at ({NUMBER}) against the mixture", text):
        assert_reads(claimed, summary.mean, "ppo's final win rate")
    [(*described, by_seed, b2, stage3)] = claims(
        rf"Mean final win rate \*\*({NUMBER})\*\*, 95% interval \[({NUMBER}), ({NUMBER})\], SD ({NUMBER}) "
        rf"\(seeds 0-9: ([^)]*)\), against ({NUMBER}) for B_2 alone and ({NUMBER}) for the stage-3 opponent", text)
    assert_all_read(described, (summary.mean, summary.ci_low, summary.ci_high, summary.sd), "ppo: mean [95% t], SD")
    assert_all_read(by_seed.split(", "), [win[BASELINE][seed] for seed in seeds], "ppo's seeds")
    assert_reads(b2, mean(finals(gate)[BASELINE]), "the gate against B_2 alone")
    assert_reads(stage3, mean(finals(RESULTS / "paper")[BASELINE]), "the paper study's ppo")
    [(loss_claim, draw_claim, b2_loss, b2_draw)] = claims(
        rf"final loss rate ({NUMBER}), draw rate ({NUMBER})\*\* \(against B_2 alone ({NUMBER}) and ({NUMBER})\)", text)
    assert_all_read((loss_claim, draw_claim), (mean(loss[BASELINE]), mean(draw[BASELINE])), "ppo: loss, draw rate")
    assert_all_read((b2_loss, b2_draw), (mean(finals(gate, rate)[BASELINE]) for rate in RATES[1:]),
                    "the gate against B_2 alone: loss, draw rate")


# --- the hard study's page on the hardened opponent: its tournament and its judges ------------------

def test_the_hard_study_page_tournament_is_its_payoff_and_ratings():
    """The tournament's size, the ratings and ranks it names, and the games of B_2 and the strong B_1
    against the stage-3 opponent and each other, as payoff.csv (row's win rate against column: a loss of
    the row is the column's win) and ratings.csv give them."""
    tournament = OPPONENTS / "tournament"
    with (tournament / "payoff.csv").open(newline="") as fh:
        payoff = {row["player"]: row for row in csv.DictReader(fh)}
    with (tournament / "ratings.csv").open(newline="") as fh:
        ratings = {row["player"]: row for row in csv.DictReader(fh)}
    text = flat(page_section(HARDENED_HEADING))

    def plays(player: str, other: str, won: str, lost: str) -> None:
        assert_reads(won, float(payoff[player][other]), (player, "wins against", other))
        assert_reads(lost, float(payoff[other][player]), (player, "loses against", other))

    [(players,)] = claims(r"--episodes 100` at \w+, a file whose network is already in plays once; (\d+) players", text)
    assert int(players) == len(ratings) == len(payoff)
    [elo] = claims(r"pfsp's B_3 first \(Elo (\d+)\), then the uniform B_4 and B_3 \((\d+), (\d+)\) and B_2 \((\d+)\); "
                   r"the stage-3 opponent \(`snapshot_15`, B_0\) is ninth \((\d+)\) and the strong arm's B_1 tenth "
                   r"\((\d+)\)", text)
    ranked = {"pfsp/b_03": 1, "b_04": 2, "b_03": 3, "b_02": 4, "snapshot_15": 9, "strong/b_01": 10}
    for (player, rank), claimed in zip(ranked.items(), elo, strict=True):
        assert int(ratings[player]["rank"]) == rank, player
        assert_reads(claimed, float(ratings[player]["elo"]), (player, "Elo"))
    [(won, lost)] = claims(rf"B_2 beats the stage-3 opponent in ({NUMBER}) of their games and loses ({NUMBER})", text)
    plays("b_02", "snapshot_15", won, lost)
    [(won, lost)] = claims(rf"it wins ({NUMBER}) and loses ({NUMBER}) of its 200 games against the stage-3 opponent",
                           text)
    plays("strong/b_01", "snapshot_15", won, lost)
    [(won, lost)] = claims(rf"it beats B_2 in ({NUMBER}) of their games and loses ({NUMBER})", text)
    plays("strong/b_01", "b_02", won, lost)


METAGAME = OPPONENTS / "mixture" / "metagame.csv"   # every best response against each B, 200 games a row
META_ROWS = ("uniform/b_02", "strong/b_01")          # the Bs, as rows (their best responses) and as columns


def test_the_meta_game_is_its_plays_and_its_minimax_mixture():
    """The hard study page's meta-game: each entry the pooled win rate of 10 committed best responses x 200
    games against a B (metagame.csv), and the columns' minimax mixture and value by linear programming."""
    from scipy.optimize import linprog

    with METAGAME.open() as fh:
        rows = list(csv.DictReader(fh))
    entries = np.zeros((2, 2))
    for i, responses in enumerate(META_ROWS):
        for j, column in enumerate(META_ROWS):
            opponent = str((OPPONENTS / f"{column}.pt").relative_to(ROOT))
            cell = [r for r in rows if r["responses_to"] == responses and r["opponent"] == opponent]
            assert len({r["actor"] for r in cell}) == len(cell) == 10, (responses, column)
            assert all((ROOT / r["actor"] / "actor.pt").is_file() for r in cell)
            assert all(int(r["games"]) == 200 == sum(int(r[k]) for k in ("wins", "losses", "draws")) for r in cell)
            entries[i, j] = sum(int(r["wins"]) for r in cell) / sum(int(r["games"]) for r in cell)
    text = flat(page_section(HARDENED_HEADING)).split("- **The meta-game, played again", 1)[1].split(" - **")[0]
    [claimed] = claims(rf"The meta-game is now ({NUMBER}), ({NUMBER}) / ({NUMBER}), ({NUMBER})", text)
    assert_all_read(claimed, entries.ravel(), "meta-game entries")
    solved = linprog([0, 0, 1], A_ub=np.hstack([entries, -np.ones((2, 1))]), b_ub=np.zeros(2),
                     A_eq=[[1, 1, 0]], b_eq=[1], bounds=[(0, 1), (0, 1), (None, None)])
    [mixture] = claims(rf"minimax mixture for the columns is ({NUMBER}) / ({NUMBER}) with value ({NUMBER})", text)
    assert_all_read(mixture, solved.x, "minimax mixture and value")
    stopped, rerun = (OPPONENTS / "judge" / name for name in ("gate-strong-b01-stopped", "gate-strong-b01-rerun"))
    [(upto, win_rerun, win_stopped, *difference)] = claims(
        rf"Up to episode ([\d,]+) \(where the shortest stopped run ends\) they win ({NUMBER}) against ({NUMBER}) for "
        rf"the stopped runs, seed-paired {INTERVAL}", text)
    upto_episode = int(upto.replace(",", ""))
    assert upto_episode == min(int(run.episodes[-1]) for run in study_data(stopped).runs[BASELINE].values())
    early = [{seed: stats.final_value(run.columns["win_rate"][run.episodes <= upto_episode])
              for seed, run in study_data(root).runs[BASELINE].items()} for root in (rerun, stopped)]
    assert_all_read((win_rerun, win_stopped, *difference), (mean(early[0]), mean(early[1]), *paired(*early)),
                    "the rerun best responses against the stopped ones")


JUDGED_EPISODES = 8000   # the hard study page's judges: fresh PPO over 8,000 episodes against each B


def judged(root: Path, seeds: list[int]) -> dict[str, dict[int, float]]:
    """Rate -> seed -> the final rate of a ``ppo`` run of ``root`` over its first JUDGED_EPISODES episodes."""
    runs = study_data(root).runs[BASELINE]
    return {rate: {seed: stats.final_value(runs[seed].columns[rate][runs[seed].episodes <= JUDGED_EPISODES])
                   for seed in seeds} for rate in RATES}


@functools.cache
def judges() -> dict[str, dict[str, dict[int, float]]]:
    """The hard study page's names of the judged opponents -> their judges' final rates: fresh PPO against each B
    (the judge whose study.toml names the B's weights), and for the start the paper study's ``ppo`` runs
    (whose opponent it is) over as many episodes."""
    metas = {path.parent: tomllib.loads(path.read_text()) for path in (OPPONENTS / "judge").glob("*/study.toml")}
    judging = {meta["opponent_sha256"]: root for root, meta in metas.items() if meta["episodes"] == JUDGED_EPISODES}
    seeds = sorted({seed for root in judging.values() for seed in metas[root]["seeds"]})
    files = {"B_0": OPPONENTS / "uniform" / "b_00.pt", "the M = 12,000 arm's B_1": OPPONENTS / "m12000" / "b_01.pt",
             **{f"B_{k}": OPPONENTS / "uniform" / f"b_0{k}.pt" for k in range(1, 5)}}
    digests = {name: weights_digest(load_policy(path, env_config=ARENA).actor) for name, path in files.items()}
    assert tomllib.loads((RESULTS / "paper" / "study.toml").read_text())["opponent_sha256"] == digests["B_0"]
    found = {name: judged(RESULTS / "paper" if name == "B_0" else judging[digest], seeds)
             for name, digest in digests.items()}
    return {**found, "the start": found["B_0"]}


def test_the_hard_study_page_judges_table_and_comparisons_are_their_runs():
    """The hard study page's table of the judges is their runs' eval.csv, seed by seed; each seed-paired comparison
    it draws is the mean difference of those runs with its 95% t interval; and the least Wilcoxon p of
    that many pairs is what it says."""
    hardened = page_section(HARDENED_HEADING)
    found = judges()
    rows = table(hardened, "opponent")
    assert len(rows) == len(found) - 1   # "the start" is B_0's second name
    for row in rows:
        label = row["opponent"]
        name = "the M = 12,000 arm's B_1" if "M = 12,000" in label else label.split(",")[0].split()[0]
        by_seed, mean_claim, rates = (cell.split(sep) for cell, sep in zip(list(row.values())[1:], (", ", " ", " / ")))
        wins = found[name]["win_rate"]
        assert_all_read(by_seed, [wins[seed] for seed in sorted(wins)], (name, "seeds"))
        assert_reads(mean_claim[0], mean(wins), (name, "mean"))
        assert_all_read(rates, [mean(found[name][rate]) for rate in RATES[1:]], (name, "loss, draw rate"))
    text = flat(hardened)
    label = r"(B_\d|the start|the M = 12,000 arm's B_1)"
    for method, baseline, *interval in claims(rf"{label} against {label} {INTERVAL}", text):
        assert_all_read(interval, paired(found[method]["win_rate"], found[baseline]["win_rate"]),
                        f"{method} against {baseline}")
    [(pairs, least)] = claims(rf"Wilcoxon test of n = (\d+) pairs cannot go below p = ({NUMBER})", text)
    assert int(pairs) == len(found["B_0"]["win_rate"])
    assert_reads(least, stats.paired_test(np.arange(1.0, int(pairs) + 1), np.zeros(int(pairs))).p_value,
                 "the least p of a two-sided Wilcoxon test")


# --- the verdicts: the README's bullets and the study pages' opening paragraphs ----------------------

STUDY_PAGES = ROOT / "docs" / "studies"


def verdicts(page: str) -> list[str]:
    """A study's verdicts as the pages state them: the README's bullet that links the study's page, and
    the page's text before its first section."""
    found = page_section("## What the studies found", README)
    [bullet] = [b for b in flat(found).split(" - **")[1:] if f"](docs/studies/{page})" in b]
    lead = (STUDY_PAGES / page).read_text().split("\n## ", 1)[0]
    return [bullet, flat(lead)]


def finals_upto(root: Path, group: str, episodes: int) -> dict[int, float]:
    """Seed -> the final win rate of a run of ``group`` over its first ``episodes`` episodes."""
    runs = study_data(root).runs[group]
    return {seed: stats.final_value(run.columns["win_rate"][run.episodes <= episodes]) for seed, run in runs.items()}


def test_the_hard_study_verdicts_are_its_runs():
    """PPO's final win rate and interval, and the seed-paired difference from it, with its interval, of every
    other group whose runs of all the study's seeds have finished (a group still training is not named)."""
    win = finals(HARD)
    seeds = tomllib.loads((HARD / "study.toml").read_text())["seeds"]
    complete = sorted(group for group in win if group != BASELINE and set(seeds) <= set(win[group]))
    summary = stats.summarize([win[BASELINE][seed] for seed in sorted(win[BASELINE])])
    for text in verdicts("hard.md"):
        [claimed] = claims(rf"PPO ends at ({NUMBER}) \[({NUMBER}), ({NUMBER})\]", text)
        assert_all_read(claimed, (summary.mean, summary.ci_low, summary.ci_high), "ppo's final win rate")
        quoted = claims(rf"`([^`]+)` {INTERVAL}", text)
        assert sorted(group for group, *_ in quoted) == complete
        for group, *interval in quoted:
            assert_all_read(interval, paired(win[group], win[BASELINE]), (group, "against ppo"))


PRIMARY_HEADING = "## The primary test"   # docs/studies/hard.md: docs/model.md §4.1's registered test


def test_the_hard_study_primary_test_is_quoted_as_published():
    """The primary test's table on the hard study's page is PRIMARY.md's (which the test above writes again
    from the runs), and the verdicts (the page's lead, the README's bullet) and docs/model.md's outcome of
    the amendment that registered it quote its pairs, mean difference, interval and p."""
    primary = (RESULTS / "hard-primary" / "PRIMARY.md").read_text()
    [published] = table(primary, "pairs")
    [on_page] = table(page_section(PRIMARY_HEADING), "pairs")
    assert on_page == published
    difference = (float(published["mean difference"]),
                  *(float(x) for x in published["95% t interval"].strip("[]").split(", ")),
                  float(published["Wilcoxon p"]))
    for text in verdicts("hard.md"):
        [(pairs, *claimed)] = claims(rf"[Tt]he primary test \(`vbrs` - `ppo-rerun`, (\d+) seed pairs\): "
                                     rf"{INTERVAL}, Wilcoxon p = ({NUMBER})", text)
        assert pairs == published["pairs"]
        assert_all_read(claimed, difference, "the primary test's difference, interval and p")
    model = flat((ROOT / "docs" / "model.md").read_text())
    [(pairs, *claimed)] = claims(rf"Outcome \([\d-]+, (\d+) pairs, [^)]*\): ({NUMBER}), 95% interval "
                                 rf"\[({NUMBER}), ({NUMBER})\], Wilcoxon p = ({NUMBER})", model)
    assert pairs == published["pairs"]
    assert_all_read(claimed, difference, "docs/model.md's outcome of the primary test")


def test_the_hard_study_primary_test_bullets_are_its_runs():
    """What the primary test's section says of its pairs: how many favour each side, the medians, the VBRS
    runs that end high and those that end below 0.5 (with their draw rates), and the paired SD with the
    difference that 30 pairs detect at 80% power and alpha 0.05 (normal approximation)."""
    from scipy.stats import norm

    text = flat(page_section(PRIMARY_HEADING))
    win = {group: finals(HARD)[group] | finals(RESULTS / "hard-primary")[group] for group in ("vbrs", CONTROL)}
    draw = finals(HARD, "draw_rate")["vbrs"] | finals(RESULTS / "hard-primary", "draw_rate")["vbrs"]
    seeds = sorted(win[CONTROL])
    differences = np.array([win["vbrs"][s] - win[CONTROL][s] for s in seeds])
    [(ahead, behind, tied)] = claims(r"(\d+) of the 30 pairs favour `vbrs`, (\d+) the control and (\d+) tie", text)
    assert (int(ahead), int(behind), int(tied)) == (sum(differences > 0), sum(differences < 0), sum(differences == 0))
    [medians] = claims(rf"medians are further apart than the means \(({NUMBER}) against ({NUMBER})\)", text)
    assert_all_read(medians, (np.median(list(win["vbrs"].values())), np.median(list(win[CONTROL].values()))), "medians")
    [(high, bound)] = claims(rf"\((\d+) of 30 at ({NUMBER}) or above\)", text)
    assert int(high) == sum(v >= float(bound) for v in win["vbrs"].values())
    assert float(bound) in [round(v, 3) for v in win["vbrs"].values()], "the bound is a run's"
    [(low, listed, lowest, highest, draw_low, draw_high, control_low)] = claims(
        rf"while (\d+) end below 0.5 \(seeds ([\d, and]+), at ({NUMBER})-({NUMBER}), each drawing "
        rf"({NUMBER})-({NUMBER}) of its final games\), against (\d+) of the control's", text)
    below = sorted(s for s in seeds if win["vbrs"][s] < 0.5)
    assert int(low) == len(below) and [int(x) for x in re.findall(r"\d+", listed)] == below
    assert_all_read((lowest, highest), (min(win["vbrs"][s] for s in below), max(win["vbrs"][s] for s in below)),
                    "the low runs' final win rates")
    assert_all_read((draw_low, draw_high), (min(draw[s] for s in below), max(draw[s] for s in below)),
                    "the low runs' final draw rates")
    assert int(control_low) == sum(win[CONTROL][s] < 0.5 for s in seeds)
    [(sd, detectable)] = claims(rf"paired SD is ({NUMBER}), so 30 seeds detect at 80% power a difference of about "
                                rf"({NUMBER})", text)
    paired_sd = float(np.std(differences, ddof=1))
    assert_reads(sd, paired_sd, "the paired SD")
    assert_reads(detectable, (norm.ppf(0.975) + norm.ppf(0.8)) * paired_sd / len(seeds) ** 0.5,
                 "the detectable difference")


def test_the_paper_study_verdicts_are_its_runs():
    win = finals(RESULTS / "paper")
    difference = paired(win["vbrs"], win[BASELINE])
    seeds = sorted(win[BASELINE])
    p = stats.paired_test([win["vbrs"][s] for s in seeds], [win[BASELINE][s] for s in seeds]).p_value
    readme, page = verdicts("paper.md")
    [interval] = claims(rf"Dynamic VBRS against PPO {INTERVAL}", readme)
    assert_all_read(interval, difference, "vbrs against ppo")
    [(ppo,)] = claims(rf"PPO already wins ({NUMBER}) of its final games", readme)
    assert_reads(ppo, mean(win[BASELINE]), "ppo's final win rate")
    for text in (page, flat(README.read_text().split("\n## ", 1)[0])):
        [(bound, vbrs, ppo, claimed_p, low, high)] = claims(
            rf"no better than PPO by more than ({NUMBER}) \(final win rates ({NUMBER}) against ({NUMBER}), "
            rf"p = ({NUMBER}); the seed-paired difference's 95% interval is \[({NUMBER}), ({NUMBER})\]\)", text)
        assert_all_read((vbrs, ppo, claimed_p, low, high),
                        (mean(win["vbrs"]), mean(win[BASELINE]), p, *difference[1:]), "the paper study's verdict")
        assert bound == high.lstrip("+"), "the bound is the interval's upper end"


def test_the_misalignment_verdicts_are_its_runs():
    """At x5 and x25: PPO's and VBRS's final win rates, VBRS's seed-paired difference with its interval and
    p; PPO's at x1, the paper study's runs over the same 6,000 episodes."""
    x5, x25 = (finals(RESULTS / "misalignment" / scale) for scale in ("x5", "x25"))
    x1 = mean(finals_upto(RESULTS / "paper", BASELINE, 6000))
    readme, page = verdicts("misalignment.md")
    [(ppo, baseline)] = claims(rf"final win rate ({NUMBER}), from ({NUMBER})\)", readme)
    assert_all_read((ppo, baseline), (mean(x5[BASELINE]), x1), "ppo at x5 and x1")
    [(*at_x5, d25, low25, high25)] = claims(rf"`vbrs` {INTERVAL} against PPO at x5, {INTERVAL} at x25", readme)
    assert_all_read(at_x5, paired(x5["vbrs"], x5[BASELINE]), "vbrs against ppo at x5")
    assert_all_read((d25, low25, high25), paired(x25["vbrs"], x25[BASELINE]), "vbrs against ppo at x25")
    seeds = sorted(x5[BASELINE])
    p = stats.paired_test([x5["vbrs"][s] for s in seeds], [x5[BASELINE][s] for s in seeds]).p_value
    [claimed] = claims(rf"falls from ({NUMBER}) to ({NUMBER}) and VBRS's is ({NUMBER}) \(seed-paired difference "
                       rf"({NUMBER}), Wilcoxon p = ({NUMBER})", page)
    assert_all_read(claimed, (x1, mean(x5[BASELINE]), mean(x5["vbrs"]), paired(x5["vbrs"], x5[BASELINE])[0], p),
                    "the misalignment page's verdict")
    [claimed] = claims(rf"at x25 both have given up winning \(({NUMBER}) and ({NUMBER})\)", page)
    assert_all_read(claimed, (mean(x25[BASELINE]), mean(x25["vbrs"])), "x25's final win rates")


def test_the_precision_verdicts_are_its_runs():
    fp32, bf16 = (finals(RESULTS / "precision" / precision) for precision in ("fp32", "bf16"))
    for text in verdicts("precision.md"):
        quoted = claims(rf"`([^`]+)` {INTERVAL}", text)
        assert sorted(group for group, *_ in quoted) == sorted(fp32)
        for group, *interval in quoted:
            assert_all_read(interval, paired(bf16[group], fp32[group]), (group, "bf16 - fp32"))


def test_the_bf16_paths_verdicts_are_their_runs():
    """Pooled over every (group, seed) pair: the mean difference of final win rate, fp32 path - native."""
    native, fp32 = (finals(RESULTS / "bf16-paths" / path) for path in ("native", "fp32"))
    differences = [fp32[group][seed] - native[group][seed] for group in native for seed in sorted(native[group])]
    pooled = (float(np.mean(differences)), *stats.t_interval(differences))
    readme, page = verdicts("bf16-paths.md")
    [claimed] = claims(rf"pooled over (\d+) pairs: {INTERVAL}\)", readme)
    [(mean_claim, low, high, pairs)] = claims(
        rf"pooled mean difference of ({NUMBER}), 95% CI \[({NUMBER}), ({NUMBER})\] over (\d+) pairs", page)
    for count, *interval in (claimed, (pairs, mean_claim, low, high)):
        assert int(count) == len(differences)
        assert_all_read(interval, pooled, "the bf16 paths, pooled")


def test_the_teams_pilot_table_and_verdict_are_its_runs():
    """The README's pilot table (each method's seeds, mean final win rate and 95% t interval) and the
    seed-paired difference that the README and docs/teams.md quote, with its Wilcoxon p."""
    pilot = finals(RESULTS / "teams-pilot")
    readme = page_section("## Team duels", README)
    rows = by_method(table(readme, "method"))
    assert sorted(rows) == sorted(pilot)
    for method, by_seed in pilot.items():
        row = rows[method]
        assert int(row["seeds"]) == len(by_seed)
        assert_reads(row["final win rate"], mean(by_seed), (method, "mean"))
        assert_all_read(matched(rf"\[({NUMBER}), ({NUMBER})\]", row["95% t-interval"]),
                        stats.t_interval(list(by_seed.values())), (method, "interval"))
    seeds = sorted(pilot["ppo"])
    p = stats.paired_test([pilot["vbrs"][s] for s in seeds], [pilot["ppo"][s] for s in seeds]).p_value
    for text in (flat(readme), flat(page_section("## Training a team", ROOT / "docs" / "teams.md"))):
        [(*difference, claimed_p)] = claims(rf"`vbrs` - `ppo`, seed-paired: {INTERVAL} \(Wilcoxon p = ({NUMBER})",
                                            text)
        assert_all_read(difference, paired(pilot["vbrs"], pilot["ppo"]), "the pilot's vbrs - ppo")
        assert_reads(claimed_p, p, "the pilot's p")
