"""The grid of a study (docs/model.md §4): groups, seeds, presets, and ``study.toml``.

A group is a learner of ``agents.methods.METHODS`` or ``vbrs-beta<value>``: dynamic VBRS
with ``beta_max = value``, the Figure 5 sweep (docs/model.md §2.4, beta_max in {0.002,
0.01, 0.05}). The sweep point equal to the config's own ``[vbrs] beta_max`` (0.01 by
default) *is* the plain ``vbrs`` run, so it is not run twice: ``vbrs-beta0.01`` is read as
``vbrs``, and ``study.toml`` maps each dynamic-VBRS group to its beta_max for the report.

Layout of a study directory OUT: ``OUT/study.toml`` (this grid and the resolved
hyperparameters; a later sweep into the same OUT may add groups and seeds, which are
merged, but must keep the episodes, opponent and hyperparameters) and one run directory
per group and seed, ``OUT/<group>/seedNN/`` (agents/run/rundir.py).
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.config import differing_keys
from agents.methods import METHODS, EgoConfig, RunSpec, TrainError
from agents.opponents import opponent_factory, opponent_identity
from agents.run.record import RunRecord
from agents.vbrs import VBRSConfig
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED
from league.policy import load_opponent
from tomlconfig import ConfigError, TomlConfig, read_toml, toml_value

MAIN_METHODS = ("ppo", "pbrs", "rnd", "vbrs-fixed", "vbrs", "bsrs")   # the order of the paper's tables
BETA_MAX_SWEEP = (0.002, 0.01, 0.05)                                  # docs/model.md §2.4, Figure 5
BETA_PREFIX = "vbrs-beta"
ABLATION = re.compile(r"^(?P<method>.+)-(?P<key>[a-z_][a-z0-9_]*)=(?P<value>[^=]+)$")  # vbrs-l0=0.1
RERUN_SUFFIX = "-rerun"   # ppo-rerun: the method's runs again, unchanged, kept apart as a control
# docs/model.md §4.1: the hard study, the paper's five groups, three labelled ablations of dynamic VBRS
# and the control `ppo-rerun` (its fourth amendment).
HARD_METHODS = ("ppo", "pbrs", "rnd", "vbrs-fixed", "vbrs", "vbrs-l0=0.1", "vbrs-l0=0.03", "vbrs-beta0=beta_max",
                "ppo-rerun")
STUDY_FILE = "study.toml"


@dataclass(frozen=True)
class Preset:
    methods: tuple[str, ...]
    seeds: int
    episodes: int
    beta_max_sweep: tuple[float, ...]
    about: str
    precision: str = "fp32"   # the networks' precision, unless --precision or the --config file says one


PRESETS = {
    # bf16 on evidence: 10 seeds of ppo and of vbrs against `bouncing`, 2,000 episodes, in both
    # precisions (results/precision, README "Precision"): no paired difference (Wilcoxon p >= 0.38).
    "paper": Preset(MAIN_METHODS, 10, 20_000, BETA_MAX_SWEEP,
                    "docs/model.md §2.6 and §4: six methods x 10 seeds x 20,000 episodes, and the beta_max sweep, "
                    "bf16 networks", precision="bf16"),
    "hard": Preset(HARD_METHODS, 10, 20_000, (),
                   "docs/model.md §4.1: the paper's five methods and three labelled VBRS ablations (L_0 = 0.1, "
                   "0.03; beta_0 = beta_max) x 10 seeds x 20,000 episodes, bf16 networks, against the hardened "
                   "opponent", precision="bf16"),
    # Timed on this project's 2-core machine with cohorts: 2 min 27 s against `stationary` when idle,
    # 8 min 16 s beside two other jobs.
    "quick": Preset(MAIN_METHODS, 3, 200, BETA_MAX_SWEEP,
                    "the same grid at 3 seeds x 200 episodes (about 2.5 minutes on an idle 2-core machine): a "
                    "smoke test of the pipeline, not a result"),
}


class SweepError(ValueError):
    """A study request that cannot run (bad grid, a study of another grid, no ray); exit code 2."""


# --- groups ----------------------------------------------------------------------------

def beta_group(beta_max: float) -> str:
    """The directory of dynamic VBRS with this beta_max, e.g. ``vbrs-beta0.002``."""
    return f"{BETA_PREFIX}{beta_max:g}"


def ablation(name: str) -> tuple[str, str, float | str] | None:
    """``(method, key, value)`` of an ablation group ``<method>-<key>=<value>``: the method with one key
    of its table set to a number, or to the value of another key (``vbrs-beta0=beta_max``); None
    for another name. SweepError for a key the method's table does not have."""
    match = ABLATION.match(name)
    if match is None or match["method"] not in METHODS:
        return None
    method, key, text = match["method"], match["key"], match["value"]
    table = METHODS[method].config
    keys = [] if table is None else [f.name for f in dataclasses.fields(table)]
    if key not in keys:
        raise SweepError(f"group {name!r}: {method} has no key {key!r}" + (f" (its keys: {', '.join(keys)})"
                                                                          if keys else " (it has no table)"))
    if text in keys:
        return method, key, text
    try:
        return method, key, float(text)
    except ValueError:
        raise SweepError(f"group {name!r}: {text!r} is neither a number nor a key of [{METHODS[method].table}]"
                         ) from None


