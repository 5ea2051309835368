"""Published numbers never drift from their data: every study committed under results/ is reported
again from its committed CSVs, and its tables must read exactly as the committed REPORT.md's."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from study.report import write_report

RESULTS = Path(__file__).resolve().parent.parent / "results"
STUDIES = sorted(p.parent for p in RESULTS.glob("**/study.toml") if (p.parent / "REPORT.md").exists())
TABLES = ("## Table 2", "## Table 3", "## Aggregate view", "## Table 4")


def section(text: str, heading: str) -> str:
    return heading + text.split(heading, 1)[1].split("\n## ", 1)[0]


@pytest.mark.parametrize("study", STUDIES, ids=[str(s.relative_to(RESULTS)) for s in STUDIES])
def test_committed_tables_regenerate_from_committed_csvs(study, tmp_path):
    copy = tmp_path / "study"
    shutil.copytree(study, copy, ignore=shutil.ignore_patterns("*.png", "REPORT.md"))
    write_report(copy)
    committed, regenerated = (study / "REPORT.md").read_text(), (copy / "REPORT.md").read_text()
    for heading in TABLES:
        assert section(regenerated, heading) == section(committed, heading), heading


def test_there_are_published_studies_to_check():
    assert STUDIES, "results/ holds no study with a REPORT.md"


HARDENING = sorted(p.parent for p in RESULTS.glob("hard/opponent/*/rounds.csv"))


@pytest.mark.parametrize("arm", HARDENING, ids=[p.name for p in HARDENING])
def test_the_hardening_rounds_agree_with_their_exploiters_evaluations(arm):
    """rounds.csv's exploitability proxy is the mean over a round's exploiters of each one's final win
    rate (the mean of its last 10 evaluation points), read from their committed eval.csv (round 1's
    from the runs that ``hardening.toml`` names, where they were given with ``--exploiters``)."""
    import csv
    import tomllib

    import numpy as np

    with (arm / "rounds.csv").open(newline="") as fh:
        rounds = [row for row in csv.DictReader(fh) if row["exploiters"]]
    given = tomllib.loads((arm / "hardening.toml").read_text()).get("exploiters_from", [])
    assert rounds
    for row in rounds:
        runs = sorted((arm / f"harden_{int(row['round']):02d}" / "exploiters").glob("seed*/eval.csv"))
        if row["round"] == "1" and given:
            runs = [RESULTS.parent / run / "eval.csv" for run in given]
        assert len(runs) == int(row["exploiters"])
        finals = []
        for path in runs:
            with path.open(newline="") as fh:
                finals.append(np.mean([float(r["win_rate"]) for r in list(csv.DictReader(fh))[-10:]]))
        assert float(row["exploiter_win_rate"]) == pytest.approx(np.mean(finals), abs=1e-12)
        assert float(row["exploiter_win_min"]) == pytest.approx(min(finals), abs=1e-12)


MIXTURES = sorted(RESULTS.glob("hard/opponent/**/mixture.pt"))


@pytest.mark.parametrize("path", MIXTURES, ids=[str(p.relative_to(RESULTS)) for p in MIXTURES])
def test_a_published_mixture_holds_the_files_it_names(path):
    """A mixture's members are the committed files it names (their weights), with uniform probabilities."""
    import numpy as np

    from agents.networks import weights_digest
    from league.policy import MixturePolicy, load_opponent_policy, load_policy

    mixture = load_opponent_policy(path)
    assert isinstance(mixture, MixturePolicy)
    assert [weights_digest(m.actor) for m in mixture.members] == [
        weights_digest(load_policy(RESULTS.parent / name).actor) for name in mixture.info["members"]]
    np.testing.assert_array_equal(mixture.weights, np.full(len(mixture.members), 1 / len(mixture.members)))


CROSSPLAYS = sorted(RESULTS.glob("**/crossplay/CROSSPLAY.md"))


@pytest.mark.parametrize("path", CROSSPLAYS, ids=[str(p.relative_to(RESULTS)) for p in CROSSPLAYS])
def test_a_published_crossplay_is_its_csv_and_the_command_it_names(path, tmp_path, monkeypatch):
    """The command CROSSPLAY.md names, given the committed crossplay.csv, plays no game (every row's games
    are those of a run and field member of that command) and writes the committed CROSSPLAY.md again."""
    import re
    import shlex

    from study.crossplay import CSV_FILE, crossplay

    committed = path.read_text()
    command = shlex.split(re.search(r"Written by `(duel2d-league crossplay [^`]*)`", committed).group(1))
    args = {"--episodes": int, "--seed": int}
    field = command[command.index("--field") + 1:command.index("--episodes")] if "--field" in command else []
    out = tmp_path / "crossplay"
    out.mkdir()
    shutil.copy(path.parent / CSV_FILE, out / CSV_FILE)
    monkeypatch.chdir(RESULTS.parent)        # where the sweep ran: the runs' opponent files are found from there
    result = crossplay(command[2], field, out=out, scripted="--no-scripted" not in command,
                       **{key[2:]: kind(command[command.index(key) + 1]) for key, kind in args.items()})
    assert result["reused"] == len(result["rows"])
    assert (out / CSV_FILE).read_bytes() == (path.parent / CSV_FILE).read_bytes()
    assert result["text"] == committed
