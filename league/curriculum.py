"""The opponent curriculum of docs/model.md §3: how the frozen opponent B of every ego experiment is made.

B is a PPO learner (docs/model.md §2.1) in seat ``b``; its partner C sits in seat ``a``:

1. stage 1: C stays still (``duel2d.scripted.Still``), ``stage1_episodes`` episodes;
2. stage 2: C flies straight lines at a constant speed in [0.5, 1] v_max, reflecting
   (``duel2d.scripted.Bouncing``), ``stage2_episodes`` episodes;
3. stage 3: ``iterations`` self-play iterations; in iteration k, C is a frozen copy of B's
   policy at the start of k (sampling its Gaussian) and B trains ``selfplay_episodes``
   episodes against it; ``snapshot_kk.pt`` keeps B after iteration k.

The budgets are ``[curriculum]`` of ``configs/league.toml`` (league/config.py), B's learner its ``[ppo]``.

Beyond docs/model.md §3 (off by default): with ``selfplay_past_share`` = s > 0, a share s of the
self-play arenas is played instead by an earlier partner (league.partners.selfplay_partner), each
such arena keeping one for the whole iteration, drawn uniformly from the still and bouncing
partners and every earlier frozen B (B after stage 2 and the snapshots before the current copy):
fictitious-play-style mixing, the usual remedy when self-play against the latest copy cycles and
forgets. Evaluation
points then measure B against the same mixture, one partner per evaluation arena. README ("The
opponent league") has what it did to the tournament; it is off because it did not help there.

Every stage is one ``train-ego`` run (agents/train.py) in its own directory under ``out``
(``stage1``, ``stage2``, ``selfplay_01`` ...), warm-started from the previous stage's
learner (networks and optimiser states), so a kill at any point resumes where it was:
finished stages are read back, the interrupted one continues from its checkpoint.
``league.toml`` records the seed and the ``[curriculum]`` budgets the directory was trained with;
a rerun with another seed or other budgets is refused before anything is written, naming what
changed (a stage trained longer would leave the later stages trained from its old end), except
``iterations``: more iterations train on from the last snapshot, fewer stop earlier.
``opponent.pt`` is the last snapshot; ``stages.csv`` gathers every stage's evaluation
points (win, loss and draw rates against the current partner) and ``stages.png`` plots them.

Beyond docs/model.md §3 (off by default, ``[hardening] rounds = 0``): hardening rounds against
exploiters (league/harden.py) follow stage 3 in ``out/hardening``, starting from ``opponent.pt``,
which they leave as it is; their final B is ``out/hardening/opponent.pt``. ``--start-from FILE``
runs the hardening rounds alone, from any opponent file, into ``--out``.
"""

from __future__ import annotations

import csv
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import differing_keys
from agents.methods import RunSpec, TrainError
from agents.networks import Actor
from agents.run.record import RunRecord
from agents.run.rundir import RunDir
from agents.run.runfiles import TrainedRun
from agents.run.storage import DamagedFileError, DirLock, RunDirError, atomic_write, writable_dir, write_csv
from agents.runaxis import derive_seed
from agents.train import train_ego
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from league.config import CurriculumConfig, LeagueConfig
from league.harden import HARDENING_DIR
from league.harden_train import train_hardening, trained_actor
from league.partners import selfplay_partner
from league.policy import save_policy
from tomlconfig import toml_value

LEAGUE_FILE = "league.toml"   # the seed and budgets a league directory was trained with
# The [curriculum] keys a finished stage depends on, with the command-line option that sets each;
# ``iterations`` only decides how many self-play stages run.
RECORDED_KEYS = {"stage1_episodes": "--stage-episodes S1", "stage2_episodes": "--stage-episodes S2",
                 "selfplay_episodes": "--stage-episodes S3", "selfplay_past_share": "[curriculum] selfplay_past_share"}


@dataclass(frozen=True)
class Stage:
    name: str       # its directory under out
    stage: int      # 1, 2 or 3
    iteration: int  # self-play iteration (0 in stages 1 and 2)
    partner: str    # what C is, for the CSV and the progress bar
    episodes: int


def stages(cfg: CurriculumConfig) -> list[Stage]:
    plan = [Stage("stage1", 1, 0, "stationary", cfg.stage1_episodes),
            Stage("stage2", 2, 0, "bouncing", cfg.stage2_episodes)]
    plan += [Stage(f"selfplay_{k:02d}", 3, k, f"self (B after {'stage 2' if k == 1 else f'iteration {k - 1}'})",
                   cfg.selfplay_episodes) for k in range(1, cfg.iterations + 1)]
    return plan


