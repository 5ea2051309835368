"""Beyond the paper: hardening rounds after stage 3 (docs/model.md §3, "Beyond the paper: hardening rounds").

A fresh PPO learner beats the stage-3 opponent almost every time, so B is kept honest the way
AlphaStar's league keeps its main agents honest: by exploiters. Round k (1 .. ``rounds``):

1. ``exploiters`` fresh PPO learners (the paper preset's hyperparameters, ``[hardening.exploiter]``),
   one cohort, train ``exploiter_episodes`` episodes each in seat ``a`` against B_{k-1}, frozen;
   their final win rates (mean of the last 10 evaluation points, docs/model.md §4) say how
   exploitable B_{k-1} is. When their mean is at or below ``stop_exploiter_win_rate``, B_{k-1}
   is final and the rounds stop.
2. B trains on from where it stands (round 1: the actor of the starting opponent file, a fresh
   critic and fresh Adam moments; later rounds: the whole learner state of the previous round)
   in seat ``b`` for ``b_episodes`` episodes against a :class:`LeagueMix` of every round's
   exploiters so far, its own earlier versions B_0 .. B_{k-1} and the scripted partners: B_k.

With ``measure_final``, a last set of exploiters trains against the final B, so that its
exploitability is measured too. Every sub-run is a ``train-ego`` run directory of its own, so a
kill at any point resumes where it was and gives the same files. A hardening directory holds:

- ``hardening.toml``: what it was trained with (seed, the start's weights, every table); a
  rerun with other values is refused, except ``rounds``, ``stop_exploiter_win_rate`` and
  ``measure_final``, which only decide how many rounds run;
- ``harden_kk/exploiters/seedNN/`` and ``harden_kk/b/``: round k's runs;
- ``b_kk.pt``: B_k as an opponent file (``b_00.pt`` is the start), ``opponent.pt``: the final B;
- ``rounds.csv``: per round, the exploiters' final win, loss and draw rates against B_{k-1}
  (mean over exploiters, min and max of the win rate), and B_k's rates in seat b against the
  start and each scripted partner, ``eval_episodes`` fixed-seed episodes each (the same arenas
  every round); ``rounds.png`` plots both against k.
"""

from __future__ import annotations

import copy
import csv
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from agents.config import TrainConfig, differing_keys
from agents.methods import RunSpec, make_learner
from agents.networks import Actor, ActorPolicy, weights_digest
from agents.progress import progress_enabled
from agents.runaxis import RunAxis
from agents.rundir import DirLock, RunDir, RunDirError, atomic_write, writable_dir, write_csv
from agents.stacked import StackedActor
from agents.train import (
    TrainedRun,
    TrainError,
    derive_seed,
    evaluate_together,
    train_cohort,
    train_ego,
)
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from league.policy import OpponentFileError, load_policy, save_policy
from tomlconfig import ConfigError, TomlConfig, param, toml_value

if TYPE_CHECKING:
    from league.curriculum import LeagueConfig

# The paper preset's precision (study.grid.PRESETS["paper"]; the league may not import the study,
# tests/test_league_harden.py checks that the two agree).
EXPLOITER_PRECISION = "bf16"
FINAL_POINTS = 10            # docs/model.md §4's final value: the mean of the last 10 evaluation points
SCRIPTED_PARTNERS = ("stationary", "bouncing")
STREAM = 4                   # seeds of the hardening: derive_seed(seed, STREAM, round, ...)
STAGE = 4                    # the ``stage`` field of the opponent files written here
MANIFEST = "hardening.toml"
HARDENING_DIR = "hardening"  # the hardening rounds' directory inside a league directory
# Keys that only decide how many rounds run: changing them keeps every finished round valid.
RESUMABLE_KEYS = ("rounds", "stop_exploiter_win_rate", "measure_final")


