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