def method_table(group: str, config: EgoConfig) -> TomlConfig | None:
    """The method table a group's runs use: the config's, with the beta_max of a ``vbrs-beta<v>`` group
    or the key of an ablation group set."""
    method, beta = parse_group(group)
    table = config.method_config(method)
    varied = ablation(group)
    if beta is None and varied is None:
        return table
    assert table is not None, f"group {group!r} sets a key of {method}'s table, so it has one"
    if beta is not None:
        table = table.replace(beta_max=beta)
    elif varied is not None:
        _, key, value = varied
        try:
            table = table.replace(**{key: getattr(table, value) if isinstance(value, str) else value})
        except ConfigError as err:
            raise SweepError(f"group {group!r}: {err}") from None
    return table


def beta_max_of(table: TomlConfig | None) -> float:
    """The beta_max of a dynamic-VBRS group's table."""
    assert isinstance(table, VBRSConfig), f"dynamic VBRS reads [vbrs], not {table!r}"
    return table.beta_max


def rerun_of(name: str) -> str | None:
    """The method that a control group ``<method>-rerun`` trains again with nothing changed, else None."""
    method = name.removesuffix(RERUN_SUFFIX)
    return method if name.endswith(RERUN_SUFFIX) and method in METHODS else None


def parse_group(name: str) -> tuple[str, float | None]:
    """``(method, beta_max)`` of a group name; beta_max is None for a plain method, a control group
    or an ablation group (whose table sets it, ``method_table``)."""
    if name in METHODS:
        return name, None
    if (rerun := rerun_of(name)) is not None:
        return rerun, None
    varied = ablation(name)
    if varied is not None:
        return varied[0], None
    if name.startswith(BETA_PREFIX):
        try:
            value = float(name[len(BETA_PREFIX):])
        except ValueError:
            value = math.nan
        if math.isfinite(value) and value >= 0:
            return "vbrs", value
    raise SweepError(f"unknown method {name!r}: choose from {', '.join(METHODS)}, "
                     f"{BETA_PREFIX}<beta_max> (dynamic VBRS with that beta_max, e.g. {beta_group(0.002)}) or "
                     f"<method>-<key>=<value> (one key of the method's table set, e.g. vbrs-l0=0.1) or "
                     f"<method>{RERUN_SUFFIX} (the method again, a control kept apart, e.g. ppo{RERUN_SUFFIX})")


def canonical_groups(names: Iterable[str], vbrs_beta_max: float) -> list[str]:
    """Validated group names without repeats; ``vbrs-beta<v>`` with v = the config's beta_max
    is the plain ``vbrs`` run."""
    groups: list[str] = []
    for name in names:
        method, beta = parse_group(name)
        varied = ablation(name)
        if varied is not None:
            _, key, value = varied
            group = f"{method}-{key}={value if isinstance(value, str) else format(value, 'g')}"
        elif rerun_of(name) is not None:
            group = name
        else:
            group = "vbrs" if beta is not None and beta == vbrs_beta_max else (
                beta_group(beta) if beta is not None else method)
        if group not in groups:
            groups.append(group)
    return groups


