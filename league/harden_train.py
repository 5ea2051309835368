"""Running the hardening rounds of league/harden.py: the driver, :func:`train_hardening`, and one round.

Every sub-run is a ``train-ego`` run directory of its own, so a kill at any point resumes where
it was and gives the same files. A hardening directory holds:

- ``hardening.toml``: what it was trained with (seed, the start's weights, any given exploiters'
  weights, every table); a rerun with other values is refused, except ``rounds``,
  ``stop_exploiter_win_rate`` and ``measure_final``, which only decide how many rounds run;
- ``harden_kk/exploiters/seedNN/`` and ``harden_kk/b/``: round k's runs;
- ``b_kk.pt``: B_k as an opponent file (``b_00.pt`` is the start), ``opponent.pt``: the final B;
- ``rounds.csv`` and ``rounds.png`` (league/harden_table.py).
"""

from __future__ import annotations

import copy
import sys
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.config import TrainConfig, differing_keys
from agents.learner import LearnerState
from agents.methods import RunSpec, TrainError, fresh_learner_state
from agents.networks import Actor, ActorPolicy, weights_digest
from agents.run.progress import progress_enabled
from agents.run.record import RunRecord
from agents.run.rundir import RunDir
from agents.run.runfiles import TrainedRun
from agents.run.storage import DirLock, RunDirError, atomic_write, writable_dir
from agents.runaxis import derive_seed
from agents.train import train_cohort, train_ego
from duel2d.physics import DuelConfig
from league.config import LeagueConfig
from league.harden import HardeningConfig, exploiter_weights
from league.harden_table import b_row, exploiter_row, plot_rounds, summary_line, write_rounds_csv
from league.partners import SCRIPTED_PARTNERS, LeagueMix, Pool
from league.policy import OpponentFileError, load_policy, save_policy
from tomlconfig import toml_value

FINAL_POINTS = 10            # docs/model.md §4's final value: the mean of the last 10 evaluation points
STREAM = 4                   # seeds of the hardening: derive_seed(seed, STREAM, round, ...)
STAGE = 4                    # the ``stage`` field of the opponent files written here
MANIFEST = "hardening.toml"
# Keys that only decide how many rounds run: changing them keeps every finished round valid.
RESUMABLE_KEYS = ("rounds", "stop_exploiter_win_rate", "measure_final")

OnIteration = Callable[[Any], None] | None  # called with the cohort after each of its iterations


@dataclass(frozen=True)
class Rounds:
    """What every round of one hardening trains with: the config, the league seed, the directory, the arena,
    and how it reports (``quiet``, ``on_iteration``)."""

    config: LeagueConfig
    seed: int
    out: Path
    duel_config: DuelConfig
    quiet: bool
    on_iteration: OnIteration


@dataclass
class Exploiter:
    actor: Actor
    rates: dict[str, float]   # final win, loss and draw rate against the B it trained against


def start_actor(start: Path, b_hp: TrainConfig, duel_config: DuelConfig) -> tuple[Actor, int]:
    """B_0 and its training episodes, from an opponent file whose network is B's learner's."""
    try:
        policy = load_policy(start, env_config=duel_config)
    except OpponentFileError as err:
        raise TrainError(str(err)) from None
    layout, wanted = policy.actor.layout(), Actor.from_config(b_hp).layout()
    differ = [f"{k} ({layout[k]} in the file, {v} in [ppo])" for k, v in wanted.items() if layout[k] != v]
    if differ:
        raise TrainError(f"{start}: its network is not the one [ppo] trains B with: {'; '.join(differ)}")
    return policy.actor, int(policy.info.get("episodes", 0))


def b_run(seed: int, k: int, episodes: int) -> RunSpec:
    return RunSpec(method="ppo", opponent=f"hardening mixture, round {k}", seed=derive_seed(seed, STREAM, k, 1) % 2**31,
                   episodes=episodes, seat="b")


def exploiter_runs(seed: int, k: int, cfg: HardeningConfig) -> list[RunSpec]:
    return [RunSpec(method="ppo", opponent=f"B_{k - 1:02d}", seed=derive_seed(seed, STREAM, k, 2, e + 1) % 2**31,
                    episodes=cfg.exploiter_episodes, seat="a") for e in range(cfg.exploiters)]


def fresh_b_state(b_hp: TrainConfig, run: RunSpec, actor: Actor, duel_config: DuelConfig) -> LearnerState:
    """Round 1's warm start: the start's actor, and the critic and optimisers B's run would start with."""
    return fresh_learner_state("ppo", b_hp, None, run.seed, duel_config).with_actor(actor)


def final_rates(run_dir: Path) -> dict[str, float]:
    columns = RunDir(run_dir).read_eval()
    return {k: float(np.mean(columns[k][-FINAL_POINTS:])) for k in ("win_rate", "loss_rate", "draw_rate")}


