"""Ego training: one learner in seat a against a frozen opponent in seat b (docs/model.md §2, §4).

An iteration collects 16 x 256 steps on a DuelVectorEnv, runs the evaluations that the
rollout's finished episodes call for, then updates the learner. ``train_ego`` writes,
into ``out``:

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
- ``checkpoint.pt``: written atomically (tmp file + os.replace) after every iteration;
  its content is checksummed and checked on load (agents/rundir.py);
  it holds the learner (networks, optimisers, method state), the torch generator, the
  torch and numpy global RNG states, the env and opponent states, the counters and how
  many CSV rows were written. Rerunning the same command resumes from it and gives
  the same files as an uninterrupted run; a different config is refused.

The run holds the directory's lock (``.run.lock``) while it writes: a second writer of the
same ``out`` is refused. Runs use ``torch.set_num_threads(torch_threads)`` (1 by default): for 128-unit layers one
thread is faster than several on this machine, and results are then reproducible.
"""

from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from agents.config import TrainConfig, differing_keys
from agents.methods import RunSpec, make_learner, resolved_toml
from agents.networks import ActorPolicy
from agents.progress import Progress
from agents.rollout import Policy, RolloutCollector
from agents.rundir import CsvLog, RunDir, RunDirError, atomic_write, load_checkpoint, save_checkpoint, writable_dir
from duel2d import DuelVectorEnv
from duel2d.config import TomlConfig
from duel2d.match import play_episodes
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy

CHECKPOINT_VERSION = 1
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


def shaping_beta(learner) -> float:
    """The ``beta`` column of eval.csv and train.csv: VBRS's coefficient, 0 for a method without one."""
    return float(getattr(learner, "beta", 0.0))


# --- evaluation ------------------------------------------------------------------------

def evaluate(actor: torch.nn.Module, make_opponent: Callable[[int], Policy], index: int, hp: TrainConfig,
             duel_config: DuelConfig | None = None, seat: str = "a") -> dict[str, float]:
    """Evaluation ``index`` (docs/model.md §4): one episode in each of ``eval_episodes`` seeded arenas.

    Rates and ``j_hat`` are the learner's, in its ``seat``; rewards are zero-sum (docs/model.md §1.5),
    so seat b's return is minus seat a's.
    """
    n = hp.eval_episodes
    ego = ActorPolicy(actor, deterministic=hp.eval_deterministic, seed=derive_seed(hp.eval_seed, index, 2))
    opponent = make_opponent(derive_seed(hp.eval_seed, index, 1))
    seats = (ego, opponent) if seat == "a" else (opponent, ego)
    result = play_episodes(*seats, n, seed=hp.eval_seed + n * index, config=duel_config, gamma=hp.gamma)
    j_hat = float(result.discounted_return.mean())
    if seat == "a":
        wins, losses = result.win_rate, result.loss_rate
    else:
        wins, losses, j_hat = result.loss_rate, result.win_rate, -j_hat
    return {"win_rate": wins, "loss_rate": losses, "draw_rate": result.draw_rate, "j_hat": j_hat}


# --- the trainer -----------------------------------------------------------------------

class Trainer:
    """The learner, its training arenas and opponent, and the counters of one run."""

    def __init__(self, run: RunSpec, hp: TrainConfig, method_cfg: TomlConfig | None,
                 make_opponent: Callable[[int], Policy] | None = None, duel_config: DuelConfig | None = None):
        self.run, self.hp, self.duel_config = run, hp, duel_config
        self.make_opponent = make_opponent or opponent_factory(run.opponent, duel_config)
        torch.manual_seed(run.seed)  # network initialisation
        self.generator = torch.Generator().manual_seed(derive_seed(run.seed, 2))  # actions, minibatches
        self.learner = make_learner(run.method, hp, method_cfg, self.generator, duel_config)
        env = DuelVectorEnv(hp.num_envs, duel_config, seed=run.seed * hp.num_envs)
        self.collector = RolloutCollector(env, self.make_opponent(derive_seed(run.seed, 1)), hp.num_steps,
                                          seat="ab".index(run.seat))
        self.iteration = 0
        self.episodes = 0
        self.env_steps = 0
        self.next_eval = 0      # the episode count of the next evaluation, whose index is next_eval // eval_every

    @property
    def finished(self) -> bool:
        return self.episodes >= self.run.episodes

    def iterate(self) -> tuple[dict[str, float] | None, list[dict[str, float]]]:
        """Collect a rollout, evaluate where it crossed a multiple of ``eval_every``, update.

        Returns the update's statistics (None for the last rollout, after which the run
        is over and no update is made) and the evaluation rows (without ``wall_s``).
        """
        hp = self.hp
        batch = self.collector.collect(self.learner.actor, self.generator)
        cumulative = self.episodes + np.cumsum(batch.episodes_per_step)
        evals = []
        while self.next_eval <= min(cumulative[-1], self.run.episodes):
            if self.next_eval <= self.episodes:  # reached before this rollout (episode 0)
                steps = self.env_steps
            else:
                steps = self.env_steps + (int(np.searchsorted(cumulative, self.next_eval)) + 1) * hp.num_envs
            row = {"episode": self.next_eval, "env_steps": steps}
            index = self.next_eval // hp.eval_every
            row.update(evaluate(self.learner.actor, self.make_opponent, index, hp, self.duel_config, self.run.seat))
            row["beta"] = shaping_beta(self.learner)
            evals.append(row)
            self.next_eval += hp.eval_every
        self.episodes = int(cumulative[-1])
        self.env_steps += batch.num_steps
        if self.finished:
            return None, evals
        stats = self.learner.update(batch)
        self.iteration += 1
        row = {"iteration": self.iteration, "episodes": self.episodes, "env_steps": self.env_steps,
               "beta": shaping_beta(self.learner), **stats}
        outcomes = batch.outcomes
        row["train_win_rate"] = float(np.mean(outcomes == 1)) if len(outcomes) else math.nan
        row["episode_length"] = float(np.mean(batch.lengths)) if len(batch.lengths) else math.nan
        return row, evals

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "generator": self.generator.get_state(),
                "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(),
                "collector": self.collector.state_dict(),
                "counters": {"iteration": self.iteration, "episodes": self.episodes, "env_steps": self.env_steps,
                             "next_eval": self.next_eval}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["numpy_rng"])
        self.collector.load_state_dict(state["collector"])
        for name, value in state["counters"].items():
            setattr(self, name, value)