def partner_factory(stage: Stage, frozen: list[Actor], past_share: float, num_arenas: int,
                    duel_config: DuelConfig) -> Callable[[int], Any]:
    """``seed -> C`` of a stage: its scripted partner, or in stage 3 :func:`selfplay_partner` with the latest
    of ``frozen`` and the ones before it."""
    if stage.stage == 3:
        latest, earlier = frozen[-1], frozen[:-1]
        return lambda s: selfplay_partner(latest, earlier, past_share, num_arenas, s, duel_config)
    return lambda s: make_policy(stage.partner, s, duel_config)


STAGE_COLUMNS = ("stage", "iteration", "partner", "episode", "total_episode", "env_steps", "win_rate",
                 "loss_rate", "draw_rate", "j_hat", "wall_s")


def train_league(config: LeagueConfig, seed: int, out: str | Path, *, duel_config: DuelConfig, quiet: bool = False,
                 on_stage: Callable[[Stage, TrainedRun], None] | None = None) -> Path:
    """Run (or resume) the whole curriculum into ``out``; returns the path of the final opponent:
    ``opponent.pt`` (stage 3), or ``hardening/opponent.pt`` after hardening rounds.

    ``on_stage(stage, trainer)`` is called after each stage (tests use it to stop part-way).
    """
    try:
        out = writable_dir(out)
    except RunDirError as err:
        raise TrainError(str(err)) from None
    with DirLock(out / ".league.lock", f"league directory {out}"):
        check_league(out, config.curriculum, seed)
        return _train_league(config, seed, out, quiet, duel_config, on_stage)


def stage_seed(seed: int, index: int) -> int:
    """The ``train-ego`` seed of the curriculum's stage ``index`` (0-based) for the league seed ``seed``."""
    return derive_seed(seed, index) % 2**31


def league_manifest(cfg: CurriculumConfig, seed: int) -> dict[str, Any]:
    """What ``league.toml`` records: the seed and the budgets of :data:`RECORDED_KEYS`."""
    return {"seed": seed, "curriculum": {key: getattr(cfg, key) for key in RECORDED_KEYS}}


def _named(differences: list[str]) -> list[str]:
    """``table.key (stored ..., requested ...)`` differences with the option that sets each key."""
    options = {"seed": "--seed", **{f"curriculum.{key}": option for key, option in RECORDED_KEYS.items()}}
    return [f"{options[key]} ({key}: {values[1:-1]})" if key in options else f"{key} {values}"
            for key, _, values in (d.partition(" ") for d in differences)]


def _stage_differences(out: Path, cfg: CurriculumConfig, seed: int) -> list[str]:
    """What the stages trained so far in a league directory without ``league.toml`` say differs: each
    stage's seed and episodes, as its ``config.toml`` records them."""
    differences: list[str] = []
    for index, stage in enumerate(stages(cfg)):
        run_dir = RunDir(out / stage.name)
        if not run_dir.config_path.is_file():
            continue
        run = run_dir.read_record().spec
        key = ("stage1_episodes", "stage2_episodes", "selfplay_episodes")[stage.stage - 1]
        if run.seed != stage_seed(seed, index):
            differences.append(f"--seed (seed: {stage.name} was trained with another seed than {seed})")
        if run.episodes != stage.episodes:
            differences.append(f"{RECORDED_KEYS[key]} (curriculum.{key}: {stage.name} was trained "
                               f"{run.episodes} episodes, requested {stage.episodes})")
    return list(dict.fromkeys(differences))


def check_league(out: Path, cfg: CurriculumConfig, seed: int) -> None:
    """Refuse, before anything is written, to resume a league directory trained with another seed or other
    budgets (league.toml, or for a directory from before it, its stages' configs); then record these."""
    path = out / LEAGUE_FILE
    requested = league_manifest(cfg, seed)
    try:
        if path.is_file():
            differences = _named(differing_keys(tomllib.loads(path.read_text()), requested))
        else:
            differences = _stage_differences(out, cfg, seed)
    except (tomllib.TOMLDecodeError, DamagedFileError) as err:
        raise TrainError(f"{out}: not readable as a league directory ({err}); delete it to start over") from None
    if differences:
        raise TrainError(f"{out} holds a league trained with other settings; refusing to resume (its finished "
                         f"stages would not be those settings'). Differences: " + "; ".join(differences)
                         + ". Use another --out, or delete it to start over.")
    lines = ["# What this league directory was trained with (league/curriculum.py); a rerun must match it.",
             f"seed = {seed}", "[curriculum]"]
    lines += [f"{key} = {toml_value(value)}" for key, value in requested["curriculum"].items()]
    atomic_write(path, ("\n".join(lines) + "\n").encode())