def trained_actor(trained: TrainedRun) -> Actor:
    """The actor of a run that finished (only a run that failed before its first record has none)."""
    assert trained.actor is not None, f"{trained.out}: a finished run without an actor"
    return trained.actor


def given_exploiters(runs: Sequence[str | Path], b0: Actor, duel_config: DuelConfig) -> list[Exploiter]:
    """Round 1's exploiters from finished ``train-ego`` runs that trained in seat ``a`` against B_0 (a study's
    group against the start, say) in the hardening's arena, in the order given."""
    digest = weights_digest(b0)
    exploiters = []
    for run in runs:
        try:
            spec = RunDir(run).read_record().spec
        except (OSError, RunDirError) as err:
            raise TrainError(f"{run}: not a train-ego run directory ({err})") from None
        seat, opponent = spec.seat, spec.opponent_sha256
        if seat != "a" or opponent != digest:
            raise TrainError(f"{run}: not an exploiter of the start: it trained in seat {seat} against weights "
                             f"{opponent[:12] or '(a scripted opponent)'}, not in seat a against the start's "
                             f"({digest[:12]})")
        if not RunDir(run).actor_path.is_file():
            raise TrainError(f"{run}: unfinished (no {RunDir(run).actor_path.name}); finish it first")
        try:
            actor = load_policy(run, env_config=duel_config).actor
        except OpponentFileError as err:
            raise TrainError(str(err)) from None
        exploiters.append(Exploiter(actor, final_rates(Path(run))))
    return exploiters


def manifest_text(config: LeagueConfig, seed: int, start: Path, digest: str,
                  given: Sequence[str | Path] = (), given_digests: Sequence[str] = ()) -> str:
    lines = ["# What this hardening directory was trained with (league/harden.py); a rerun must match it,",
             f"# except [hardening] {', '.join(RESUMABLE_KEYS)}.",
             f"seed = {seed}", f"start = {toml_value(str(start))}", f"start_weights_sha256 = {toml_value(digest)}"]
    if given:  # round 1's exploiters, given instead of trained
        lines += [f"exploiters_from = {toml_value([str(run) for run in given])}",
                  f"exploiters_from_sha256 = {toml_value(list(given_digests))}"]
    return "\n".join(lines + ["[hardening]", config.hardening.to_toml(), "[exploiter]", config.exploiter.to_toml(),
                              "[ppo]", config.train.to_toml()])


def check_manifest(out: Path, text: str) -> None:
    """Refuse a directory hardened with other settings; then record these."""
    path = out / MANIFEST
    if path.exists():
        try:
            stored = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as err:
            raise TrainError(f"{path}: not readable as TOML ({err}); delete {out} to start over") from None
        requested = tomllib.loads(text)
        for doc in (stored, requested):
            doc.pop("start", None)  # the same files may be named another way
            doc.pop("exploiters_from", None)
            for key in RESUMABLE_KEYS:
                doc.get("hardening", {}).pop(key, None)
        differences = differing_keys(stored, requested)
        if differences:
            raise TrainError(f"{out} was hardened with other settings; refusing to resume. Differences: "
                             + "; ".join(differences) + ". Use another --out, or delete it to start over.")
    atomic_write(path, text.encode())


def train_hardening(config: LeagueConfig, seed: int, out: str | Path, start: str | Path, *, quiet: bool = False,
                    duel_config: DuelConfig, on_iteration: OnIteration = None,
                    exploiters_from: Sequence[str | Path] = ()) -> Path:
    """Run (or resume) the hardening rounds of ``config.hardening`` from the opponent file ``start`` into
    ``out``; returns the path of ``out/opponent.pt``, the final B.

    ``exploiters_from``: finished ``train-ego`` runs in seat ``a`` against ``start`` that are round 1's
    exploiters instead of fresh ones (:func:`given_exploiters`); later rounds train theirs.
    ``on_iteration(cohort)`` is passed to every sub-run (tests raise from it to kill part-way).
    """
    if config.hardening.rounds < 1:
        raise TrainError("hardening needs at least one round: set [hardening] rounds (or --rounds) to 1 or more")
    start = Path(start)
    b0, start_episodes = start_actor(start, config.train, duel_config)
    given = given_exploiters(exploiters_from, b0, duel_config)
    try:
        out = writable_dir(out)
    except RunDirError as err:
        raise TrainError(str(err)) from None
    if start.resolve() == (out / "opponent.pt").resolve():
        raise TrainError(f"{start} would be overwritten by the hardened opponent; use another --out")
    if (out / "stages.csv").exists() or (out / "stage1").exists():
        raise TrainError(f"{out} is a curriculum directory: without --start-from, train-opponent hardens its "
                         f"opponent into {out / 'hardening'}")
    with DirLock(out / ".league.lock", f"hardening directory {out}"):
        return _train_hardening(Rounds(config, seed, out, duel_config, quiet, on_iteration), start, b0,
                                start_episodes, exploiters_from, given)


