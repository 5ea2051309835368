"""The cohort: R runs of one method and config trained as one computation, an iteration at a time.

A :class:`Cohort` holds the learner (its networks stacked over the runs, agents/learner.py),
the run axis (each run's generator and whether it still trains, agents/runaxis.py), one
DuelVectorEnv with every run's arenas, seeded as the run's own (``seed * num_envs + i``), each
run's opponent (sampling seed ``derive_seed(seed, 1)``) and where each run stands
(:class:`Counters`). An iteration (:meth:`Cohort.iterate`) collects ``num_envs`` x
``num_steps`` steps of each run still training, runs the evaluations that each run's finished
episodes call for (agents/evaluation.py; all of the iteration's in one batch), then updates
every run that is not over. A run is over when its finished episodes reach its ``episodes``
(its last rollout has no update) or when a loss of its update is not finite (it failed).

What a cohort of another game builds in its own way is a method of its own: the opponent's factory,
the learner, the collector and the evaluation (agents/teams.py's :class:`agents.teams.TeamCohort`
trains team a of the team duels so).

Run r draws only from its own generator and arenas, and its networks compute its rows alone,
so its numbers are those it gets trained alone; :meth:`Cohort.run_state` is everything it needs
to go on exactly, in any cohort. All runs must stand at the same iteration (Adam's step count
is shared).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from agents.config import TrainConfig
from agents.evaluation import evaluate_together
from agents.learner import Learner, LearnerState
from agents.methods import RunSpec, make_learner
from agents.networks import Actor
from agents.opponents import opponent_factory
from agents.rollout import Policy, Rollout, RolloutCollector
from agents.runaxis import RunAxis, derive_seed
from duel2d import DuelVectorEnv
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig

Row = dict[str, float]  # one row of train.csv or eval.csv


@dataclass
class Counters:
    """Where one run stands."""

    iteration: int = 0
    episodes: int = 0
    env_steps: int = 0
    next_eval: int = 0      # the episode count of the next evaluation, whose index is next_eval // eval_every


@dataclass(frozen=True)
class RunSnapshot:
    """Everything one run needs to go on exactly, in any cohort (:meth:`Cohort.run_state`)."""

    learner: LearnerState
    generator: torch.Tensor      # its torch generator's state (agents/runaxis.py)
    collector: dict[str, Any]    # its arenas, observations and opponent, as plain data (agents/rollout.py)
    counters: Counters


class Cohort:
    """R runs of one method and config in one seat, trained as one computation (see the module docstring)."""

    def __init__(self, runs: list[RunSpec], hp: TrainConfig, method_cfg: TomlConfig | None, duel_config: DuelConfig,
                 make_opponent: Callable[[int], Policy] | None = None):
        if len({(run.method, run.seat) for run in runs}) != 1:
            raise ValueError("a cohort trains runs of one method in one seat")
        self.runs, self.hp, self.duel_config = runs, hp, duel_config
        self.make_opponent = make_opponent or self.opponent_factory(runs[0].opponent, hp, duel_config)
        self.axis = RunAxis([run.seed for run in runs])
        self.learner = self.new_learner(runs[0].method, method_cfg)
        self.collector = self.new_collector()
        self.counters = [Counters() for _ in runs]
        self.errors: list[str | None] = [None] * len(runs)

    # --- what a cohort of another game (agents/teams.py) builds in its own way ----------------

    @staticmethod
    def opponent_factory(spec: str, hp: TrainConfig, duel_config: DuelConfig) -> Callable[[int], Policy]:
        """``seed -> opponent`` for a scripted name (an opponent file's loader is passed to the cohort instead)."""
        return opponent_factory(spec, duel_config)

    def new_learner(self, method: str, method_cfg: TomlConfig | None) -> Learner[Any]:
        return make_learner(method, self.hp, method_cfg, self.axis, self.duel_config)

    def new_collector(self) -> RolloutCollector:
        """Every run's arenas, seeded as the run's own (``seed * num_envs + i``), and its opponent."""
        runs, hp = self.runs, self.hp
        env = DuelVectorEnv(len(runs) * hp.num_envs, self.duel_config, seed=self.arena_seeds())
        opponents = [self.make_opponent(derive_seed(run.seed, 1)) for run in runs]
        return RolloutCollector(env, opponents, hp.num_steps, seat="ab".index(runs[0].seat))

    def arena_seeds(self) -> list[int]:
        """The seed of every arena of the cohort: run seeded s has arenas s * num_envs + i."""
        return [run.seed * self.hp.num_envs + i for run in self.runs for i in range(self.hp.num_envs)]

    def evaluate(self, requests: list[tuple[Actor, int]]) -> list[Row]:
        """Evaluations ``(actor, index)`` in one batch (agents/evaluation.py)."""
        return evaluate_together(requests, self.make_opponent, self.hp, self.duel_config, self.runs[0].seat)

    def finished(self, r: int) -> bool:
        return self.counters[r].episodes >= self.runs[r].episodes

    def actor(self, r: int) -> Actor:
        """Run r's actor as a plain network (for evaluation and opponent files)."""
        return self.learner.actor.export(r)

    def iterate(self) -> list[tuple[Row | None, list[Row]]]:
        """Collect a rollout of every run still training, evaluate where each crossed a multiple of
        ``eval_every``, then update the runs that are not over.

        Returns, per run, the update's train.csv row (None where no update was made: the run's
        last rollout, a failed update, or a run no longer training) and its eval.csv rows (without
        ``wall_s``).
        """
        self._stop_finished()
        collected = [int(r) for r in np.flatnonzero(self.axis.active.numpy())]
        batch = self.collector.collect(self.learner.actor, self.axis)
        results: list[tuple[Row | None, list[Row]]] = [(None, []) for _ in self.runs]
        due = {r: self._evaluation_points(r, batch) for r in collected}
        requests = [(r, row) for r, rows in due.items() for row in rows]
        if requests:
            actors = {r: self.actor(r) for r, rows in due.items() if rows}
            scores = self.evaluate([(actors[r], int(row["episode"]) // self.hp.eval_every) for r, row in requests])
            beta = self.learner.beta
            for (r, row), score in zip(requests, scores):
                row.update(score)
                row["beta"] = float(beta[r])
        for r, rows in due.items():
            results[r] = (None, rows)
        self._stop_finished()
        if not self.axis.active.any():
            return results
        stats = self.learner.update(batch)
        beta = self.learner.beta
        for r in [int(r) for r in np.flatnonzero(self.axis.active.numpy())]:
            counters = self.counters[r]
            counters.iteration += 1
            row = {"iteration": counters.iteration, "episodes": counters.episodes, "env_steps": counters.env_steps,
                   "beta": float(beta[r]), **{k: float(v[r]) for k, v in stats.items()}}
            outcomes, lengths = batch.outcomes[r], batch.lengths[r]
            row["train_win_rate"] = float(np.mean(outcomes == 1)) if len(outcomes) else math.nan
            row["episode_length"] = float(np.mean(lengths)) if len(lengths) else math.nan
            bad = [k for k in self.learner.losses if not math.isfinite(row[k])]
            if bad:
                self.errors[r] = f"non-finite {', '.join(bad)} at iteration {counters.iteration}"
                self.axis.stop(r)
            results[r] = (None if bad else row, results[r][1])
        return results

    def _stop_finished(self) -> None:
        for r in range(len(self.runs)):
            if self.finished(r):
                self.axis.stop(r)

    def _evaluation_points(self, r: int, batch: Rollout) -> list[Row]:
        """Run r's evaluation points that its rollout reached (``episode`` and ``env_steps``), and
        its counters moved past the rollout."""
        hp, run, counters = self.hp, self.runs[r], self.counters[r]
        cumulative = counters.episodes + np.cumsum(batch.episodes_per_step[r])
        rows: list[Row] = []
        while counters.next_eval <= min(cumulative[-1], run.episodes):
            if counters.next_eval <= counters.episodes:  # reached before this rollout (episode 0)
                steps = counters.env_steps
            else:
                steps = counters.env_steps + (int(np.searchsorted(cumulative, counters.next_eval)) + 1) * hp.num_envs
            rows.append({"episode": counters.next_eval, "env_steps": steps})
            counters.next_eval += hp.eval_every
        counters.episodes = int(cumulative[-1])
        counters.env_steps += batch.env_steps
        return rows

    def run_state(self, r: int) -> RunSnapshot:
        """Everything run r needs to go on exactly, in any cohort."""
        return RunSnapshot(self.learner.run_state(r), self.axis.run_state(r), self.collector.run_state(r),
                           replace(self.counters[r]))

    def load_run_state(self, r: int, state: RunSnapshot) -> None:
        self.learner.load_run_state(r, state.learner)
        self.axis.load_run_state(r, state.generator)
        self.collector.load_run_state(r, state.collector)
        self.counters[r] = replace(state.counters)