@dataclass(frozen=True)
class HardeningConfig(TomlConfig):
    """The ``[hardening]`` table of ``configs/league.toml`` (without its ``[hardening.exploiter]`` table)."""

    rounds: int = param(0, "hardening rounds after stage 3 (B trained once each); 0 = none, docs/model.md §3",
                        low=0)
    exploiters: int = param(4, "E: exploiters per round, fresh PPO learners trained as one cohort", low=1)
    exploiter_episodes: int = param(3000, "N: training episodes of each exploiter", low=1)
    b_episodes: int = param(4000, "M: training episodes of B per round", low=1)
    exploiter_share: float = param(0.75, "share of B's arenas played by the exploiters of every round so far",
                                   low=0.0, high=1.0)
    past_share: float = param(0.125, "share played by B's earlier versions B_0 .. B_{k-1}", low=0.0, high=1.0)
    scripted_share: float = param(0.125, "share played by the still and bouncing partners", low=0.0, high=1.0)
    weighting: str = param("uniform", "arenas of the exploiter pool: uniform, or pfsp (weight x^p, x an "
                           "exploiter's final win rate against the B it trained against)",
                           choices=("uniform", "pfsp"))
    pfsp_exponent: float = param(2.0, "p of pfsp's weight x^p", low=0.0, low_open=True)
    stop_exploiter_win_rate: float = param(0.0, "stop when the exploiters' mean final win rate against B is at "
                                           "or below this (0: when they never win; negative: never)",
                                           low=-1.0, high=1.0)
    measure_final: bool = param(True, "train one more set of exploiters against the final B, to measure it")
    eval_episodes: int = param(200, "episodes of each fixed-seed evaluation of B for rounds.csv", low=1)

    def check(self) -> None:
        total = self.exploiter_share + self.past_share + self.scripted_share
        if not math.isclose(total, 1.0, abs_tol=1e-9):
            raise ConfigError(f"exploiter_share, past_share, scripted_share: they sum to {total:g}; "
                              f"they must sum to 1")


def read_hardening(table: dict[str, Any]) -> tuple[HardeningConfig, TrainConfig]:
    """``[hardening]`` and its ``[hardening.exploiter]`` table (TrainConfig keys, precision bf16 unless set)."""
    values = dict(table)
    exploiter = values.pop("exploiter", {})
    if not isinstance(exploiter, dict):
        raise ConfigError("[hardening] exploiter: expected the table [hardening.exploiter]")
    try:
        hardening = HardeningConfig.from_dict(values)
    except ConfigError as err:
        raise ConfigError(f"[hardening] {err}") from None
    try:
        return hardening, TrainConfig.from_dict({"precision": EXPLOITER_PRECISION, **exploiter})
    except ConfigError as err:
        raise ConfigError(f"[hardening.exploiter] {err}") from None


def default_exploiter() -> TrainConfig:
    return TrainConfig(precision=EXPLOITER_PRECISION)


# --- B's partner -------------------------------------------------------------------------

def apportion(weights, n: int, rng: np.random.Generator) -> np.ndarray:
    """Counts summing to ``n`` in proportion to ``weights`` (largest remainders; ties drawn with ``rng``)."""
    weights = np.asarray(weights, dtype=float)
    counts = np.zeros(len(weights), dtype=np.intp)
    if n == 0 or not len(weights) or weights.sum() <= 0:
        return counts
    quotas = n * weights / weights.sum()
    counts[:] = np.floor(quotas)
    order = np.lexsort((rng.random(len(weights)), counts - quotas))  # largest remainder first
    counts[order[:n - counts.sum()]] += 1
    return counts


def exploiter_weights(win_rates, weighting: str, exponent: float) -> np.ndarray:
    """Weights of the exploiter pool; pfsp's x^p falls back to uniform when every exploiter scored 0."""
    win_rates = np.asarray(win_rates, dtype=float)
    if weighting == "pfsp":
        weights = win_rates ** exponent
        if weights.sum() > 0:
            return weights
    return np.ones(len(win_rates))


@dataclass(frozen=True)
class Pool:
    """One group of B's partners: its share of the arenas, its members (actors or scripted names), their weights."""

    share: float
    members: list
    weights: np.ndarray