def _train_hardening(rounds: Rounds, start: Path, b0: Actor, start_episodes: int,
                     exploiters_from: Sequence[str | Path], given: list[Exploiter]) -> Path:
    config, seed, out, duel_config = rounds.config, rounds.seed, rounds.out, rounds.duel_config
    cfg = config.hardening
    torch.set_num_threads(config.train.torch_threads)  # rounds.csv's evaluations run before any sub-run sets it
    check_manifest(out, manifest_text(config, seed, start, weights_digest(b0), exploiters_from,
                                      [weights_digest(e.actor) for e in given]))
    bs = [b0]  # B_0, B_1, ...
    save_policy(out / "b_00.pt", b0, duel_config, kind="snapshot", stage=STAGE, iteration=0, episodes=start_episodes)
    pool: list[Exploiter] = []
    state: LearnerState | None = None
    rows = [b_row(0, b0, start_episodes, b0, config.train, cfg, duel_config)]
    last = cfg.rounds + 1 if cfg.measure_final else cfg.rounds
    for k in range(1, last + 1):
        exploiters = (given if k == 1 and given
                      else _train_exploiters(rounds, k, bs[-1]))
        row = exploiter_row(k, [e.rates for e in exploiters])
        rows.append(row)
        if k <= cfg.rounds and row["exploiter_win_rate"] > cfg.stop_exploiter_win_rate:
            pool += exploiters
            run = b_run(seed, k, cfg.b_episodes)
            if state is None:
                state = fresh_b_state(config.train, run, b0, duel_config)
            b = _train_b(rounds, run, k, state, pool, bs)
            state = b.learner_state
            bs.append(trained_actor(b))
            episodes = start_episodes + k * cfg.b_episodes
            save_policy(out / f"b_{k:02d}.pt", bs[-1], duel_config, kind="snapshot", stage=STAGE, iteration=k,
                        episodes=episodes)
            row.update(b_row(k, bs[-1], episodes, b0, config.train, cfg, duel_config))
        if progress_enabled(rounds.quiet):
            print(summary_line(row), file=sys.stderr, flush=True)
        if "b" not in row:  # stopped, or the final B measured
            break
    opponent = out / "opponent.pt"
    save_policy(opponent, bs[-1], duel_config, kind="opponent", stage=STAGE, iteration=len(bs) - 1,
                episodes=start_episodes + (len(bs) - 1) * cfg.b_episodes)
    write_rounds_csv(rows, out / "rounds.csv")
    plot_rounds(out / "rounds.csv", out / "rounds.png")
    return opponent


def _train_exploiters(rounds: Rounds, k: int, b: Actor) -> list[Exploiter]:
    config, out = rounds.config, rounds.out
    runs = exploiter_runs(rounds.seed, k, config.hardening)
    outs: list[str | Path] = [out / f"harden_{k:02d}" / "exploiters" / f"seed{e:02d}" for e in range(len(runs))]
    trained = train_cohort([RunRecord(run, config.exploiter, None, rounds.duel_config) for run in runs], outs,
                           quiet=rounds.quiet, strict=True,
                           make_opponent=lambda s: ActorPolicy(copy.deepcopy(b), seed=s),
                           on_iteration=rounds.on_iteration,
                           label=f"hardening round {k}: {len(runs)} exploiters vs B_{k - 1:02d}")
    # A run whose loss went non-finite (its error.txt says so) is left out; the round needs one that finished.
    done = [t for t in trained if t.status == "done"]
    if not done:
        raise TrainError(f"{out / f'harden_{k:02d}' / 'exploiters'}: every exploiter failed (see their error.txt)")
    return [Exploiter(trained_actor(t), final_rates(t.out)) for t in done]


def _train_b(rounds: Rounds, run: RunSpec, k: int, state: LearnerState, pool: list[Exploiter],
             bs: list[Actor]) -> TrainedRun:
    cfg, duel_config = rounds.config.hardening, rounds.duel_config
    pools = [Pool(cfg.exploiter_share, [e.actor for e in pool],
                  exploiter_weights([e.rates["win_rate"] for e in pool], cfg.weighting, cfg.pfsp_exponent)),
             Pool(cfg.past_share, list(bs), np.ones(len(bs))),
             Pool(cfg.scripted_share, list(SCRIPTED_PARTNERS), np.ones(len(SCRIPTED_PARTNERS)))]
    return train_ego(RunRecord(run, rounds.config.train, None, duel_config), rounds.out / f"harden_{k:02d}" / "b",
                     quiet=rounds.quiet, make_opponent=lambda s: LeagueMix(pools, s, duel_config),
                     on_iteration=rounds.on_iteration, init_learner=state,
                     label=f"hardening round {k}: B vs the mixture")
