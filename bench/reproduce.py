"""The reproduction check: retrain published runs, or one run at two commits, and compare the CSVs bit for bit.

Run::

    python bench/reproduce.py published results/paper/ppo/seed00 results/paper/vbrs/seed00 --episodes 300
    python bench/reproduce.py commits HEAD~1 HEAD --methods ppo vbrs --episodes 300

``published`` retrains each run directory from its own ``config.toml`` (method, seed, opponent and
every hyperparameter) for ``--episodes`` episodes in a scratch directory, and compares the rows of
its ``train.csv`` and ``eval.csv`` with the first rows of the committed ones. A run's bits depend on
the CPU kind that trained it (docs/precision.md): where this machine is not the kind that the run's
``provenance.toml`` records, the check still runs but says so, since a difference is then expected.

``commits`` trains the same runs at two commits of this repository (each extracted with
``git archive``) on this machine, two at a time, and compares them: the check to run after any change
to training code, which must change no bit of a run.

Cells are compared as the text the CSVs hold (Python's shortest round-trip form of each float), so
equal text is equal bits; only the wall-clock column ``wall_s`` is left out. Exit status 0 when every
pair is equal, 1 when any differs.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.run.provenance import cpu  # noqa: E402
from agents.run.rundir import RunDir  # noqa: E402
from agents.stacked import bf16_path  # noqa: E402

CSVS = ("train.csv", "eval.csv")
WALL_CLOCK = {"wall_s"}


@dataclass(frozen=True)
class Comparison:
    """One CSV of a retrained run set against its reference: equal, or where they first differ."""

    name: str
    rows: int
    first_difference: str = ""

    @property
    def equal(self) -> bool:
        return not self.first_difference


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as f:
        header, *rows = list(csv.reader(f))
    return header, rows


def compare_csv(retrained: Path, reference: Path) -> Comparison:
    """Compare every row of ``retrained`` with the same row of ``reference`` (which may go on further),
    every column but the wall clock's."""
    header, rows = _rows(retrained)
    ref_header, ref_rows = _rows(reference)
    if header != ref_header:
        return Comparison(retrained.name, len(rows), f"columns differ: {header} against {ref_header}")
    if not rows:
        return Comparison(retrained.name, 0, "the retrained run wrote no rows")
    if len(ref_rows) < len(rows):
        return Comparison(retrained.name, len(rows), f"the reference has {len(ref_rows)} rows, fewer than the "
                                                     f"{len(rows)} retrained")
    kept = [i for i, column in enumerate(header) if column not in WALL_CLOCK]
    for n, (row, ref) in enumerate(zip(rows, ref_rows), start=1):
        for i in kept:
            if row[i] != ref[i]:
                return Comparison(retrained.name, len(rows), f"row {n}, column {header[i]}: {row[i]} against {ref[i]}")
    return Comparison(retrained.name, len(rows))


def cpu_kind_mismatch(run_dir: Path) -> str:
    """Why this machine is not the CPU kind (model, family, flags, bf16 path) that trained ``run_dir``; ''
    where it is. A run trained in several segments needs every one of them on this kind."""
    segments = RunDir(run_dir).read_provenance()
    if not segments:
        return f"{run_dir} has no provenance.toml"
    here = cpu()
    for seg in segments:
        if seg.cpu == "unknown":
            return f"{run_dir}: the CPU that trained it was not recorded"
        flags = seg.cpu_flags or ()
        recorded = (seg.cpu, str(seg.cpu_family), str(seg.cpu_model), sorted(flags))
        if recorded != (here["model_name"], str(here["family"]), str(here["model"]), sorted(here["flags"])):
            return (f"{run_dir} trained on {seg.cpu} (family {seg.cpu_family}, model {seg.cpu_model}, "
                    f"{', '.join(flags) or 'no listed flags'}); this is "
                    f"{here['model_name']} (family {here['family']}, model {here['model']}, "
                    f"{', '.join(here['flags']) or 'no listed flags'})")
        if seg.bf16_path not in ("none", bf16_path()):
            return f"{run_dir} ran the {seg.bf16_path} bf16 path; this machine runs {bf16_path()}"
    return ""


def train_command(code: Path, method: str, opponent: str, seed: int, episodes: int, out: Path,
                  config: Path | None) -> list[str]:
    """The ``train-ego`` command line that trains one run with the code in ``code``."""
    command = [sys.executable, "-m", "study.cli", "train-ego", "--method", method, "--opponent", opponent,
               "--seed", str(seed), "--episodes", str(episodes), "--out", str(out), "--quiet"]
    return command + (["--config", str(config)] if config is not None else [])


