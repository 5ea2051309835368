"""The reproduction check (bench/reproduce.py): its comparison finds one changed bit and ignores the wall
clock; published ppo and vbrs seed-0 runs retrain bit for bit for 300 episodes on the CPU kind that made them
(slow); one commit trained twice compares equal (slow)."""

from __future__ import annotations

import dataclasses
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agents.run.provenance import append_segment, segment

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reproduce", ROOT / "bench" / "reproduce.py")
assert _spec is not None and _spec.loader is not None
reproduce = importlib.util.module_from_spec(_spec)
sys.modules["reproduce"] = reproduce  # its dataclass looks its module up there
_spec.loader.exec_module(reproduce)

PUBLISHED = ROOT / "results" / "paper"
# the paper study's CPU was never recorded; the hard study's runs since d0f9d4f record theirs
SEED_ZEROS = [ROOT / "results" / study / group / "seed00" for study, group in
              [("paper", "ppo"), ("paper", "vbrs"), ("hard", "ppo-rerun"), ("hard", "vbrs")]]


def _csv(path: Path, rows: list[str]) -> Path:
    path.write_text("iteration,critic_loss,wall_s\n" + "".join(row + "\n" for row in rows))
    return path


def test_compare_csv_finds_one_changed_bit_and_ignores_the_wall_clock(tmp_path):
    reference = _csv(tmp_path / "ref.csv", ["1,0.21474961936473846,3.2", "2,0.038013678044080734,6.1", "3,0.5,9.0"])
    same = _csv(tmp_path / "same.csv", ["1,0.21474961936473846,4.0", "2,0.038013678044080734,8.8"])
    assert reproduce.compare_csv(same, reference).equal
    one_ulp = _csv(tmp_path / "ulp.csv", ["1,0.21474961936473846,3.2", "2,0.03801367804408074,6.1"])
    found = reproduce.compare_csv(one_ulp, reference)
    assert not found.equal and "row 2, column critic_loss" in found.first_difference
    longer = _csv(tmp_path / "long.csv", ["1,0.21474961936473846,3.2"] * 4)
    assert "fewer than" in reproduce.compare_csv(longer, reference).first_difference
    assert "no rows" in reproduce.compare_csv(_csv(tmp_path / "empty.csv", []), reference).first_difference


def test_cpu_kind_mismatch_follows_the_provenance(tmp_path):
    assert "no provenance.toml" in reproduce.cpu_kind_mismatch(tmp_path)
    append_segment(tmp_path, segment(0, 0, 1, "fp32"))
    assert reproduce.cpu_kind_mismatch(tmp_path) == ""
    other = tmp_path / "other"
    other.mkdir()
    append_segment(other, dataclasses.replace(segment(0, 0, 1, "fp32"), cpu_family="no such family"))
    assert "trained on" in reproduce.cpu_kind_mismatch(other)
    assert "not recorded" in reproduce.cpu_kind_mismatch(PUBLISHED / "ppo" / "seed00")


@pytest.mark.slow
@pytest.mark.parametrize("run_dir", SEED_ZEROS, ids=lambda path: f"{path.parts[-3]}/{path.parts[-2]}")
def test_published_run_retrains_bit_for_bit(run_dir, tmp_path):
    mismatch = reproduce.cpu_kind_mismatch(run_dir)
    if mismatch:
        pytest.skip(f"its bits are only expected on the CPU kind that trained it: {mismatch}")
    [(_, _, comparisons)] = reproduce.check_published([run_dir], 300, tmp_path)
    assert all(c.equal for c in comparisons), [c.first_difference for c in comparisons]


@pytest.mark.slow
def test_one_commit_against_itself_is_equal(tmp_path):
    if shutil.which("git") is None or subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"],
                                                     capture_output=True).returncode != 0:
        pytest.skip("needs a git checkout of this repository")
    [(method, comparisons)] = reproduce.check_commits("HEAD", "HEAD", ["vbrs"], "stationary", 0, 30, None, tmp_path)
    assert method == "vbrs" and all(c.equal and c.rows > 0 for c in comparisons)
