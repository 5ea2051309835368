"""Ego training: learners in seat a against a frozen opponent in seat b (docs/model.md §2, §4).

A cohort trains the runs of one method and config (seeds) as one computation
(:class:`Cohort`, below; its learner stacks the runs' networks, agents/learner.py); ``train-ego``
is a cohort of one. An iteration collects 16 x 256 steps of each run (one DuelVectorEnv holds
every run's arenas, seeded as the run's own), runs the evaluations that each run's finished episodes call for (all
of the iteration's in one batch), then updates every run that is not over. Each run
writes, into its ``out``, exactly what it would write trained alone:

- ``config.toml``: the resolved config (shared keys, ``[run]``, the method's table);
- ``eval.csv``: one row per evaluation point. An evaluation runs each time the count of
  finished training episodes reaches a multiple of ``eval_every`` (50), at episode 0
  too (the untrained policy); its ``episode`` column is that multiple and ``env_steps``
  the training steps taken when it was reached. The policy only changes between
  rollouts, so evaluating after the rollout gives what evaluating at that step would.
  ``eval_episodes`` (50) episodes, one in each arena of a separate DuelVectorEnv whose
  seeds are fixed per evaluation index j = episode / 50 (arena i: ``eval_seed + 50 j + i``,
  the same for every method and seed), against a fresh opponent with a sampling seed
  fixed per j; nothing of it enters learning. The
  ego samples its actions as in training, with a seed fixed per j, so that ``j_hat``
  estimates J(pi) of the policy being trained (``eval_deterministic = true`` plays the
  mean action instead, the greedy policy). Columns: win, loss and draw rates, ``j_hat`` = the mean
  discounted return sum_t gamma^t r_t under the preset reward r, and the ``beta`` of
  the last update (0 for methods without one);
- ``train.csv``: one row per update (losses, entropy, approx KL, clip fraction, each
  critic's explained variance, beta, the main critic's TD loss and its EMA, ...);
- ``actor.pt``: the final actor of a finished run, weights only (agents/rundir.py);
- ``checkpoint.pt``: written atomically (tmp file + os.replace) after every iteration;
  its content is checksummed and checked on load (agents/rundir.py);
  it holds the run's learner state (networks, optimisers, method state, in single-run
  layouts), its torch generator, its arenas and opponent, its counters and how many CSV
  rows were written. Rerunning the same command resumes from it, in any cohort, and
  gives the same files as an uninterrupted run; a different config is refused, and so is
  another opponent (``[run] opponent_sha256``, the sha256 of the weights it loaded), but a
  larger ``episodes`` extends the run: a finished run's checkpoint also holds the state
  before its last rollout, which ended the run without an update that a longer run makes;
- ``error.txt``: why a run failed (a non-finite loss); the others of its cohort go on.

The run holds the directory's lock (``.run.lock``) while it writes: a second writer of the
same ``out`` is refused. Runs use ``torch.set_num_threads(torch_threads)`` (1 by default): for 128-unit layers one
thread is faster than several on this machine, and results are then reproducible.
"""

from __future__ import annotations

import math
import time
import tomllib
import traceback
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.config import TrainConfig
from agents.methods import RunSpec, make_learner, resolved_toml
from agents.networks import Actor, ActorPolicy, weights_digest
from agents.progress import Progress
from agents.rollout import Policy, PolicyBlocks, RolloutCollector
from agents.rundir import (
    CsvLog,
    RunDir,
    RunDirError,
    atomic_write,
    load_checkpoint,
    resume_differences,
    save_actor,
    save_checkpoint,
    writable_dir,
)
from duel2d import ACT_DIM, OBS_DIM, DuelVectorEnv
from duel2d.match import MatchResult, play_episodes
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy
from tomlconfig import TomlConfig

CHECKPOINT_VERSION = 3  # 3: a run's arenas as arrays (2: as a pickled env of its own; 1: the single-run trainer's)
OpponentLoader = Callable[[Path, int], Policy]  # (opponent file, sampling seed) -> policy