# --- the run ---------------------------------------------------------------------------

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


def check_resumable(run_dir: RunDir, config_text: str) -> bool:
    """Whether ``run_dir`` holds a run to resume; TrainError if it holds a different one."""
    if not run_dir.config_path.exists():
        return False
    differences = differing_keys(run_dir.read_config(), tomllib.loads(config_text))
    if differences:
        raise TrainError(f"{run_dir.path} holds a run with a different config; refusing to resume. Differences: "
                         + "; ".join(differences) + ". Use another --out, or delete it to start over.")
    return run_dir.checkpoint_path.exists()


def train_ego(run: RunSpec, hp: TrainConfig, method_cfg: TomlConfig | None, out: str | Path, *,
              quiet: bool = False, tensorboard: str | None = None,
              make_opponent: Callable[[int], Policy] | None = None,
              on_iteration: Callable[[Trainer], None] | None = None, duel_config: DuelConfig | None = None,
              init_learner: dict[str, Any] | None = None, label: str | None = None) -> Trainer:
    """Train (or resume) one run into ``out``; see the module docstring for the files.

    ``on_iteration(trainer)`` is called after each iteration's checkpoint (tests use it to
    stop a run part-way, as a kill would). ``init_learner`` (a learner ``state_dict``)
    warm-starts a fresh run, as the league's stages do; a resumed run ignores it.
    ``label`` names the run on the progress bar.
    """
    writer = tensorboard_writer(tensorboard)
    try:
        run_dir = RunDir(writable_dir(out))
    except RunDirError as err:
        raise TrainError(str(err)) from None
    with run_dir.lock():
        out = run_dir.path
        config_text = resolved_toml(run, hp, method_cfg)
        resume = check_resumable(run_dir, config_text)
        torch.set_num_threads(hp.torch_threads)
        trainer = Trainer(run, hp, method_cfg, make_opponent, duel_config)
        eval_log, train_log = CsvLog(run_dir.eval_path), CsvLog(run_dir.train_path)
        wall_before, last_win = 0.0, math.nan
        if resume:
            state = load_checkpoint(run_dir.checkpoint_path, weights_only=False)
            if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
                raise TrainError(f"{run_dir.checkpoint_path} is not a checkpoint of this version; delete {out} to "
                                 f"start over")
            trainer.load_state_dict(state["trainer"])
            eval_log.keep(state["eval_rows"])
            train_log.keep(state["train_rows"])
            wall_before, last_win = state["wall_s"], state["last_win_rate"]
            if state["done"]:
                return trainer
        else:
            if init_learner is not None:
                trainer.learner.load_state_dict(init_learner)
            for log in (eval_log, train_log):
                log.keep(0)
            atomic_write(run_dir.config_path, config_text.encode())
        progress = Progress(run.episodes, label or f"{run.method} vs {run.opponent} s{run.seed}", quiet)
        start = time.perf_counter()
        try:
            while True:
                train_row, eval_rows = trainer.iterate()
                wall = wall_before + time.perf_counter() - start
                for row in eval_rows:
                    row["wall_s"] = wall
                    eval_log.append(row)
                    last_win = row["win_rate"]
                if train_row is not None:
                    train_row["wall_s"] = wall
                    train_log.append(train_row)
                if writer is not None:
                    _write_scalars(writer, train_row, eval_rows, trainer.env_steps)
                save_checkpoint(run_dir.checkpoint_path, {
                    "version": CHECKPOINT_VERSION, "config": config_text, "trainer": trainer.state_dict(),
                    "eval_rows": eval_log.rows, "train_rows": train_log.rows, "wall_s": wall,
                    "last_win_rate": last_win, "done": trainer.finished})
                progress.show(trainer.episodes, trainer.env_steps, last_win, shaping_beta(trainer.learner))
                if on_iteration is not None:
                    on_iteration(trainer)
                if trainer.finished:
                    return trainer
        finally:
            progress.close()
            if writer is not None:
                writer.close()


def _write_scalars(writer, train_row: dict | None, eval_rows: list[dict], env_steps: int) -> None:
    if train_row is not None:
        for key, value in train_row.items():
            if key not in ("iteration", "env_steps"):
                writer.add_scalar(f"train/{key}", value, env_steps)
    for row in eval_rows:
        for key in ("win_rate", "loss_rate", "draw_rate", "j_hat", "beta"):
            writer.add_scalar(f"eval/{key}", row[key], row["env_steps"])
        writer.add_scalar("eval/win_rate_by_episode", row["win_rate"], row["episode"])