def seed_dir(seed: int) -> str:
    return f"seed{seed:02d}"


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run; plain picklable values."""

    group: str
    record: RunRecord
    out: str             # absolute run directory
    opponent: str        # what the worker loads: a scripted name or an absolute path

    @property
    def run(self) -> RunSpec:
        return self.record.spec

    @property
    def name(self) -> str:
        return f"{self.group}/{seed_dir(self.run.seed)}"


# --- the grid --------------------------------------------------------------------------

@dataclass
class Grid:
    preset: str
    groups: list[str]
    seeds: list[int]
    episodes: int
    opponent: str
    config_path: str | None
    config: EgoConfig
    beta_max: dict[str, float] = field(default_factory=dict)   # dynamic-VBRS group -> beta_max
    env_config_path: str | None = None      # --env-config: an arena other than configs/duel2d.toml's
    duel_config: DuelConfig = field(default_factory=DuelConfig)
    opponent_sha256: str = ""               # the opponent's identity (agents.opponents.opponent_identity)

    def tasks(self, out: Path) -> list[RunTask]:
        opponent = self.opponent if self.opponent in SCRIPTED else str(Path(self.opponent).resolve())
        tasks = []
        for group in self.groups:
            method, _ = parse_group(group)
            method_cfg = method_table(group, self.config)
            for seed in self.seeds:
                run = RunSpec(method=method, opponent=self.opponent, seed=seed, episodes=self.episodes,
                              opponent_sha256=self.opponent_sha256)
                tasks.append(RunTask(group, RunRecord(run, self.config.train, method_cfg, self.duel_config),
                                     str((out / group / seed_dir(seed)).resolve()), opponent))
        return tasks


def make_grid(preset: str, *, methods: list[str] | None = None, seeds: list[int] | None = None,
              episodes: int | None = None, opponent: str, config_path: str | None = None,
              env_config_path: str | None = None, precision: str | None = None) -> Grid:
    """The groups and seeds of a preset, with the command line's overrides."""
    if preset not in PRESETS:
        raise SweepError(f"unknown preset {preset!r}: choose from {', '.join(PRESETS)}")
    spec = PRESETS[preset]
    try:
        config = EgoConfig.from_toml(config_path)
        if precision is None and (config_path is None or "precision" not in read_toml(Path(config_path))):
            precision = spec.precision
        if precision is not None:
            config = EgoConfig(config.train.replace(precision=precision), config.methods)
        duel_config = DuelConfig.from_toml(env_config_path)
    except ConfigError as err:
        raise SweepError(str(err)) from None
    vbrs_beta = beta_max_of(config.methods["vbrs"])
    if methods is None:
        names = list(spec.methods) + [beta_group(b) for b in spec.beta_max_sweep]
    else:
        names = methods
    groups = canonical_groups(names, vbrs_beta)
    if not groups:
        raise SweepError("no methods to run")
    overridden = methods is not None or seeds is not None or episodes is not None
    seeds = list(range(spec.seeds)) if seeds is None else seeds
    if not seeds:
        raise SweepError("no seeds to run")
    try:
        identity = opponent_identity(opponent_factory(opponent, duel_config, load_file=load_opponent))
    except TrainError as err:
        raise SweepError(str(err)) from None
    grid = Grid(f"{preset}, overridden" if overridden else preset, groups, seeds,
                spec.episodes if episodes is None else episodes, opponent, config_path, config,
                env_config_path=env_config_path, duel_config=duel_config, opponent_sha256=identity)
    for group in groups:
        if parse_group(group)[0] == "vbrs":
            grid.beta_max[group] = beta_max_of(method_table(group, config))
    try:
        grid.tasks(Path("."))  # every method table accepts its beta_max, every RunSpec its values
    except ConfigError as err:
        raise SweepError(str(err)) from None
    return grid


# --- study.toml ------------------------------------------------------------------------

def _hyperparameters(config: EgoConfig) -> dict[str, Any]:
    """The resolved hyperparameters as TOML would read them back (tuples as lists)."""
    text = "\n".join([config.train.to_toml()] + [f"[{name}]\n{cfg.to_toml()}" for name, cfg in config.methods.items()])
    return tomllib.loads(text)


def study_document(grid: Grid) -> dict[str, Any]:
    return {"preset": grid.preset, "methods": grid.groups, "seeds": grid.seeds, "episodes": grid.episodes,
            "opponent": grid.opponent, "opponent_sha256": grid.opponent_sha256,
            "config": grid.config_path or "", "beta_max": dict(grid.beta_max),
            "hyperparameters": _hyperparameters(grid.config), "env": env_changes(grid.duel_config)}


def env_changes(duel_config: DuelConfig) -> dict[str, Any]:
    """The arena's keys that differ from configs/duel2d.toml's, as TOML reads them back."""
    default = DuelConfig()
    return tomllib.loads("\n".join(f"{k} = {toml_value(v)}" for k, v in duel_config.to_dict().items()
                                   if v != getattr(default, k)))