class TrainError(ValueError):
    """A request that cannot run (bad opponent, a resume that does not match); exit code 2."""


def derive_seed(*key: int) -> int:
    """An independent 32-bit seed for a stream named by integers (numpy's SeedSequence)."""
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0])


# --- opponents -------------------------------------------------------------------------

def opponent_factory(spec: str, duel_config: DuelConfig | None = None,
                     load_file: OpponentLoader | None = None) -> Callable[[int], Policy]:
    """``seed -> policy`` for a scripted name (duel2d.scripted) or, with ``load_file``, an opponent file.

    Opponent files belong to the layer above (league.policy); its caller passes their loader
    in. A missing file, or one ``load_file`` refuses, is a :class:`TrainError` now, before
    anything is written.
    """
    if spec in SCRIPTED:
        return lambda seed: make_policy(spec, seed, duel_config)
    path = Path(spec)
    if load_file is None:
        raise TrainError(f"opponent {spec!r}: not a scripted opponent ({', '.join(SCRIPTED)})")
    if not path.exists():
        raise TrainError(f"opponent {spec!r}: no such file (scripted opponents: {', '.join(SCRIPTED)})")

    def load(seed: int) -> Policy:
        try:
            return load_file(path, seed)
        except ValueError as err:  # the loader's refusal names the file and the reason
            raise TrainError(str(err)) from None

    load(0)
    return load


def opponent_identity(make_opponent: Callable[[int], Policy]) -> str:
    """What ``[run] opponent_sha256`` records: the sha256 of the opponent network's weights, or ""
    for an opponent without one (a scripted policy)."""
    actor = getattr(make_opponent(0), "actor", None)
    return weights_digest(actor) if isinstance(actor, torch.nn.Module) else ""


# --- evaluation ------------------------------------------------------------------------

def evaluate(actor: torch.nn.Module, make_opponent: Callable[[int], Policy], index: int, hp: TrainConfig,
             duel_config: DuelConfig | None = None, seat: str = "a") -> dict[str, float]:
    """Evaluation ``index`` (docs/model.md §4) of ``actor``: see :func:`evaluate_together`."""
    return evaluate_together([(actor, index)], make_opponent, hp, duel_config, seat)[0]


def evaluate_together(requests: list[tuple[torch.nn.Module, int]], make_opponent: Callable[[int], Policy],
                      hp: TrainConfig, duel_config: DuelConfig | None = None, seat: str = "a"
                      ) -> list[dict[str, float]]:
    """Evaluations ``(actor, index)`` (docs/model.md §4), played in one batch, each exactly as alone.

    Evaluation ``index`` plays one episode in each of ``eval_episodes`` arenas seeded
    ``eval_seed + eval_episodes * index + i``, against a fresh opponent whose sampling seed is
    fixed per index; the ego samples with a seed fixed per index too (or plays its mean
    action, ``eval_deterministic``). One env holds every evaluation's arenas, and copies of
    one opponent network act in one forward (agents.rollout.PolicyBlocks). Rates and
    ``j_hat`` are the learner's, in its ``seat``; rewards are zero-sum (docs/model.md §1.5),
    so seat b's return is minus seat a's.
    """
    n = hp.eval_episodes
    egos = PolicyBlocks([ActorPolicy(actor, deterministic=hp.eval_deterministic,
                                     seed=derive_seed(hp.eval_seed, index, 2)) for actor, index in requests], n)
    opponents = PolicyBlocks([make_opponent(derive_seed(hp.eval_seed, index, 1)) for _, index in requests], n)
    seeds = [hp.eval_seed + n * index + i for _, index in requests for i in range(n)]
    seats = (egos, opponents) if seat == "a" else (opponents, egos)
    played = play_episodes(*seats, len(seeds), seed=seeds, config=duel_config, gamma=hp.gamma)
    rows = []
    for j in range(len(requests)):
        block = slice(j * n, (j + 1) * n)
        result = MatchResult(played.outcome[block], played.length[block], played.discounted_return[block])
        j_hat = float(result.discounted_return.mean())
        if seat == "a":
            wins, losses = result.win_rate, result.loss_rate
        else:
            wins, losses, j_hat = result.loss_rate, result.win_rate, -j_hat
        rows.append({"win_rate": wins, "loss_rate": losses, "draw_rate": result.draw_rate, "j_hat": j_hat})
    return rows