def _train_league(config: LeagueConfig, seed: int, out: Path, quiet: bool, duel_config: DuelConfig,
                  on_stage: Callable[[Stage, TrainedRun], None] | None) -> Path:
    previous: TrainedRun | None = None
    frozen: list[Actor] = []  # B after stage 2 and after each self-play iteration, oldest first
    episodes_so_far = 0
    share = config.curriculum.selfplay_past_share
    for index, stage in enumerate(stages(config.curriculum)):
        make_partner = partner_factory(stage, frozen, share, config.train.num_envs, duel_config)
        run = RunSpec(method="ppo", opponent=stage.partner, seed=stage_seed(seed, index),
                      episodes=stage.episodes, seat="b")
        trainer = train_ego(RunRecord(run, config.train, None, duel_config), out / stage.name, quiet=quiet,
                            make_opponent=make_partner,
                            init_learner=None if previous is None else previous.learner_state,
                            label=f"stage {stage.stage}" + (f" iteration {stage.iteration}" if stage.iteration
                                                           else f" vs {stage.partner}"))
        episodes_so_far += stage.episodes
        if stage.stage >= 2:
            frozen.append(trained_actor(trainer))
        if stage.stage == 3:
            save_policy(out / f"snapshot_{stage.iteration:02d}.pt", trained_actor(trainer), duel_config,
                        kind="snapshot", stage=3, iteration=stage.iteration, episodes=episodes_so_far)
        previous = trainer
        if on_stage is not None:
            on_stage(stage, trainer)
    assert previous is not None, "every curriculum has stages 1 and 2"
    opponent = out / "opponent.pt"
    save_policy(opponent, trained_actor(previous), duel_config, kind="opponent", stage=3,
                iteration=config.curriculum.iterations, episodes=episodes_so_far)
    write_stages_csv(config.curriculum, out)
    plot_stages(out / "stages.csv", out / "stages.png")
    if config.hardening.rounds:
        return train_hardening(config, seed, out / HARDENING_DIR, opponent, quiet=quiet, duel_config=duel_config)
    return opponent


def write_stages_csv(cfg: CurriculumConfig, out: Path) -> Path:
    """Every stage's ``eval.csv`` rows, tagged with stage and iteration, in curriculum order."""
    rows, offset = [], 0
    for stage in stages(cfg):
        columns = RunDir(out / stage.name).read_eval()
        for i, episode in enumerate(columns["episode"].astype(int)):
            rows.append({"stage": stage.stage, "iteration": stage.iteration, "partner": stage.partner,
                         "episode": episode, "total_episode": offset + episode,
                         "env_steps": int(columns["env_steps"][i]),
                         **{k: float(columns[k][i]) for k in STAGE_COLUMNS[6:]}})
        offset += stage.episodes
    return write_csv(out / "stages.csv", STAGE_COLUMNS, rows)


def plot_stages(csv_path: Path, png_path: Path) -> None:
    """Win, loss and draw rate against the current partner over the whole curriculum."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with csv_path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    x = [int(r["total_episode"]) for r in rows]
    figure = Figure(figsize=(10, 4))
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    for key, colour in (("win_rate", "tab:green"), ("loss_rate", "tab:red"), ("draw_rate", "tab:gray")):
        ax.plot(x, [float(r[key]) for r in rows], color=colour, lw=1.2, label=key.replace("_", " "))
    starts: dict[tuple[str, str], int] = {}
    for r in rows:
        starts.setdefault((r["stage"], r["iteration"]), int(r["total_episode"]))
    for (stage, iteration), start in starts.items():
        ax.axvline(start, color="black", lw=0.5, alpha=0.4)
        label = f"S{stage}" if stage != "3" else f"SP{iteration}"
        ax.text(start, 1.02, label, fontsize=7, transform=ax.get_xaxis_transform())
    ax.set_ylim(0, 1)
    ax.set_xlabel("training episodes of B (whole curriculum)")
    ax.set_ylabel("rate against the current partner")
    ax.set_title("Opponent curriculum: stage 1 still, stage 2 bouncing, stage 3 self-play", pad=16)
    ax.legend(loc="center right", fontsize=8)
    figure.tight_layout()
    figure.savefig(png_path, dpi=120)