def render_study(doc: dict[str, Any]) -> str:
    lines = ["# The grid of a `duel2d-league sweep` (study/grid.py); `duel2d-league report` reads it.",
             "# methods: directories OUT/<method>/seedNN; vbrs-beta<v> is dynamic VBRS with beta_max = v.",
             f"preset = {toml_value(doc['preset'])}",
             f"methods = {toml_value(doc['methods'])}",
             f"seeds = {toml_value(doc['seeds'])}",
             f"episodes = {toml_value(doc['episodes'])}",
             f"opponent = {toml_value(doc['opponent'])}",
             f"opponent_sha256 = {toml_value(doc['opponent_sha256'])}  # its weights ('': a scripted opponent)",
             f"config = {toml_value(doc['config'])}  # the --config file "
             "('': the built-in defaults of configs/ego.toml)",
             "",
             "# beta_max of each dynamic-VBRS group (the beta_max sweep of docs/model.md §2.4; the plain `vbrs`",
             "# run is the sweep's point at the config's own beta_max and is not run twice)",
             "[beta_max]"]
    lines += [f"{toml_value(group)} = {toml_value(value)}" for group, value in doc["beta_max"].items()]
    if doc.get("env"):
        lines += ["", "# the arena's keys that differ from configs/duel2d.toml (--env-config)", "[env]"]
        lines += [f"{key} = {toml_value(value)}" for key, value in doc["env"].items()]
    lines += ["", "# the resolved hyperparameters every run of this study uses", "[hyperparameters]"]
    hyper = doc["hyperparameters"]
    lines += [f"{key} = {toml_value(value)}" for key, value in hyper.items() if not isinstance(value, dict)]
    for table, values in hyper.items():
        if isinstance(values, dict):
            lines += ["", f"[hyperparameters.{table}]"] + [f"{k} = {toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def merged_preset(old: dict[str, Any], merged: dict[str, Any], grid: Grid) -> str:
    """The name of a merged study's preset: a preset's whole grid, run by this sweep after a part of
    it (``--methods ppo`` first, then the preset), is that preset; a part of one preset is
    ``<preset>, overridden``; studies of two presets are ``mixed``."""
    base = grid.preset.removesuffix(", overridden")
    if old.get("preset", "").removesuffix(", overridden") != base:
        return "mixed"
    whole = (grid.preset == base and set(merged["methods"]) == set(grid.groups)
             and merged["seeds"] == grid.seeds and merged["episodes"] == grid.episodes)
    return base if whole else f"{base}, overridden"


def merge_study(out: Path, grid: Grid) -> dict[str, Any]:
    """The study document to write: this grid, merged with the groups and seeds of an existing
    study.toml of the same opponent (a scripted name, or an opponent file's weights sha256, however its
    path is spelled now) and hyperparameters and as many episodes or fewer (a longer request extends the
    runs; else SweepError)."""
    doc = study_document(grid)
    path = out / STUDY_FILE
    if not path.exists():
        return doc
    try:
        old = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise SweepError(f"{path} is not readable as a study file ({err}); move it away to start a new study"
                         ) from None
    # An opponent file is known by its weights: its path may be spelled another way, or the study moved.
    by_weights = bool(doc["opponent_sha256"]) and old.get("opponent_sha256") == doc["opponent_sha256"]
    conflicts = [f"{key} (stored {old.get(key)!r}, requested {doc[key]!r})" for key in ("episodes", "opponent")
                 if old.get(key) != doc[key] and not (key == "episodes" and isinstance(old.get(key), int)
                                                      and doc[key] > old[key])  # longer: the runs are extended
                 and not (key == "opponent" and by_weights)]
    if old.get("opponent_sha256", doc["opponent_sha256"]) != doc["opponent_sha256"]:
        conflicts.append(f"opponent_sha256 (stored {old['opponent_sha256']!r}, requested {doc['opponent_sha256']!r}: "
                         f"the opponent file holds other weights)")
    if old.get("env", {}) != doc["env"]:
        conflicts.append(f"env (stored {old.get('env', {})!r}, requested {doc['env']!r})")
    conflicts += ["hyperparameters." + d for d in differing_keys(old.get("hyperparameters", {}),
                                                                  doc["hyperparameters"])]
    conflicts += [f"beta_max of {g} (stored {old['beta_max'][g]!r}, requested {v!r})"
                  for g, v in doc["beta_max"].items() if g in old.get("beta_max", {}) and old["beta_max"][g] != v]
    if conflicts:
        raise SweepError(f"{out} holds a study of another grid; refusing to mix them. Differences: "
                         + "; ".join(conflicts) + ". Use another --out.")
    doc["methods"] = list(old.get("methods", [])) + [g for g in doc["methods"] if g not in old.get("methods", [])]
    doc["seeds"] = sorted(set(old.get("seeds", [])) | set(doc["seeds"]))
    doc["beta_max"] = {**old.get("beta_max", {}), **doc["beta_max"]}
    if old.get("preset") != doc["preset"]:
        doc["preset"] = merged_preset(old, doc, grid)
    if old.get("config", "") != doc["config"]:
        doc["config"] = old.get("config", "") or doc["config"]
    return doc
