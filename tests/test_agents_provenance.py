"""agents/run/provenance.py: every run says where and how it trained, a segment per start or resume."""

from __future__ import annotations

import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from test_agents_cohort import Killed, config, records, spec  # noqa: F401 (config: the tiny-run fixture)

from agents.cohort import Cohort
from agents.run import provenance
from agents.run.rundir import PROVENANCE_FILE, RunDir
from agents.stacked import BF16_PATH_ENV
from agents.train import train_cohort


def test_a_cohort_records_its_machine_path_and_size(config, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.setenv(BF16_PATH_ENV, "fp32")
    hp, cfg = config.train, config.method_config("ppo")
    outs = [tmp_path / f"run{s}" for s in (0, 1)]
    train_cohort(records([spec("ppo", s) for s in (0, 1)], hp, cfg), outs, quiet=True)
    train_cohort(records([spec("ppo", 2)], hp.replace(precision="bf16"), cfg), [tmp_path / "bf16"], quiet=True)
    for out in outs:
        (entry,) = tomllib.loads((out / PROVENANCE_FILE).read_text())["segment"]
        assert entry["from_iteration"] == entry["from_episode"] == 0 and entry["cohort_size"] == 2
        assert entry["bf16_path"] == "none"
        assert entry["torch"] == torch.__version__ and entry["numpy"] == np.__version__
        assert set(entry["cpu_flags"]) <= set(provenance.CPU_FLAGS)
    (entry,) = RunDir(tmp_path / "bf16").read_provenance()
    assert entry.bf16_path == "fp32" and entry.cohort_size == 1


def test_a_resumed_run_adds_a_segment_and_a_fresh_start_clears_them(config, tmp_path):  # noqa: F811
    hp, cfg = config.train, config.method_config("ppo")
    out = tmp_path / "run"

    def kill(cohort: Cohort):
        if cohort.counters[0].iteration == 2:
            raise Killed

    with pytest.raises(Killed):
        train_cohort(records([spec("ppo", 0, episodes=40)], hp, cfg), [out], quiet=True, on_iteration=kill)
    train_cohort(records([spec("ppo", 0, episodes=40), spec("ppo", 1, episodes=40)], hp, cfg),
                 [out, tmp_path / "other"], quiet=True)
    first, second = RunDir(out).read_record().provenance
    assert first.from_iteration == 0 and first.cohort_size == 1
    assert second.from_iteration == 2 and second.cohort_size == 2
    done = records([spec("ppo", 0, episodes=40)], hp, cfg)
    train_cohort(done, [out], quiet=True)   # done: nothing trains, nothing added
    assert len(RunDir(out).read_provenance()) == 2
    (out / "checkpoint.pt").unlink()   # no checkpoint: the run starts anew
    train_cohort(records([spec("ppo", 0, episodes=40)], hp, cfg), [out], quiet=True)
    (fresh,) = RunDir(out).read_provenance()
    assert fresh.from_iteration == 0 and fresh.cohort_size == 1


def test_the_commit_is_the_checkouts_and_the_cpu_is_proc_cpuinfos():
    root = Path(provenance.__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        assert provenance.code_commit() == provenance.UNKNOWN
    else:
        assert provenance.code_commit().removesuffix("+dirty") == head
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.exists():
        pytest.skip("no /proc/cpuinfo")
    text = cpuinfo.read_text()
    cpu = provenance.cpu()
    assert f"model name\t: {cpu['model_name']}" in text and f"cpu family\t: {cpu['family']}" in text
    assert ("avx512_bf16" in cpu["flags"]) == torch.cpu._is_avx512_bf16_supported()
    assert ("amx_tile" in cpu["flags"]) == torch.cpu._is_amx_tile_supported()


def test_an_installed_copy_inside_someone_elses_repository_has_no_commit(tmp_path, monkeypatch):
    repo, site = tmp_path / "user-repo", tmp_path / "user-repo" / "venv" / "site-packages"
    site.mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "-c", "user.name=u", "-c", "user.email=u@x", "commit", "-q",
                    "--allow-empty", "-m", "theirs"], check=True)
    monkeypatch.setattr(provenance, "CODE", site.resolve())
    provenance.code_commit.cache_clear()
    try:
        assert provenance.code_commit() == provenance.UNKNOWN
    finally:
        provenance.code_commit.cache_clear()