class ActorGroup:
    """Actors of one layout as one batch policy: row i is played by ``actors[row_member[i]]``, all of them
    in one stacked forward (agents.stacked), each sampling with a generator of its own seed.

    One forward instead of one per member: B's partner has up to 17 networks in 16 arenas, and
    acting for them one by one took several times as long as B's own update.
    """

    def __init__(self, actors: list[Actor], seeds: list[int], row_member: np.ndarray):
        self.net = StackedActor.from_actors(actors)
        self.rows = [np.flatnonzero(np.asarray(row_member) == j) for j in range(len(actors))]
        self.width = max(len(rows) for rows in self.rows)
        self.generators = [torch.Generator().manual_seed(seed) for seed in seeds]

    def __getstate__(self) -> dict:
        # torch generators do not pickle; their states do (checkpoints pickle B's partner).
        return {**self.__dict__, "generators": [g.get_state() for g in self.generators]}

    def __setstate__(self, state: dict) -> None:
        generators = [torch.Generator() for _ in state["generators"]]
        for generator, saved in zip(generators, state.pop("generators")):
            generator.set_state(saved)
        self.__dict__.update(state, generators=generators)

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        blocks = obs.new_zeros((len(self.rows), self.width, obs.shape[-1]))
        for j, rows in enumerate(self.rows):
            blocks[j, :len(rows)] = obs[rows]
        mean, log_std = self.net(blocks)
        actions = np.empty((len(obs), mean.shape[-1]), dtype=np.float32)
        for j, (rows, generator) in enumerate(zip(self.rows, self.generators)):
            noise = torch.randn((len(rows), mean.shape[-1]), generator=generator)  # Actor.sample's draw
            actions[rows] = (mean[j, :len(rows)] + log_std[j, :len(rows)].exp() * noise).numpy()
        return actions


class LeagueMix:
    """B's partner in a hardening round: a :class:`league.curriculum.PartnerMix` laid out for the arenas it
    first sees (16 in training, 50 in an evaluation), each pool getting its share of them and each member its
    weight's share of its pool's (:func:`apportion`), ties drawn with ``seed``. A member keeps its arenas; the
    actors of one layout play as one :class:`ActorGroup`."""

    def __init__(self, pools: list[Pool], seed: int, duel_config: DuelConfig | None = None):
        self.pools, self.seed, self.duel_config = pools, seed, duel_config
        self.mix = None

    def layout(self, n: int):
        # Not at the top: league.curriculum imports this module for its config.
        from league.curriculum import PartnerMix

        rng = np.random.default_rng(self.seed)
        members, assignment = [], []
        groups: dict[tuple, tuple[int, list, list, list]] = {}  # layout -> (member index, actors, seeds, rows)
        for pool, arenas in zip(self.pools, apportion([p.share for p in self.pools], n, rng)):
            for member, count in zip(pool.members, apportion(pool.weights, arenas, rng)):
                if not count:
                    continue
                seed = int(rng.integers(2**31))
                if isinstance(member, str):
                    assignment += [len(members)] * int(count)
                    members.append(make_policy(member, seed, self.duel_config))
                    continue
                key = tuple(sorted(member.layout().items()))
                if key not in groups:
                    groups[key] = (len(members), [], [], [])
                    members.append(None)
                index, actors, seeds, rows = groups[key]
                assignment += [index] * int(count)
                rows += [len(actors)] * int(count)  # the group's rows come in arena order
                actors.append(member)
                seeds.append(seed)
        for index, actors, seeds, rows in groups.values():
            members[index] = ActorGroup(actors, seeds, np.array(rows))
        return PartnerMix(members, np.array(assignment, dtype=np.intp))

    def _mix(self, n: int):
        if self.mix is None:
            self.mix = self.layout(n)
            self.pools = None  # the mix holds its own copies; checkpoints pickle this partner
        elif len(self.mix.assignment) != n:
            raise ValueError(f"a LeagueMix laid out for {len(self.mix.assignment)} arenas was given {n}")
        return self.mix

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._mix(len(obs))(obs)

    def reset(self, done: np.ndarray) -> None:
        self._mix(len(done)).reset(done)