# --- the cohort ------------------------------------------------------------------------

@dataclass
class Counters:
    """Where one run stands."""

    iteration: int = 0
    episodes: int = 0
    env_steps: int = 0
    next_eval: int = 0      # the episode count of the next evaluation, whose index is next_eval // eval_every


LOSSES = ("pg_loss", "critic_loss", "main_critic_loss", "rnd_loss")  # a run whose loss is not finite has failed


class Cohort:
    """R runs of one method and config trained as one computation: the learner (stacked
    networks), each run's arenas, opponent, generator and counters.

    Run r draws only from its own generator (actions, minibatches) and arenas, and its
    networks compute its rows alone, so its numbers are those it gets trained alone. All
    runs must stand at the same iteration (Adam's step count is shared).
    """

    def __init__(self, runs: list[RunSpec], hp: TrainConfig, method_cfg: TomlConfig | None,
                 make_opponent: Callable[[int], Policy] | None = None, duel_config: DuelConfig | None = None):
        if len({(run.method, run.seat) for run in runs}) != 1:
            raise ValueError("a cohort trains runs of one method in one seat")
        self.runs, self.hp, self.duel_config = runs, hp, duel_config
        self.make_opponent = make_opponent or opponent_factory(runs[0].opponent, duel_config)
        self.generators = [torch.Generator().manual_seed(derive_seed(run.seed, 2)) for run in runs]
        self.learner = make_learner(runs[0].method, hp, method_cfg, [run.seed for run in runs], self.generators,
                                    duel_config)
        # run r's arenas are seeded as if it trained alone: seed * num_envs + i
        env = DuelVectorEnv(len(runs) * hp.num_envs, duel_config,
                            seed=[run.seed * hp.num_envs + i for run in runs for i in range(hp.num_envs)])
        opponents = [self.make_opponent(derive_seed(run.seed, 1)) for run in runs]
        self.collector = RolloutCollector(env, opponents, hp.num_steps, seat="ab".index(runs[0].seat))
        self.counters = [Counters() for _ in runs]
        self.errors: list[str | None] = [None] * len(runs)

    def finished(self, r: int) -> bool:
        return self.counters[r].episodes >= self.runs[r].episodes

    def active(self) -> np.ndarray:
        """(R,) bool: the runs still training (not finished, not failed)."""
        return np.array([not self.finished(r) and self.errors[r] is None for r in range(len(self.runs))])

    def betas(self) -> torch.Tensor:
        """The ``beta`` column of eval.csv and train.csv per run: VBRS's coefficient, 0 for a method without one."""
        return getattr(self.learner, "beta", torch.zeros(len(self.runs)))

    def actor(self, r: int) -> Actor:
        """Run r's actor as a plain network (for evaluation and opponent files)."""
        return self.learner.actor.export(r)

    def iterate(self) -> list[tuple[dict[str, float] | None, list[dict[str, float]]]]:
        """Collect a rollout of every active run, evaluate where each crossed a multiple of
        ``eval_every``, then update the runs that are not over.

        Returns, per run, the update's statistics (None where no update was made: the run's
        last rollout, or a run no longer active) and its evaluation rows (without ``wall_s``).
        """
        active = self.active()
        batch = self.collector.collect(self.learner.actor, self.generators, active)
        results: list[tuple[dict[str, float] | None, list[dict[str, float]]]] = [(None, []) for _ in self.runs]
        due = {r: self._evaluation_points(r, batch) for r in np.flatnonzero(active)}
        requests = [(r, row) for r, rows in due.items() for row in rows]
        if requests:
            actors = {r: self.actor(r) for r, rows in due.items() if rows}
            scores = evaluate_together([(actors[r], row["episode"] // self.hp.eval_every) for r, row in requests],
                                       self.make_opponent, self.hp, self.duel_config, self.runs[0].seat)
            beta = self.betas()
            for (r, row), score in zip(requests, scores):
                row.update(score)
                row["beta"] = float(beta[r])
        for r, rows in due.items():
            results[r] = (None, rows)
        updating = self.active()
        if not updating.any():
            return results
        self.learner.active = torch.from_numpy(updating)
        stats = self.learner.update(batch)
        beta = self.betas()
        for r in np.flatnonzero(updating):
            counters = self.counters[r]
            counters.iteration += 1
            row = {"iteration": counters.iteration, "episodes": counters.episodes, "env_steps": counters.env_steps,
                   "beta": float(beta[r]), **{k: float(v[r]) for k, v in stats.items()}}
            outcomes, lengths = batch.outcomes[r], batch.lengths[r]
            row["train_win_rate"] = float(np.mean(outcomes == 1)) if len(outcomes) else math.nan
            row["episode_length"] = float(np.mean(lengths)) if len(lengths) else math.nan
            bad = [k for k in LOSSES if k in row and not math.isfinite(row[k])]
            if bad:
                self.errors[r] = f"non-finite {', '.join(bad)} at iteration {counters.iteration}"
                row = None
            results[r] = (row, results[r][1])
        return results

    def _evaluation_points(self, r: int, batch) -> list[dict[str, float]]:
        """Run r's evaluation points that its rollout reached (``episode`` and ``env_steps``), and
        its counters moved past the rollout."""
        hp, run, counters = self.hp, self.runs[r], self.counters[r]
        cumulative = counters.episodes + np.cumsum(batch.episodes_per_step[r])
        rows = []
        while counters.next_eval <= min(cumulative[-1], run.episodes):
            if counters.next_eval <= counters.episodes:  # reached before this rollout (episode 0)
                steps = counters.env_steps
            else:
                steps = counters.env_steps + (int(np.searchsorted(cumulative, counters.next_eval)) + 1) * hp.num_envs
            rows.append({"episode": counters.next_eval, "env_steps": steps})
            counters.next_eval += hp.eval_every
        counters.episodes = int(cumulative[-1])
        counters.env_steps += batch.num_steps
        return rows

    def run_state(self, r: int) -> dict[str, Any]:
        """Everything run r needs to go on exactly, in any cohort."""
        return {"learner": self.learner.run_state(r), "generator": self.generators[r].get_state(),
                "collector": self.collector.run_state(r), "counters": asdict(self.counters[r])}

    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        self.learner.load_run_state(r, state["learner"])
        self.generators[r].set_state(state["generator"])
        self.collector.load_run_state(r, state["collector"])
        self.counters[r] = Counters(**state["counters"])


# --- the runs' files ---------------------------------------------------------------------

def tensorboard_writer(logdir: str | None):
    """A SummaryWriter for ``logdir``, or None; TrainError when tensorboard is not installed."""
    if logdir is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise TrainError("--tensorboard needs the tensorboard package: pip install 'duel2d-league[tensorboard]'"
                         ) from None
    return SummaryWriter(logdir)


def check_resumable(run_dir: RunDir, config_text: str) -> str:
    """What ``run_dir`` holds for a run of ``config_text``: "new" (nothing to resume), "resume", or
    "extend" (the same run, stored with fewer episodes: a run's first N episodes do not depend on
    its length); TrainError if it holds a different run."""
    if not run_dir.config_path.exists():
        return "new"
    stored, requested = run_dir.read_config(), tomllib.loads(config_text)
    differences, extends = resume_differences(stored, requested)
    stored_opponent = stored.get("run", {}).get("opponent_sha256")
    requested_opponent = requested.get("run", {}).get("opponent_sha256")
    if stored_opponent is not None and stored_opponent != requested_opponent:
        raise TrainError(f"{run_dir.path} trained against another opponent (weights sha256 "
                         f"{stored_opponent[:12] or 'none: a scripted one'}, now "
                         f"{str(requested_opponent)[:12] or 'none: a scripted one'}); refusing to resume. "
                         f"Use another --out, or delete it to start over.")
    if differences:
        raise TrainError(f"{run_dir.path} holds a run with a different config; refusing to resume. Differences: "
                         + "; ".join(differences) + ". Use another --out, or delete it to start over.")
    if not run_dir.checkpoint_path.exists():
        return "new"
    return "extend" if extends else "resume"


@dataclass
class TrainedRun:
    """What a run ended with: its status, counters, actor and learner state (a warm start's input)."""

    run: RunSpec
    out: Path
    status: str                  # "done" or "failed"
    counters: Counters
    learner_state: dict[str, Any] | None
    actor: Actor | None
    error: str | None = None

    @property
    def episodes(self) -> int:
        return self.counters.episodes

    @property
    def env_steps(self) -> int:
        return self.counters.env_steps


class RunFiles:
    """One run's directory while a cohort trains it: its CSV logs, checkpoint, final actor and wall time."""

    def __init__(self, run: RunSpec, hp: TrainConfig, method_cfg: TomlConfig | None, out: str | Path,
                 duel_config: DuelConfig | None):
        self.run, self.hp, self.dir = run, hp, RunDir(out)
        self.config_text = resolved_toml(run, hp, method_cfg, duel_config)
        self.eval_log, self.train_log = CsvLog(self.dir.eval_path), CsvLog(self.dir.train_path)
        self.wall_before, self.last_win = 0.0, math.nan
        self.state: dict[str, Any] | None = None   # the checkpoint's run state, when resuming
        self.done = False
        self.saved: dict[str, Any] = self._point()  # where the last checkpoint stands

    def _point(self) -> dict[str, Any]:
        """Where the run stands now, as a checkpoint records it."""
        return {"run": self.state, "eval_rows": self.eval_log.rows, "train_rows": self.train_log.rows,
                "wall_s": self.wall_before, "last_win_rate": self.last_win}

    def _go_to(self, point: dict[str, Any]) -> None:
        self.eval_log.keep(point["eval_rows"])
        self.train_log.keep(point["train_rows"])
        self.state, self.wall_before, self.last_win = point["run"], point["wall_s"], point["last_win_rate"]
        self.saved = point

    def open(self) -> None:
        """Resume from the checkpoint (CSV rows cut to those it knows), extend a finished run from the
        point before its last rollout, or start the files anew."""
        how = check_resumable(self.dir, self.config_text)
        if how == "new":
            for log in (self.eval_log, self.train_log):
                log.keep(0)
            atomic_write(self.dir.config_path, self.config_text.encode())
            return
        saved = load_checkpoint(self.dir.checkpoint_path, weights_only=False)
        if not isinstance(saved, dict) or saved.get("version") != CHECKPOINT_VERSION:
            raise TrainError(f"{self.dir.checkpoint_path} is not a checkpoint of this version; delete "
                             f"{self.dir.path} to start over")
        self._go_to({k: saved[k] for k in ("run", "eval_rows", "train_rows", "wall_s", "last_win_rate")})
        self.done = saved["done"]
        if how == "extend":
            if self.done:  # its last rollout ended the run without an update: redo it under the new length
                if "before_last" not in saved:
                    raise TrainError(f"{self.dir.path} finished without the state an extension needs (an "
                                     f"older checkpoint); train it anew in another --out")
                self._go_to(saved["before_last"])
                self.done = False
            self.dir.actor_path.unlink(missing_ok=True)
            atomic_write(self.dir.config_path, self.config_text.encode())

    def record(self, train_row: dict | None, eval_rows: list[dict], wall: float, state: dict[str, Any],
               done: bool) -> None:
        """Append the iteration's rows, then checkpoint (rows first: a kill between the two redoes
        the iteration, which gives the same rows); a finished run also writes its final actor."""
        before = self.saved
        for row in eval_rows:
            row["wall_s"] = self.wall_before + wall
            self.eval_log.append(row)
            self.last_win = row["win_rate"]
        if train_row is not None:
            train_row["wall_s"] = self.wall_before + wall
            self.train_log.append(train_row)
        self.state, self.done = state, done
        self.saved = {**self._point(), "wall_s": self.wall_before + wall}
        checkpoint = {"version": CHECKPOINT_VERSION, "config": self.config_text, **self.saved, "done": done}
        if done:  # an extension goes on from before the last rollout, which a longer run would update on
            checkpoint["before_last"] = before
            save_actor(self.dir.actor_path, self.actor(), episodes=state["counters"]["episodes"])
        save_checkpoint(self.dir.checkpoint_path, checkpoint)

    def actor(self) -> Actor:
        hp = self.hp
        actor = Actor(OBS_DIM, ACT_DIM, hp.hidden_units, hp.hidden_layers, hp.log_std_min, hp.log_std_max)
        assert self.state is not None
        actor.load_state_dict(self.state["learner"]["components"]["actor"])
        return actor

    def result(self, error: str | None = None) -> TrainedRun:
        """The run as its last recorded state left it (a run that failed before any: no actor)."""
        status = "failed" if error else "done"
        if self.state is None:
            return TrainedRun(self.run, self.dir.path, status, Counters(), None, None, error)
        return TrainedRun(self.run, self.dir.path, status, Counters(**self.state["counters"]), self.state["learner"],
                          self.actor(), error)


def train_cohort(runs: list[RunSpec], hp: TrainConfig, method_cfg: TomlConfig | None, outs: list[str | Path], *,
                 quiet: bool = False, make_opponent: Callable[[int], Policy] | None = None,
                 on_iteration: Callable[[Cohort], None] | None = None, duel_config: DuelConfig | None = None,
                 init_learner: dict[str, Any] | None = None, label: str | None = None,
                 tensorboard: str | None = None, strict: bool = False) -> list[TrainedRun]:
    """Train (or resume) runs of one method and config together, run i into ``outs[i]`` (the files
    of the module docstring, exactly as each would get them alone).

    A run that fails (a non-finite loss) stops alone: its ``error.txt`` says why and the
    others go on. A run that cannot start (its directory busy, damaged or holding another
    config) is refused alone, or, with ``strict``, raises before anything trains. Runs resumed
    at different iterations (a kill between two runs' checkpoints) first catch up, the ones
    behind alone, so that the cohort steps together.
    ``on_iteration(cohort)`` is called after each iteration's checkpoints (tests use it to
    stop part-way, as a kill would); ``init_learner`` (one run's learner state) warm-starts
    fresh runs, as the league's stages do.
    """
    writer = tensorboard_writer(tensorboard)
    try:
        dirs = [writable_dir(out) for out in outs]
    except RunDirError as err:
        raise TrainError(str(err)) from None
    torch.set_num_threads(hp.torch_threads)
    make_opponent = make_opponent or opponent_factory(runs[0].opponent, duel_config)
    identity = opponent_identity(make_opponent)
    for run in runs:
        if run.opponent_sha256 not in ("", identity):
            raise TrainError(f"opponent {run.opponent!r}: its weights (sha256 {identity[:12]}) are not those the run "
                             f"was planned against ({run.opponent_sha256[:12]})")
    runs = [run.replace(opponent_sha256=identity) for run in runs]
    files = [RunFiles(run, hp, method_cfg, out, duel_config) for run, out in zip(runs, dirs)]
    errors: dict[int, str] = {}   # why a run stopped: refused at the start, or failed while training
    reports: dict[int, str] = {}  # error.txt of a refused run: the refusal's traceback
    with ExitStack() as locks:
        for i, f in enumerate(files):
            try:  # a run that cannot start (busy, damaged, of another config) is refused alone
                locks.enter_context(f.dir.lock())
                f.open()
            except (TrainError, RunDirError) as err:
                if strict:
                    raise
                errors[i] = f"{type(err).__name__}: {err}"
                reports[i] = "".join(traceback.format_exception(err))
        progress = Progress(sum(run.episodes for run in runs),
                            label or f"{runs[0].method} vs {runs[0].opponent} "
                                     + ",".join(f"s{run.seed}" for run in runs), quiet)
        try:
            while True:
                pending = [i for i, f in enumerate(files) if not f.done and i not in errors]
                if not pending:
                    break
                behind = min(files[i].state["counters"]["iteration"] if files[i].state else 0 for i in pending)
                group = [i for i in pending if (files[i].state["counters"]["iteration"] if files[i].state else 0)
                         == behind]
                catching_up = len(group) < len(pending)
                errors.update(_train_group([files[i] for i in group], group, hp, method_cfg, make_opponent,
                                           duel_config, init_learner, progress, writer, on_iteration,
                                           one_iteration=catching_up))
        finally:
            progress.close()
            if writer is not None:
                writer.close()
    for i, error in errors.items():
        files[i].dir.error_path.write_text(reports.get(i, error + "\n"))
    return [f.result(errors.get(i)) for i, f in enumerate(files)]


def _train_group(files: list[RunFiles], indices: list[int], hp: TrainConfig, method_cfg, make_opponent,
                 duel_config, init_learner, progress: Progress, writer, on_iteration, one_iteration: bool
                 ) -> dict[int, str]:
    """Train runs standing at one iteration as one cohort, to their ends (or one iteration); errors by index."""
    cohort = Cohort([f.run for f in files], hp, method_cfg, make_opponent, duel_config)
    for r, f in enumerate(files):
        if f.state is not None:
            cohort.load_run_state(r, f.state)
        elif init_learner is not None:
            cohort.learner.load_run_state(r, init_learner)
    start = time.perf_counter()
    errors: dict[int, str] = {}
    while cohort.active().any():
        was_active = cohort.active()
        results = cohort.iterate()
        wall = time.perf_counter() - start
        for r, (f, (train_row, eval_rows)) in enumerate(zip(files, results)):
            if cohort.errors[r] is not None:  # its state is not recorded: the checkpoint keeps the last sound one
                errors.setdefault(indices[r], f"{f.run.method} seed {f.run.seed}: {cohort.errors[r]}")
                continue
            if not was_active[r]:
                continue
            f.record(train_row, eval_rows, wall, cohort.run_state(r), cohort.finished(r))
            if writer is not None:
                _write_scalars(writer, train_row, eval_rows, cohort.counters[r].env_steps)
        betas = cohort.betas()
        progress.show(sum(c.episodes for c in cohort.counters), sum(c.env_steps for c in cohort.counters),
                      float(np.nanmean([f.last_win for f in files])) if any(np.isfinite(f.last_win) for f in files)
                      else math.nan, float(betas.mean()))
        if on_iteration is not None:
            on_iteration(cohort)
        if one_iteration:
            break
    for f in files:
        f.wall_before += time.perf_counter() - start
    return errors


def train_ego(run: RunSpec, hp: TrainConfig, method_cfg: TomlConfig | None, out: str | Path, *,
              quiet: bool = False, tensorboard: str | None = None,
              make_opponent: Callable[[int], Policy] | None = None,
              on_iteration: Callable[[Cohort], None] | None = None, duel_config: DuelConfig | None = None,
              init_learner: dict[str, Any] | None = None, label: str | None = None) -> TrainedRun:
    """Train (or resume) one run into ``out``: a cohort of one; see the module docstring for the files."""
    trained = train_cohort([run], hp, method_cfg, [out], quiet=quiet, make_opponent=make_opponent,
                           on_iteration=on_iteration, duel_config=duel_config, init_learner=init_learner,
                           label=label, tensorboard=tensorboard, strict=True)[0]
    if trained.error:
        raise TrainError(f"{out}: {trained.error}")
    return trained


def _write_scalars(writer, train_row: dict | None, eval_rows: list[dict], env_steps: int) -> None:
    if train_row is not None:
        for key, value in train_row.items():
            if key not in ("iteration", "env_steps"):
                writer.add_scalar(f"train/{key}", value, env_steps)
    for row in eval_rows:
        for key in ("win_rate", "loss_rate", "draw_rate", "j_hat", "beta"):
            writer.add_scalar(f"eval/{key}", row[key], row["env_steps"])
        writer.add_scalar("eval/win_rate_by_episode", row["win_rate"], row["episode"])
