"""``duel2d-league sweep``: the grid, study.toml, resuming a killed sweep, failing runs, progress.

The sweeps here train for real, at a tiny budget (4 arenas x 32 steps, one epoch, a 1 x 16
network, 4 evaluation episodes every 10 training episodes), so that each run takes seconds.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import torch

from agents.networks import Actor, weights_digest
from agents.run import progress as progress_module
from agents.run.checkpoint import Checkpoint
from agents.run.rundir import RunDir
from agents.run.rundir import RunStatus as RunState
from agents.run.storage import DamagedFileError
from duel2d.physics import DuelConfig
from league.policy import load_policy, save_policy
from study import execute as sweep
from study.cli import main
from study.cli.options import parse_seeds
from study.execute import RunResult, SweepProgress
from study.grid import SweepError, make_grid, merge_study, render_study

TINY = """num_envs = 4
num_steps = 32
epochs = 1
minibatch = 64
hidden_layers = 1
hidden_units = 16
eval_every = 10
eval_episodes = 4
"""
PAPER_GROUPS = ["ppo", "pbrs", "rnd", "vbrs-fixed", "vbrs", "bsrs", "vbrs-beta0.002", "vbrs-beta0.05"]


@pytest.fixture
def tiny_config(tmp_path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def sweep_command(out: Path, config: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "study.cli", "sweep", "--opponent", "stationary", "--out", str(out),
            "--config", str(config), *extra]


def run_sweep(command: list[str], timeout: float = 180) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env)


def checkpoint(run_dir: Path) -> Checkpoint | None:
    try:
        return RunDir(run_dir).read_checkpoint()
    except (FileNotFoundError, DamagedFileError):   # not written yet, or being replaced
        return None


def column(path: Path, name: str) -> list[float]:
    with path.open(newline="") as fh:
        return [float(row[name]) for row in csv.DictReader(fh)]


def lock_is_free(path: Path) -> bool:
    import fcntl
    with path.open("a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
        fcntl.flock(fh, fcntl.LOCK_UN)
        return True


# --- the grid ------------------------------------------------------------------------------

def test_paper_preset_is_six_methods_and_the_beta_max_sweep_at_ten_seeds():
    grid = make_grid("paper", opponent="stationary")
    assert grid.preset == "paper"                      # not "overridden": the command line changed nothing
    assert grid.groups == PAPER_GROUPS                 # beta_max 0.01 is the plain vbrs run, not a ninth group
    assert grid.seeds == list(range(10)) and grid.episodes == 20_000
    assert grid.beta_max == {"vbrs": 0.01, "vbrs-beta0.002": 0.002, "vbrs-beta0.05": 0.05}
    tasks = grid.tasks(Path("/study"))
    assert len(tasks) == 80
    by_name = {t.name: t for t in tasks}
    assert by_name["vbrs-beta0.002/seed03"].run.method == "vbrs"
    assert by_name["vbrs-beta0.002/seed03"].record.method_config.beta_max == 0.002
    assert by_name["vbrs/seed09"].record.method_config.beta_max == 0.01
    assert by_name["vbrs-fixed/seed00"].run.method == "vbrs-fixed"
    assert by_name["ppo/seed07"].out == "/study/ppo/seed07" and by_name["ppo/seed07"].run.seed == 7


def test_quick_preset_is_the_same_grid_smaller():
    quick, paper = make_grid("quick", opponent="stationary"), make_grid("paper", opponent="stationary")
    assert quick.groups == paper.groups
    assert len(quick.seeds) < len(paper.seeds) and quick.episodes < paper.episodes


def test_a_preset_completed_after_a_part_of_it_is_named_by_the_preset(tmp_path):
    (tmp_path / "study.toml").write_text(render_study(merge_study(
        tmp_path, make_grid("hard", methods=["ppo"], opponent="stationary"))))
    assert merge_study(tmp_path, make_grid("hard", opponent="stationary"))["preset"] == "hard"
    assert merge_study(tmp_path, make_grid("hard", methods=["ppo", "rnd"], opponent="stationary")
                       )["preset"] == "hard, overridden"
    assert merge_study(tmp_path, make_grid("hard", seeds=[0], opponent="stationary"))["preset"] == (
        "hard, overridden")                                      # seeds 1-9 of rnd etc. missing
    assert merge_study(tmp_path, make_grid("paper", opponent="stationary"))["preset"] == "mixed"


def test_overrides_and_the_beta_max_sweep_point_of_the_config(tmp_path):
    grid = make_grid("paper", methods=["ppo", "vbrs-beta0.01", "vbrs-beta0.05", "vbrs"], seeds=[3, 5],
                     episodes=40, opponent="chase")
    assert grid.groups == ["ppo", "vbrs", "vbrs-beta0.05"]       # vbrs-beta0.01 is vbrs
    assert grid.seeds == [3, 5] and grid.episodes == 40 and grid.preset == "paper, overridden"
    assert make_grid("paper", episodes=40, opponent="chase").preset == "paper, overridden"
    assert all(t.run.opponent == "chase" and t.run.episodes == 40 for t in grid.tasks(tmp_path))
    config = tmp_path / "beta.toml"
    config.write_text("[vbrs]\nbeta_max = 0.05\n")
    grid = make_grid("paper", opponent="stationary", config_path=str(config))
    assert grid.groups[-2:] == ["vbrs-beta0.002", "vbrs-beta0.01"]  # now 0.05 is the plain run
    assert grid.beta_max["vbrs"] == 0.05


def test_bad_requests_are_refused(tmp_path, capsys):
    with pytest.raises(SweepError, match="unknown method 'dqn'"):
        make_grid("paper", methods=["dqn"], opponent="stationary")
    with pytest.raises(SweepError, match="unknown method"):
        make_grid("paper", methods=["vbrs-betax"], opponent="stationary")
    out = tmp_path / "s"
    assert main(["sweep", "--opponent", "stationary", "--out", str(out), "--methods", "ppo,dqn"]) == 2
    assert "unknown method 'dqn'" in capsys.readouterr().err
    assert main(["sweep", "--opponent", str(tmp_path / "nope.pt"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file at all")
    assert main(["sweep", "--opponent", str(corrupt), "--out", str(out)]) == 2
    assert "error:" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("epochs = 0\n")
    assert main(["sweep", "--opponent", "stationary", "--out", str(out), "--config", str(bad)]) == 2
    assert "epochs" in capsys.readouterr().err
    assert not out.exists()                                          # nothing written for a refused request


def test_parse_seeds():
    assert parse_seeds("3") == [0, 1, 2]
    assert parse_seeds("0,4,7") == [0, 4, 7]
    assert parse_seeds("5,") == [5]
    assert parse_seeds("4294967295,0") == [0, 4294967295]
    for text in ("0", "x", "-1,2", ",", "1001", "4294967296,1"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_seeds(text)


@pytest.mark.parametrize("seeds, message", [
    ("1099511627776", "a seed count must be in [1, 1000], got 1099511627776"),
    ("4294967295", "a seed count must be in [1, 1000], got 4294967295 (the one seed 4294967295: write 4294967295,)"),
    ("4294967296,3", "a seed must be in [0, 4294967295] (32 bits), got 4294967296"),
])
def test_huge_seeds_are_refused_in_one_line(tmp_path, capsys, seeds, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "--methods", "ppo", "--seeds", seeds, "--episodes", "50", "--opponent", "stationary",
              "--out", str(tmp_path / "x"), "--dry-run"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1].endswith(message)


def test_dry_run_of_one_run_says_run_method_seed_and_names_the_opponent(tmp_path, capsys):
    torch.manual_seed(0)
    opponent = save_policy(tmp_path / "b.pt", Actor(28, 2, 16, 2), DuelConfig(), kind="opponent", stage=3,
                           iteration=1, episodes=1)
    assert main(["sweep", "--methods", "ppo", "--seeds", "1", "--episodes", "50", "--opponent", "stationary",
                 "--out", str(tmp_path / "x"), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "sweep: opponent stationary"
    assert lines[-1] == f"sweep: 1 run (1 method x 1 seed) -> {tmp_path / 'x'}"
    assert main(["sweep", "--methods", "ppo", "--seeds", "1", "--episodes", "50", "--opponent", str(opponent),
                 "--out", str(tmp_path / "y"), "--dry-run"]) == 0
    digest = weights_digest(load_policy(opponent, env_config=DuelConfig()).actor)
    assert capsys.readouterr().out.splitlines()[0] == f"sweep: opponent {opponent} (weights sha256 {digest})"


def test_dry_run_lists_every_run(tmp_path, capsys):
    assert main(["sweep", "--opponent", "stationary", "--out", str(tmp_path / "s"), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 82 and lines[-1].startswith("sweep: 80 runs (8 methods x 10 seeds)")
    assert lines[0] == "sweep: opponent stationary"
    assert "vbrs-beta0.05/seed09: vbrs, 20000 episodes, new" in lines


# --- progress --------------------------------------------------------------------------------

class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_and_its_estimate(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setattr(sys, "stderr", FakeTTY())
    progress = SweepProgress(total=4, skipped=1, slots=2, quiet=False)
    progress.show(running=2, remaining_episodes=300, runs_left=3)
    assert "sweep: 1/4 done (1 skipped) | 2 running | 0 failed" in sys.stderr.getvalue()
    assert "time left: after the first run" in sys.stderr.getvalue()
    progress.finished(RunResult("ppo/seed00", "done", wall_s=50.0, episodes=100), start_episodes=0)  # 0.5 s/episode
    progress.finished(RunResult("ppo/seed01", "failed", error="boom"), start_episodes=0)
    progress.show(running=1, remaining_episodes=200, runs_left=2)
    assert "3/4 done" not in sys.stderr.getvalue()
    assert "2/4 done (1 skipped) | 1 running | 1 failed" in sys.stderr.getvalue()
    assert "~0:00:50 left" in sys.stderr.getvalue()                  # 0.5 s x 200 episodes / 2 workers


@pytest.mark.parametrize("case", ["quiet", "ci", "not a tty"])
def test_progress_is_off(monkeypatch, case):
    stream = io.StringIO() if case == "not a tty" else FakeTTY()
    monkeypatch.setattr(sys, "stderr", stream)
    if case == "ci":
        monkeypatch.setenv("CI", "true")
    else:
        monkeypatch.delenv("CI", raising=False)
    progress = SweepProgress(total=2, skipped=0, slots=1, quiet=case == "quiet")
    progress.show(1, 10, 2)
    progress.close()
    assert stream.getvalue() == ""


def test_off_a_terminal_a_plain_line_every_log_interval(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    monkeypatch.setattr(progress_module, "LOG_INTERVAL_S", 0.0)
    progress = SweepProgress(total=2, skipped=0, slots=1, quiet=False)
    progress.show(1, 10, 2)
    progress.close()
    line, = sys.stderr.getvalue().splitlines()
    assert line.endswith("sweep: 0/2 done | 1 running | 0 failed | 0:00:00 elapsed | time left: after the first run")
    assert time.strptime(line[:19], "%Y-%m-%d %H:%M:%S")      # stamped, for a log read later


# --- the scheduler, with a fake backend ------------------------------------------------------

class FakeBackend:
    """Runs nothing; every handle finishes at once; ``dies`` names runs whose worker 'died'."""

    name = "fake"

    def __init__(self, slots: int, dies: set[str]):
        self.slots, self.dies, self.submitted, self.most = slots, dies, [], 0
        self.live: set[str] = set()

    def submit(self, cohort):
        assert len(cohort) == 1  # cohort_size=1 below
        task = cohort[0]
        self.submitted.append(task.name)
        self.live.add(task.name)
        self.most = max(self.most, len(self.live))
        self.tasks = getattr(self, "tasks", {}) | {task.name: task}
        return task.name

    def wait(self, handles, timeout):
        name = sorted(handles)[0]
        self.live.discard(name)
        if name in self.dies:
            return [(name, RuntimeError("worker process died"))]
        return [(name, [RunResult(name, "done", 1.0, self.tasks[name].run.episodes)])]

    def close(self, cancel=False, handles=()):
        pass


def test_scheduler_skips_done_runs_keeps_going_after_a_dead_worker(tmp_path):
    tasks = make_grid("paper", methods=["ppo", "vbrs"], seeds=[0, 1, 2], episodes=20,
                      opponent="stationary").tasks(tmp_path)
    states = {t.name: RunState("new") for t in tasks}
    states["ppo/seed01"] = RunState("done", 20)
    backend = FakeBackend(2, dies={"vbrs/seed00"})
    outcome = sweep.execute(tasks, backend, quiet=True, states=states, cohort_size=1)
    assert outcome.skipped == ["ppo/seed01"]
    assert "ppo/seed01" not in backend.submitted and len(backend.submitted) == 5
    assert backend.most <= 2
    assert [r.name for r in outcome.failed] == ["vbrs/seed00"]
    assert "worker died" in outcome.failed[0].error
    assert "worker process died" in (tmp_path / "vbrs" / "seed00" / "error.txt").read_text()
    assert sum(r.status == "done" for r in outcome.results.values()) == 4


def test_ray_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)   # import ray raises ImportError
    with pytest.raises(SweepError, match=r"pip install 'duel2d-league\[ray\]'"):
        sweep.RayBackend("auto", 2)


# --- real sweeps -------------------------------------------------------------------------

def test_killed_sweep_resumes_without_losing_or_repeating_a_run(tmp_path, tiny_config):
    out = tmp_path / "study"
    command = sweep_command(out, tiny_config, "--methods", "ppo,vbrs", "--seeds", "1", "--episodes", "30",
                            "--workers", "1")
    first, second = out / "ppo" / "seed00", out / "vbrs" / "seed00"
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    try:
        first_done = False
        while True:
            assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.communicate()}"
            assert time.monotonic() < deadline, "timed out waiting for the first run to finish"
            first_done = first_done or bool((saved := checkpoint(first)) and saved.done)
            state = checkpoint(second) if first_done else None
            if state is not None and not state.done and state.point.run and state.point.run.counters.episodes > 0:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)   # the sweep process only: its worker must not outlive it
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 20
    while not lock_is_free(second / ".run.lock"):          # the orphaned worker is stopped, not left writing
        assert time.monotonic() < deadline, "a worker of the killed sweep is still running"
        time.sleep(0.1)

    killed = checkpoint(second)
    assert killed is not None and not killed.done
    kept_rows = killed.point.train_rows
    kept_train = (second / "train.csv").read_text().splitlines()[:kept_rows + 1]
    first_mtime = (first / "checkpoint.pt").stat().st_mtime_ns
    first_eval = (first / "eval.csv").read_bytes()

    result = run_sweep(command)
    assert result.returncode == 0, result.stderr
    assert "2 runs in" in result.stdout and "1 trained, 1 skipped (already done), 0 failed" in result.stdout
    assert (first / "checkpoint.pt").stat().st_mtime_ns == first_mtime    # the finished run was not rerun
    assert (first / "eval.csv").read_bytes() == first_eval
    assert (done := checkpoint(second)) is not None and done.done
    for run in (first, second):
        assert column(run / "eval.csv", "episode") == [0, 10, 20, 30]        # each evaluation point once
        iterations = column(run / "train.csv", "iteration")
        assert iterations == list(range(1, len(iterations) + 1))            # no update lost or repeated
    # resumed, not restarted: the rows written before the kill are still there, byte for byte
    assert (second / "train.csv").read_text().splitlines()[:kept_rows + 1] == kept_train


def test_a_failing_run_is_reported_and_the_others_finish(tmp_path, tiny_config, capsys, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    out = tmp_path / "study"
    stale = out / "ppo" / "seed01"
    stale.mkdir(parents=True)
    (stale / "config.toml").write_text('[run]\nmethod = "ppo"\nseed = 1\nepisodes = 999\n')  # another run's dir
    command = sweep_command(out, tiny_config, "--methods", "ppo", "--seeds", "3", "--episodes", "10",
                            "--workers", "2")[3:]    # in this process: main(["sweep", ...])
    assert main(command) == 1
    captured = capsys.readouterr()
    assert "3 runs in" in captured.out and "2 trained, 0 skipped (already done), 1 failed" in captured.out
    assert "FAILED ppo/seed01: TrainError" in captured.err
    error = (stale / "error.txt").read_text()
    assert "Traceback" in error and "different config" in error
    for seed in (0, 2):
        assert column(out / "ppo" / f"seed{seed:02d}" / "eval.csv", "episode") == [0, 10]
    study = tomllib.loads((out / "study.toml").read_text())
    assert (study["methods"], study["seeds"], study["episodes"], study["opponent"]) == (
        ["ppo"], [0, 1, 2], 10, "stationary")
    assert study["hyperparameters"]["num_envs"] == 4

    done_mtime = (out / "ppo" / "seed00" / "checkpoint.pt").stat().st_mtime_ns
    shutil.rmtree(stale)
    assert main(command) == 0
    assert "1 trained, 2 skipped (already done), 0 failed" in capsys.readouterr().out
    assert not (stale / "error.txt").exists()
    assert column(stale / "eval.csv", "episode") == [0, 10]
    assert (out / "ppo" / "seed00" / "checkpoint.pt").stat().st_mtime_ns == done_mtime

    assert main(command[:-4] + ["--episodes", "5"]) == 2      # the same OUT, another grid (fewer episodes)
    assert "holds a study of another grid" in capsys.readouterr().err


@pytest.mark.slow
def test_ray_tasks_fill_the_same_layout(tmp_path):
    ray = pytest.importorskip("ray")
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    grid = make_grid("paper", methods=["ppo", "vbrs-beta0.05"], seeds=[0, 1], episodes=20, opponent="stationary",
                     config_path=str(config))
    tasks = grid.tasks(tmp_path / "study")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        backend = sweep.RayBackend("auto", None)
        assert backend.slots == 2 and not backend.owned
        outcome = sweep.execute(tasks, backend, quiet=True)
    finally:
        ray.shutdown()
    assert not outcome.failed and len(outcome.results) == 4
    for task in tasks:
        assert column(Path(task.out) / "eval.csv", "episode") == [0, 10, 20]
    assert (tmp_path / "study" / "vbrs-beta0.05" / "seed01" / "config.toml").read_text().count("beta_max = 0.05") == 1


def test_an_env_config_reaches_every_run_and_is_recorded(tmp_path, tiny_config, capsys):
    weights = tmp_path / "x5.toml"
    weights.write_text("k_ang = 0.1\nk_dist = 0.15\n")
    runs = {}
    for name, extra in (("plain", []), ("scaled", ["--env-config", str(weights)])):
        out = tmp_path / name
        assert main(["sweep", "--opponent", "stationary", "--config", str(tiny_config), "--methods", "ppo",
                     "--seeds", "1", "--episodes", "10", "--out", str(out), "--quiet", *extra]) == 0
        runs[name] = out / "ppo" / "seed00"
    scaled = tomllib.loads((runs["scaled"] / "config.toml").read_text())
    assert scaled["env"]["k_ang"] == 0.1 and scaled["env"]["k_dist"] == 0.15
    assert "env" not in tomllib.loads((runs["plain"] / "config.toml").read_text())
    assert tomllib.loads((tmp_path / "scaled" / "study.toml").read_text())["env"] == {"k_ang": 0.1, "k_dist": 0.15}
    assert column(runs["scaled"] / "train.csv", "reward_mean") != column(runs["plain"] / "train.csv", "reward_mean")
    # The same study directory refuses another arena.
    assert main(["sweep", "--opponent", "stationary", "--config", str(tiny_config), "--methods", "ppo",
                 "--seeds", "1", "--episodes", "10", "--out", str(tmp_path / "scaled"), "--quiet"]) == 2
    assert "env (stored" in capsys.readouterr().err


def test_the_paper_preset_trains_bf16_unless_told_otherwise(tmp_path):
    assert make_grid("paper", opponent="stationary").config.train.precision == "bf16"
    assert make_grid("quick", opponent="stationary").config.train.precision == "fp32"
    assert make_grid("paper", opponent="stationary", precision="fp32").config.train.precision == "fp32"
    explicit = tmp_path / "fp32.toml"
    explicit.write_text('precision = "fp32"\n')
    assert make_grid("paper", opponent="stationary", config_path=str(explicit)).config.train.precision == "fp32"


def test_the_last_line_hints_at_the_report_unless_the_caller_runs_it(tmp_path, capsys):
    from study.execute import RunResult, SweepOutcome
    from study.sweep import summarize
    outcome = SweepOutcome({"ppo/seed00": RunResult("ppo/seed00", "done", 1.0, 50)}, [], 1.0)
    assert summarize(outcome, 1, tmp_path) == 0
    assert capsys.readouterr().out.strip() == f"sweep: 1 run in 0:00:01: 1 trained, 0 skipped (already done), " \
                                              f"0 failed -> {tmp_path} (next: duel2d-league report {tmp_path})"
    assert summarize(outcome, 1, tmp_path, hint=False) == 0     # the quickstart, which runs the report itself
    assert "next:" not in capsys.readouterr().out


def test_an_ablation_group_sets_one_key_of_its_methods_table():
    grid = make_grid("hard", opponent="stationary")
    assert grid.groups == ["ppo", "pbrs", "rnd", "vbrs-fixed", "vbrs", "vbrs-l0=0.1", "vbrs-l0=0.03",
                           "vbrs-beta0=beta_max", "ppo-rerun"]
    assert (grid.seeds, grid.episodes, grid.config.train.precision) == (list(range(10)), 20_000, "bf16")
    tables = {t.group: t.record.method_config for t in grid.tasks(Path("/study"))}
    default = tables["vbrs"]
    assert tables["vbrs-l0=0.1"] == default.replace(l0=0.1)
    assert tables["vbrs-l0=0.03"] == default.replace(l0=0.03)
    assert tables["vbrs-beta0=beta_max"] == default.replace(beta0=default.beta_max)
    assert all(t.run.method == "vbrs" for t in grid.tasks(Path("/study")) if "=" in t.group)
    assert make_grid("paper", methods=["vbrs-l0=0.10"], opponent="stationary").groups == ["vbrs-l0=0.1"]
    for bad, why in (("vbrs-gamma=0.5", "has no key 'gamma'"), ("vbrs-l0=abc", "neither a number"),
                     ("ppo-l0=0.1", "it has no table"), ("vbrs-l0=-1", "out of range")):
        with pytest.raises(SweepError, match=why):
            make_grid("paper", methods=[bad], opponent="stationary")


def test_a_rerun_group_trains_its_method_again_unchanged_into_its_own_directory():
    grid = make_grid("hard", methods=["ppo", "ppo-rerun", "vbrs", "vbrs-rerun"], opponent="stationary")
    tasks = {t.name: t for t in grid.tasks(Path("/study"))}
    for method in ("ppo", "vbrs"):
        for seed in (0, 7):
            original, rerun = tasks[f"{method}/seed{seed:02d}"], tasks[f"{method}-rerun/seed{seed:02d}"]
            assert rerun.out == f"/study/{method}-rerun/seed{seed:02d}"
            assert (rerun.run, rerun.record.method_config, rerun.record.train) == (
                original.run, original.record.method_config, original.record.train)
    assert grid.beta_max == {"vbrs": 0.01, "vbrs-rerun": 0.01}
    with pytest.raises(SweepError, match="unknown"):
        make_grid("hard", methods=["nosuch-rerun"], opponent="stationary")


def test_a_longer_sweep_extends_a_finished_study_to_what_a_long_one_gives(tmp_path, tiny_config, capsys):
    def files(root):
        return {p.relative_to(root): [{k: v for k, v in row.items() if k != "wall_s"}
                                      for row in csv.DictReader(p.open(newline=""))]
                for p in sorted(root.glob("*/seed*/*.csv"))}
    short, long = tmp_path / "short", tmp_path / "long"
    base = ["--methods", "ppo,vbrs", "--seeds", "2", "--workers", "1", "--quiet"]
    assert main(sweep_command(short, tiny_config, *base, "--episodes", "10")[3:]) == 0
    assert main(sweep_command(long, tiny_config, *base, "--episodes", "20")[3:]) == 0
    capsys.readouterr()
    assert main(sweep_command(short, tiny_config, *base, "--episodes", "20", "--dry-run")[3:]) == 0
    assert "ppo/seed00: ppo, 20 episodes, resume at episode 10" in capsys.readouterr().out
    assert main(sweep_command(short, tiny_config, *base, "--episodes", "20")[3:]) == 0
    assert files(short) == files(long)
    assert tomllib.loads((short / "study.toml").read_text())["episodes"] == 20
    assert main(sweep_command(short, tiny_config, *base, "--episodes", "15")[3:]) == 2  # shorter: refused


LEAKY_WORKER = """
import multiprocessing, os
from concurrent.futures import ProcessPoolExecutor
from study.execute import _init_worker

def bar_then_killed():
    from tqdm import tqdm
    tqdm(disable=True).close()  # what a worker's (quiet) progress makes
    os._exit(1)                 # stopped as Ctrl-C stops a worker: no clean-up

if __name__ == "__main__":
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                             initargs=(os.getpid(),)) as pool:
        try:
            pool.submit(bar_then_killed).result()
        except Exception:
            pass
"""


def test_a_worker_stopped_hard_leaks_no_semaphore(tmp_path):
    """A sweep's Ctrl-C stops its workers without clean-up: nothing they made may be left for the
    resource tracker to warn of ("leaked semaphore objects") after the sweep's last line."""
    script = tmp_path / "leaky.py"
    script.write_text(LEAKY_WORKER)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert "leaked semaphore" not in done.stderr, done.stderr