# --- the rounds --------------------------------------------------------------------------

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
    layout, wanted = policy.actor.layout(), {"hidden_units": b_hp.hidden_units, "hidden_layers": b_hp.hidden_layers,
                                             "log_std_min": b_hp.log_std_min, "log_std_max": b_hp.log_std_max}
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


def fresh_b_state(b_hp: TrainConfig, run: RunSpec, actor: Actor, duel_config: DuelConfig) -> dict[str, Any]:
    """Round 1's warm start: the start's actor, and the critic and optimisers B's run would start with."""
    learner = make_learner("ppo", b_hp, None, RunAxis([run.seed]), duel_config)
    state = learner.run_state(0)
    state["components"]["actor"] = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    return state


def final_rates(run_dir: Path) -> dict[str, float]:
    columns = RunDir(run_dir).read_eval()
    return {k: float(np.mean(columns[k][-FINAL_POINTS:])) for k in ("win_rate", "loss_rate", "draw_rate")}


def manifest_text(config: LeagueConfig, seed: int, start: Path, digest: str) -> str:
    return "\n".join([
        "# What this hardening directory was trained with (league/harden.py); a rerun must match it,",
        f"# except [hardening] {', '.join(RESUMABLE_KEYS)}.",
        f"seed = {seed}", f"start = {toml_value(str(start))}", f"start_weights_sha256 = {toml_value(digest)}",
        "[hardening]", config.hardening.to_toml(), "[exploiter]", config.exploiter.to_toml(),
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
            doc.pop("start", None)  # the same file may be named another way
            for key in RESUMABLE_KEYS:
                doc.get("hardening", {}).pop(key, None)
        differences = differing_keys(stored, requested)
        if differences:
            raise TrainError(f"{out} was hardened with other settings; refusing to resume. Differences: "
                             + "; ".join(differences) + ". Use another --out, or delete it to start over.")
    atomic_write(path, text.encode())


def train_hardening(config: LeagueConfig, seed: int, out: str | Path, start: str | Path, *, quiet: bool = False,
                    duel_config: DuelConfig | None = None, on_iteration=None) -> Path:
    """Run (or resume) the hardening rounds of ``config.hardening`` from the opponent file ``start`` into
    ``out``; returns the path of ``out/opponent.pt``, the final B.

    ``on_iteration(cohort)`` is passed to every sub-run (tests raise from it to kill part-way).
    """
    if config.hardening.rounds < 1:
        raise TrainError("hardening needs at least one round: set [hardening] rounds (or --rounds) to 1 or more")
    duel_config = duel_config or DuelConfig()
    start = Path(start)
    b0, start_episodes = start_actor(start, config.train, duel_config)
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
        return _train_hardening(config, seed, out, start, b0, start_episodes, quiet, duel_config, on_iteration)


def _train_hardening(config: LeagueConfig, seed: int, out: Path, start: Path, b0: Actor, start_episodes: int,
                     quiet: bool, duel_config: DuelConfig, on_iteration) -> Path:
    cfg = config.hardening
    torch.set_num_threads(config.train.torch_threads)  # rounds.csv's evaluations run before any sub-run sets it
    check_manifest(out, manifest_text(config, seed, start, weights_digest(b0)))
    bs = [b0]  # B_0, B_1, ...
    save_policy(out / "b_00.pt", b0, duel_config, kind="snapshot", stage=STAGE, iteration=0, episodes=start_episodes)
    pool: list[Exploiter] = []
    state = None
    rows = [_b_row(0, b0, start_episodes, b0, config.train, cfg, duel_config)]
    last = cfg.rounds + 1 if cfg.measure_final else cfg.rounds
    for k in range(1, last + 1):
        exploiters = _train_exploiters(config, seed, out, k, bs[-1], quiet, duel_config, on_iteration)
        row = _exploiter_row(k, exploiters)
        rows.append(row)
        if k <= cfg.rounds and row["exploiter_win_rate"] > cfg.stop_exploiter_win_rate:
            pool += exploiters
            run = b_run(seed, k, cfg.b_episodes)
            if state is None:
                state = fresh_b_state(config.train, run, b0, duel_config)
            b = _train_b(config, run, out, k, state, pool, bs, quiet, duel_config, on_iteration)
            state = b.learner_state
            bs.append(b.actor)
            episodes = start_episodes + k * cfg.b_episodes
            save_policy(out / f"b_{k:02d}.pt", b.actor, duel_config, kind="snapshot", stage=STAGE, iteration=k,
                        episodes=episodes)
            row.update(_b_row(k, b.actor, episodes, b0, config.train, cfg, duel_config))
        if progress_enabled(quiet):
            print(_summary(row), file=sys.stderr, flush=True)
        if "b" not in row:  # stopped, or the final B measured
            break
    opponent = out / "opponent.pt"
    save_policy(opponent, bs[-1], duel_config, kind="opponent", stage=STAGE, iteration=len(bs) - 1,
                episodes=start_episodes + (len(bs) - 1) * cfg.b_episodes)
    write_rounds_csv(rows, out / "rounds.csv")
    plot_rounds(out / "rounds.csv", out / "rounds.png")
    return opponent


def _train_exploiters(config: LeagueConfig, seed: int, out: Path, k: int, b: Actor, quiet: bool,
                      duel_config: DuelConfig, on_iteration) -> list[Exploiter]:
    runs = exploiter_runs(seed, k, config.hardening)
    outs = [out / f"harden_{k:02d}" / "exploiters" / f"seed{e:02d}" for e in range(len(runs))]
    trained = train_cohort(runs, config.exploiter, None, outs, quiet=quiet, strict=True,
                           make_opponent=lambda s: ActorPolicy(copy.deepcopy(b), seed=s),
                           on_iteration=on_iteration, duel_config=duel_config,
                           label=f"hardening round {k}: {len(runs)} exploiters vs B_{k - 1:02d}")
    # A run whose loss went non-finite (its error.txt says so) is left out; the round needs one that finished.
    done = [t for t in trained if t.status == "done"]
    if not done:
        raise TrainError(f"{out / f'harden_{k:02d}' / 'exploiters'}: every exploiter failed (see their error.txt)")
    return [Exploiter(t.actor, final_rates(t.out)) for t in done]


def _train_b(config: LeagueConfig, run: RunSpec, out: Path, k: int, state: dict[str, Any], pool: list[Exploiter],
             bs: list[Actor], quiet: bool, duel_config: DuelConfig, on_iteration) -> TrainedRun:
    cfg = config.hardening
    pools = [Pool(cfg.exploiter_share, [e.actor for e in pool],
                  exploiter_weights([e.rates["win_rate"] for e in pool], cfg.weighting, cfg.pfsp_exponent)),
             Pool(cfg.past_share, list(bs), np.ones(len(bs))),
             Pool(cfg.scripted_share, list(SCRIPTED_PARTNERS), np.ones(len(SCRIPTED_PARTNERS)))]
    return train_ego(run, config.train, None, out / f"harden_{k:02d}" / "b", quiet=quiet,
                     make_opponent=lambda s: LeagueMix(pools, s, duel_config), on_iteration=on_iteration,
                     duel_config=duel_config, init_learner=state,
                     label=f"hardening round {k}: B vs the mixture")


# --- rounds.csv and rounds.png ------------------------------------------------------------

RATES = ("win_rate", "loss_rate", "draw_rate")
PARTNERS = ("start",) + SCRIPTED_PARTNERS
ROUND_COLUMNS = ("round", "b", "b_episodes", "exploiters", "exploiter_win_rate", "exploiter_loss_rate",
                 "exploiter_draw_rate", "exploiter_win_min", "exploiter_win_max",
                 *(f"vs_{p}_{r}" for p in PARTNERS for r in RATES))


def _exploiter_row(k: int, exploiters: list[Exploiter]) -> dict[str, Any]:
    wins = [e.rates["win_rate"] for e in exploiters]
    return {"round": k, "exploiters": len(exploiters),
            **{f"exploiter_{r}": float(np.mean([e.rates[r] for e in exploiters])) for r in RATES},
            "exploiter_win_min": min(wins), "exploiter_win_max": max(wins)}


def _b_row(k: int, actor: Actor, episodes: int, b0: Actor, b_hp: TrainConfig, cfg: HardeningConfig,
           duel_config: DuelConfig) -> dict[str, Any]:
    """B_k in seat b against the start and each scripted partner: evaluation 0 of ``eval_episodes`` arenas
    (agents.train.evaluate_together), the same arenas and partner seeds for every k."""
    hp = b_hp.replace(eval_episodes=cfg.eval_episodes)
    row: dict[str, Any] = {"round": k, "b": f"b_{k:02d}", "b_episodes": episodes}
    for partner in PARTNERS:
        make = ((lambda s: ActorPolicy(copy.deepcopy(b0), seed=s)) if partner == "start"
                else (lambda s, name=partner: make_policy(name, s, duel_config)))
        rates = evaluate_together([(actor, 0)], make, hp, duel_config, seat="b")[0]
        row.update({f"vs_{partner}_{r}": rates[r] for r in RATES})
    return row


def _summary(row: dict[str, Any]) -> str:
    line = (f"hardening round {row['round']}: exploiters won {row['exploiter_win_rate']:.3f} "
            f"({row['exploiter_win_min']:.3f} to {row['exploiter_win_max']:.3f}) against B_{row['round'] - 1:02d}")
    if "b" not in row:
        return line + "; no B trained (stop rule, or the final B measured)"
    return line + "; " + ", ".join(f"{row['b']} wins {row[f'vs_{p}_win_rate']:.3f} vs {p}" for p in PARTNERS)


def write_rounds_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    return write_csv(path, ROUND_COLUMNS, rows)


def plot_rounds(csv_path: Path, png_path: Path) -> None:
    """Left: how often fresh exploiters beat B_k (mean, min-max band); right: B_k against the fixed partners."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with csv_path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    figure = Figure(figsize=(11, 4))
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2, sharex=True, sharey=True)
    measured = [r for r in rows if r["exploiter_win_rate"]]
    x = [int(r["round"]) - 1 for r in measured]  # round k's exploiters measure B_{k-1}
    if measured:
        left.fill_between(x, [float(r["exploiter_win_min"]) for r in measured],
                          [float(r["exploiter_win_max"]) for r in measured], color="tab:green", alpha=0.2,
                          label="win rate, min to max")
        for key, colour in zip(RATES, ("tab:green", "tab:red", "tab:gray")):
            left.plot(x, [float(r[f"exploiter_{key}"]) for r in measured], "o-", color=colour,
                      label=key.replace("_", " ") + ", mean")
    left.set_title("Fresh exploiters (seat a) against B_k: exploitability")
    trained = [r for r in rows if r["b"]]
    xb = [int(r["round"]) for r in trained]
    for partner, colour in zip(PARTNERS, ("tab:blue", "tab:orange", "tab:purple")):
        right.plot(xb, [float(r[f"vs_{partner}_win_rate"]) for r in trained], "o-", color=colour,
                   label=f"win rate vs {partner}")
        right.plot(xb, [float(r[f"vs_{partner}_loss_rate"]) for r in trained], "x--", color=colour, alpha=0.6,
                   label=f"loss rate vs {partner}")
    right.set_title("B_k (seat b) against the start (B_0) and the scripted partners")
    last = max(x + xb)
    for ax in (left, right):
        ax.set_xlabel("k (B_k: B after hardening round k)")
        ax.set_xticks(range(last + 1))
        ax.set_xlim(-0.25, last + 0.25)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7)
    left.set_ylabel("final rate")
    figure.tight_layout()
    figure.savefig(png_path, dpi=120)
