"""Where and how a run trained: ``provenance.toml`` beside its ``config.toml`` (agents/run/rundir.py).

A run's bits depend on more than its config: torch's kernels differ between CPUs (AMX, AVX512-BF16,
AVX2) and between versions, and a bf16 stack takes one of two paths (agents/stacked.py). A run
retrains bit for bit only where all of these match. Each time a process starts or resumes a run,
it appends one ``[[segment]]``: the iteration and episode it starts from, when, the code's commit, the torch and
numpy versions, the CPU (its model name, family and model numbers, and the flags that decide how
bf16 runs), the bf16 path (``"none"`` for an fp32 run) and the cohort size (runs trained together
in that process). A run resumed elsewhere says so in its second segment. Runs published before
this file existed carry one segment backfilled from git (``published_in``: the commit that added
their files; ``published``: its date), with "unknown" for what nobody recorded.
"""

from __future__ import annotations

import datetime
import platform
import subprocess
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.run.record import UNKNOWN, Segment
from agents.run.rundir import RunDir
from agents.run.storage import atomic_write
from agents.stacked import bf16_path

CPU_FLAGS = ("amx_tile", "avx512_bf16", "avx512f", "avx2")   # those that decide a bf16 run's kernels
CODE = Path(__file__).resolve().parents[2]   # the checkout the trainer runs from (agents/run/ is two below it)


@cache
def code_commit() -> str:
    """The checkout's commit, with ``+dirty`` if a tracked Python file differs from it; "unknown"
    where the code is not a checkout of its own (an installed wheel, even inside a user's repository)."""
    try:
        top = subprocess.run(["git", "-C", str(CODE), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, check=True).stdout.strip()
        if Path(top).resolve() != CODE:
            return UNKNOWN
        head = subprocess.run(["git", "-C", str(CODE), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        changed = subprocess.run(["git", "-C", str(CODE), "diff", "--quiet", "HEAD", "--", "*.py"],
                                 capture_output=True).returncode != 0
    except (OSError, subprocess.CalledProcessError):
        return UNKNOWN
    return head + ("+dirty" if changed else "")


@cache
def cpu() -> dict[str, Any]:
    """The CPU as /proc/cpuinfo names it: model name, family and model numbers (which tell apart CPUs
    that share a name, such as AMD's "AMD EPYC"), and which of :data:`CPU_FLAGS` it has."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {"model_name": platform.processor() or UNKNOWN, "family": UNKNOWN, "model": UNKNOWN, "flags": []}
    first = dict(line.split(":", 1) for line in text.split("\n\n")[0].splitlines() if ":" in line)
    fields = {key.strip(): value.strip() for key, value in first.items()}
    flags = set(fields.get("flags", "").split())
    return {"model_name": fields.get("model name", UNKNOWN), "family": fields.get("cpu family", UNKNOWN),
            "model": fields.get("model", UNKNOWN), "flags": [f for f in CPU_FLAGS if f in flags]}


def segment(from_iteration: int, from_episode: int, cohort_size: int, precision: str) -> Segment:
    """This process's entry for a run it starts (or resumes) after ``from_iteration`` updates and
    ``from_episode`` episodes."""
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return Segment(from_iteration, from_episode, started=started, commit=code_commit(), torch=torch.__version__,
                   numpy=np.__version__, cpu=cpu()["model_name"], cpu_family=cpu()["family"],
                   cpu_model=cpu()["model"], cpu_flags=tuple(cpu()["flags"]),
                   bf16_path=bf16_path() if precision == "bf16" else "none", cohort_size=cohort_size)


def append_segment(run_dir: str | Path, entry: Segment) -> None:
    """Add one segment to the run's provenance.toml (RunDir.read_provenance reads it), the file written whole
    (a kill leaves the old one)."""
    run = RunDir(run_dir)
    text = "# Where and how this run trained, a segment per start or resume (agents/run/provenance.py)\n"
    text += "".join("\n[[segment]]\n" + seg.to_toml() for seg in (*run.read_provenance(), entry))
    atomic_write(run.provenance_path, text.encode())