def run_all(jobs: Sequence[tuple[Path, list[str]]], parallel: int = 2) -> None:
    """Run ``(code, command)`` jobs, ``parallel`` at a time, each with ``code`` first on the path and as its
    working directory; a failure raises with the job's output."""
    pending = list(jobs)
    while pending:
        batch, pending = pending[:parallel], pending[parallel:]
        started = [(command, subprocess.Popen(command, cwd=code, env={**os.environ, "PYTHONPATH": str(code)},
                                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
                   for code, command in batch]
        for command, process in started:
            output, _ = process.communicate()
            if process.returncode != 0:
                raise RuntimeError(f"{' '.join(command)} failed ({process.returncode}):\n{output}")


def check_published(run_dirs: Sequence[Path], episodes: int, work: Path) -> list[tuple[Path, str, list[Comparison]]]:
    """Retrain each published run for ``episodes`` episodes into ``work``; per run, its CPU-kind mismatch
    ('' where none) and the comparison of each CSV with the committed one."""
    jobs, outs = [], []
    for i, run_dir in enumerate(run_dirs):
        config = run_dir / "config.toml"
        spec = tomllib.loads(config.read_text())["run"]
        out = work / f"run{i}"
        opponent = spec["opponent"]
        if opponent.endswith(".pt") and not Path(opponent).is_absolute():
            opponent = str(ROOT / opponent)
        jobs.append((ROOT, train_command(ROOT, spec["method"], opponent, spec["seed"], episodes, out, config)))
        outs.append(out)
    run_all(jobs)
    return [(run_dir, cpu_kind_mismatch(run_dir), [compare_csv(out / name, run_dir / name) for name in CSVS])
            for run_dir, out in zip(run_dirs, outs)]


def extract(commit: str, into: Path) -> Path:
    """The tree of ``commit`` of this repository, written into ``into``."""
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def check_commits(old: str, new: str, methods: Sequence[str], opponent: str, seed: int, episodes: int,
                  config: Path | None, work: Path) -> list[tuple[str, list[Comparison]]]:
    """Train each method at ``old`` and at ``new``; per method, the comparison of each CSV."""
    codes = {name: extract(commit, work / name) for name, commit in (("old", old), ("new", new))}
    jobs = [(code, train_command(code, method, opponent, seed, episodes, work / f"{name}-{method}", config))
            for method in methods for name, code in codes.items()]
    run_all(jobs)
    return [(method, [compare_csv(work / f"new-{method}" / name, work / f"old-{method}" / name) for name in CSVS])
            for method in methods]


def _show(label: str, comparisons: list[Comparison]) -> bool:
    for c in comparisons:
        print(f"{label} {c.name}: " + (f"equal ({c.rows} rows)" if c.equal else f"DIFFERS at {c.first_difference}"))
    return all(c.equal for c in comparisons)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    published = sub.add_parser("published", help="retrain published runs and compare with their committed CSVs")
    published.add_argument("runs", nargs="+", type=Path, help="run directories (each with config.toml)")
    commits = sub.add_parser("commits", help="train the same runs at two commits and compare")
    commits.add_argument("old")
    commits.add_argument("new")
    commits.add_argument("--methods", nargs="+", default=["ppo", "vbrs"])
    commits.add_argument("--opponent", default=str(ROOT / "results/hard/opponent/opponent.pt"),
                         help="what train-ego's --opponent takes (default: the hard study's opponent)")
    commits.add_argument("--seed", type=int, default=0)
    commits.add_argument("--config", type=Path, help="train-ego's --config (default: the built-in values)")
    for mode in (published, commits):
        mode.add_argument("--episodes", type=int, default=300)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    print(f"this CPU: {cpu()['model_name']} (family {cpu()['family']}, model {cpu()['model']}, "
          f"{', '.join(cpu()['flags'])}), bf16 path {bf16_path()}")
    with tempfile.TemporaryDirectory(prefix="reproduce-") as scratch:
        equal = True
        if args.mode == "published":
            missing = [str(run) for run in args.runs if not (run / "config.toml").is_file()]
            if missing:
                parser.error(f"not a run directory (no config.toml): {', '.join(missing)}")
            for run_dir, mismatch, comparisons in check_published(args.runs, args.episodes, Path(scratch)):
                if mismatch:
                    print(f"{run_dir}: not this CPU kind, so its bits may differ: {mismatch}")
                equal &= _show(str(run_dir), comparisons)
        else:
            for method, comparisons in check_commits(args.old, args.new, args.methods, args.opponent, args.seed,
                                                     args.episodes, args.config, Path(scratch)):
                equal &= _show(f"{method} {args.old} -> {args.new}", comparisons)
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
