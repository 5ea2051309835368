"""``duel2d-league report STUDY``: Tables 2 and 3 and the figures of docs/model.md §4, from a sweep's runs.

A study directory holds ``study.toml`` (written by ``duel2d-league sweep``) and, for each
method (group) and seed, ``<group>/seedNN/eval.csv``; the report needs only those CSV files
(``study.toml`` and each run's ``config.toml`` add the expected grid and run length).
It writes ``REPORT.md`` and its PNG figures into the study directory:

- Table 2: per method, the final win rate (mean of each seed's last 10 evaluation points)
  over seeds: mean, 95% t-interval, SD (ddof=1), number of seeds;
- Table 3: each method against ``ppo`` on seed-paired final win rates (paired by seed
  number): two-sided Wilcoxon signed-rank test, Cohen's d_z, stars; Table 3b the same for
  each VBRS variant (fixed beta, the beta_max sweep) against dynamic ``vbrs``;
- the aggregate view (rliable): IQM and probability of improvement over ``ppo``;
- Table 4: learning speed (areas under the win-rate curve, episodes to 0.5 / 0.8 / 0.95) and
  Table 5: final draw rate and J_hat, each against ``ppo`` as in Table 3;
- the dynamic schedule: mean c_k and beta_k / beta_max of each dynamic-VBRS group;
- the wall time of each method's runs;
- figures: win-rate curves (mean and 95% t-interval band over seeds) against training
  episodes, zooms of the first and last 4,000 episodes (a fifth of the run when runs are
  shorter than the paper's 20,000, at least three evaluation points), beta of dynamic VBRS,
  the beta_max sweep, J_hat. Table 4's and the schedule's "first episodes" are the first
  zoom's window, so that tables and figures speak of the same episodes.

A partial study is reported as far as it goes: missing methods and seeds are named, runs
that have not reached their last evaluation are left out of tables and figures (and
named), and a test without at least two paired seeds is skipped with its reason. A damaged
run (agents/rundir.py says what damage is: a rate outside [0, 1], rates that do not sum to 1,
a row cut short, ...) is another matter: the report refuses the study, naming each damaged
file and line, unless ``--skip-damaged`` leaves those runs out, which the report then says.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.methods import METHODS
from agents.progress import hms
from agents.rundir import EVAL_FILE, DamagedFileError, RunDir
from agents.vbrs import VBRSConfig
from duel2d.scripted import SCRIPTED
from study import stats
from study.grid import MAIN_METHODS, STUDY_FILE, SweepError, ablation, parse_group

SEED_DIR = re.compile(r"^seed(\d+)$")
BASELINE = "ppo"
VBRS_BASELINE = "vbrs"   # what fixed beta and the beta_max sweep vary
PAPER_EPISODES, ZOOM_EPISODES = 20_000, 4_000
DEFAULT_BETA_MAX = VBRSConfig().beta_max   # for a `vbrs` run whose config is not at hand
REPORT_FILE = "REPORT.md"


class StudyError(ValueError):
    """The directory is not a study; exit code 2."""


# --- reading ---------------------------------------------------------------------------

@dataclass
class RunData:
    group: str
    seed: int
    path: Path
    columns: dict[str, np.ndarray]
    target: int | None          # training episodes the run was asked for, where known
    done: bool                  # every evaluation point of the run is there (agents/rundir.py)
    wall_s: float | None = None  # its training time so far, across resumes (train.csv), where known
    opponent: tuple[str, str | None] = ("unknown", None)   # see opponent_of
    config: dict[str, Any] = field(default_factory=dict)   # its config.toml, where it has one

    @property
    def episodes(self) -> np.ndarray:
        return self.columns["episode"]

    @property
    def last_episode(self) -> int:
        return int(self.episodes[-1]) if self.episodes.size else -1

    @property
    def eval_every(self) -> int | None:
        return int(self.episodes[1] - self.episodes[0]) if self.episodes.size > 1 else None

    @property
    def finished(self) -> bool:
        """Whether the run has its last evaluation (true when the run length is not known)."""
        return self.done and self.episodes.size > 0


@dataclass
class Study:
    root: Path
    meta: dict[str, Any]
    runs: dict[str, dict[int, RunData]]     # group -> seed -> run
    groups: list[str]                       # expected and found, in report order
    seeds: list[int]                        # expected and found
    damaged: dict[str, dict[int, str]] = field(default_factory=dict)   # group -> seed -> what is wrong

    def finished(self, group: str) -> dict[int, RunData]:
        return {s: r for s, r in sorted(self.runs.get(group, {}).items()) if r.finished}


def _from_train(run_dir: RunDir, episodes: np.ndarray) -> tuple[dict[str, np.ndarray], float | None]:
    """What train.csv adds: dynamic VBRS's confidence c_k at the evaluation episodes (linear
    between updates) as the column ``confidence``, where the run has it, and the run's wall time."""
    try:
        train = run_dir.read_train() if run_dir.train_path.exists() else {}
    except DamagedFileError:
        return {}, None
    wall_s = float(train["wall_s"][-1]) if "wall_s" in train and train["wall_s"].size else None
    if "confidence" not in train or not train["confidence"].size or not episodes.size:
        return {}, wall_s
    return {"confidence": np.interp(episodes, train["episodes"], train["confidence"])}, wall_s


def opponent_of(config: dict, meta: dict) -> tuple[str, str | None]:
    """A run's opponent: its config.toml's ``[run] opponent`` and ``opponent_sha256`` (None where
    the run predates that key; "" for a scripted opponent), else study.toml's opponent."""
    run = config.get("run", {})
    if isinstance(run.get("opponent"), str):
        sha = run.get("opponent_sha256")
        return run["opponent"], sha if isinstance(sha, str) else None
    return (meta["opponent"], None) if isinstance(meta.get("opponent"), str) else ("unknown", None)


def describe_opponent(identity: tuple[str, str | None]) -> str:
    name, sha = identity
    if sha:
        return f"`{name}` (weights sha256 {sha})"
    return f"`{name}`" + (" (no sha256 recorded)" if sha is None and name not in SCRIPTED else "")


def opponents(study: Study) -> dict[tuple[str, str | None], list[str]]:
    """Each opponent of the finished runs, the runs the tables hold, with those runs (``group/seedNN``)."""
    found: dict[tuple[str, str | None], list[str]] = {}
    for group in study.groups:
        for seed, run in study.finished(group).items():
            found.setdefault(run.opponent, []).append(f"{group}/seed{seed:02d}")
    return found


def check_one_opponent(study: Study) -> None:
    """StudyError where the finished runs were trained against more than one opponent."""
    found = opponents(study)
    if len(found) > 1:
        raise StudyError(f"{study.root}: the finished runs have {len(found)} opponents; refusing to mix them in "
                         f"one table: " + "; ".join(f"{describe_opponent(o)}: {', '.join(names)}"
                                                    for o, names in found.items()))


def _group_order(name: str) -> tuple:
    try:
        method, beta = parse_group(name)
    except SweepError:
        return (2, 0.0, name)
    if beta is None:
        return (0, float(MAIN_METHODS.index(method)) if method in MAIN_METHODS else 99.0, name)
    return (1, beta, name)


def load_study(root: str | Path) -> Study:
    root = Path(root)
    if not root.is_dir():
        raise StudyError(f"{root}: no such directory")
    meta: dict[str, Any] = {}
    study_file = root / STUDY_FILE
    if study_file.is_file():
        try:
            meta = tomllib.loads(study_file.read_text())
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise StudyError(f"{study_file}: not readable ({err})") from None
    csvs = sorted(p / EVAL_FILE for p in root.glob("*/seed*") if SEED_DIR.match(p.name)
                  and ((p / EVAL_FILE).exists() or RunDir(p).config_path.exists()))
    if not meta and not csvs:
        raise StudyError(f"{root} is not a study: it has neither {STUDY_FILE} nor any <method>/seedNN/eval.csv "
                         f"(run duel2d-league sweep --out {root} first)")
    study_episodes = meta.get("episodes") if isinstance(meta.get("episodes"), int) else None
    runs: dict[str, dict[int, RunData]] = {}
    damaged: dict[str, dict[int, str]] = {}
    beta_max = dict(meta.get("beta_max", {}))
    for path in csvs:
        group, seed = path.parent.parent.name, int(SEED_DIR.match(path.parent.name).group(1))
        run_dir = RunDir(path.parent)
        status = run_dir.status(episodes=study_episodes)  # the sweep's own test of a finished, intact run
        if status.kind == "damaged":
            damaged.setdefault(group, {})[seed] = status.note.replace(f"{run_dir.path}{os.sep}", "")
            continue
        columns = run_dir.read_eval(study_episodes)
        extra, wall_s = _from_train(run_dir, columns["episode"])
        columns.update(extra)
        target = run_dir.run_length(study_episodes)[0]
        config = run_dir.read_config() if run_dir.config_path.exists() else {}   # status read it: it is TOML
        runs.setdefault(group, {})[seed] = RunData(group, seed, path.parent, columns, target, status.kind == "done",
                                                   wall_s, opponent_of(config, meta), config)
        vbrs = config.get("vbrs", {})
        if group not in beta_max and isinstance(vbrs.get("beta_max"), (int, float)):
            try:
                method, beta = parse_group(group)
            except SweepError:
                method, beta = None, None
            if method == "vbrs":
                beta_max[group] = float(vbrs["beta_max"])
    for group in runs:  # without study.toml and config.toml: the name says it (docs/model.md's 0.01 for vbrs)
        try:
            method, beta = parse_group(group)
        except SweepError:
            continue
        if method == "vbrs":
            beta_max.setdefault(group, DEFAULT_BETA_MAX if beta is None else beta)
    meta["beta_max"] = beta_max
    expected = [g for g in meta.get("methods", []) if isinstance(g, str)]
    found = set(runs) | set(damaged)
    groups = expected + sorted((g for g in found if g not in expected), key=_group_order)
    seeds = sorted({s for s in meta.get("seeds", []) if isinstance(s, int)}
                   | {s for g in (*runs.values(), *damaged.values()) for s in g})
    return Study(root, meta, runs, groups, seeds, damaged=damaged)


# --- tables ----------------------------------------------------------------------------

def final_rates(study: Study, last: int, column: str = "win_rate") -> dict[str, dict[int, float]]:
    """Group -> seed -> final value of an eval.csv column (the win rate by default), over finished runs."""
    return {g: {s: stats.final_value(r.columns[column], last) for s, r in study.finished(g).items()}
            for g in study.groups}


def table2(rates: dict[str, dict[int, float]]) -> dict[str, stats.Summary]:
    return {g: stats.summarize([v for _, v in sorted(by_seed.items())]) for g, by_seed in rates.items()}


def table3(rates: dict[str, dict[int, float]], baseline: str = BASELINE
           ) -> dict[str, tuple[list[int], stats.PairedTest | None, str | None]]:
    """Group -> (paired seeds, the test or None, why it was skipped)."""
    base = rates.get(baseline, {})
    rows = {}
    for group, by_seed in rates.items():
        if group == baseline:
            continue
        paired = sorted(set(by_seed) & set(base))
        if not base:
            rows[group] = (paired, None, f"no finished `{baseline}` runs to pair with")
            continue
        if not by_seed:
            rows[group] = (paired, None, "no finished runs")
            continue
        if len(paired) < 2:
            rows[group] = (paired, None, f"{len(paired)} seed(s) paired with `{baseline}` by seed number: "
                                         f"a paired test needs at least 2")
            continue
        test = stats.paired_test([by_seed[s] for s in paired], [base[s] for s in paired])
        rows[group] = (paired, test, test.reason)
    return rows


def vbrs_variants(groups: list[str]) -> list[str]:
    """The groups that vary dynamic VBRS (fixed beta, the beta_max sweep): those whose method
    reads the ``[vbrs]`` table, other than ``vbrs`` itself."""
    return [g for g in groups if g != VBRS_BASELINE and METHODS[parse_group(g)[0]].table == VBRS_BASELINE]


def adjusted(tests: dict[Any, stats.PairedTest | None]) -> dict[Any, float]:
    """Holm-adjusted p of each test of one table (nan where it was skipped), the table its family."""
    keys = list(tests)
    raw = [t.p_value if t is not None and t.reason is None else math.nan for t in tests.values()]
    return dict(zip(keys, stats.holm(raw)))


def holm_note(tests: int) -> str:
    return (f"p (Holm): Holm's step-down adjustment over the family of this table's {plural(tests, 'test')} "
            f"(the skipped ones not counted), which holds the chance of any false positive among them at the "
            f"level it is read at.")


def render_paired(title: str, tests: dict, groups: list[str], baseline: str) -> list[str]:
    """A Table 3: each group's seed-paired test against ``baseline``, skipped ones with why."""
    out = ["", f"## {title}", "",
           "| method | pairs | mean difference | W | p (two-sided) | p (Holm) | d_z | sig. |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    notes = []
    shown = [g for g in groups if g != baseline and g in tests]
    holm = adjusted({g: tests[g][1] for g in shown})
    for group in shown:
        paired, test, reason = tests[group]
        if test is None or reason is not None:
            diff = _f(test.mean_diff, "+.3f") if test is not None else "n/a"
            out.append(f"| `{group}` | {len(paired)} | {diff} | n/a | n/a | n/a | "
                       f"{stats.format_dz(test)} | skipped |")
            notes.append(f"`{group}`: {reason}")
            continue
        out.append(f"| `{group}` | {test.n} | {_f(test.mean_diff, '+.3f')} | {test.statistic:g} | "
                   f"{test.p_value:.4g} | {holm[group]:.4g} | {stats.format_dz(test)} | {test.stars} |")
        if test.nonzero < test.n:
            notes.append(f"`{group}`: {test.n - test.nonzero} zero difference(s) dropped by the test "
                         f"(ranks over {test.nonzero} pairs)")
    if baseline not in groups:
        notes.append(f"no `{baseline}` runs: nothing to test against")
    out += ["", f"Differences: method - {baseline}, per seed. `scipy.stats.wilcoxon(d, alternative='two-sided')` "
                "(exact distribution for small samples; zero differences dropped); d_z = mean(d) / SD(d), "
                "ddof = 1, undefined where SD(d) is zero up to rounding (<= 1e-12 max(1, |mean(d)|)); "
                "* p < 0.05, ** p < 0.01 (raw p). " + holm_note(len([p for p in holm.values() if math.isfinite(p)]))]
    return out + ([""] + [f"- {line}" for line in notes] if notes else [])


# --- the aggregate view (rliable) -------------------------------------------------------

BOOTSTRAP_REPS = 2000


def render_aggregate(rates: dict[str, dict[int, float]]) -> list[str]:
    """The interquartile mean of each method's final win rates and the probability that it
    improves on ppo, each with a 95% stratified-bootstrap interval (Agarwal et al., 2021; the
    ``rliable`` library, the ``report`` extra; seeded, so a report is reproducible)."""
    out = ["", "## Aggregate view: IQM and probability of improvement", ""]
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError:
        return out + ["Not computed: needs the `rliable` library (`pip install -e '.[report]'`)."]
    scores = {g: np.array([[v] for _, v in sorted(by_seed.items())]) for g, by_seed in rates.items() if by_seed}
    if not scores:
        return out + ["No finished runs."]
    def estimate(entries: dict, func) -> tuple[dict, dict]:
        # rliable 1.2 hands arch its RandomState through a deprecated keyword, and arch then draws part
        # of the bootstrap from numpy's global RNG: seed that too, one entry at a time, and put it back.
        points, intervals = {}, {}
        saved = np.random.get_state()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FutureWarning)
                for key, value in entries.items():
                    np.random.seed(0)
                    point, interval = rly.get_interval_estimates({key: value}, func, reps=BOOTSTRAP_REPS,
                                                                 random_state=np.random.RandomState(0))
                    points[key], intervals[key] = point[key], interval[key]
        finally:
            np.random.set_state(saved)
        return points, intervals

    iqm, iqm_ci = estimate(scores, lambda x: np.array([metrics.aggregate_iqm(x)]))
    pairs = {g: (scores[g], scores[BASELINE]) for g in scores if g != BASELINE and BASELINE in scores}
    probs, prob_ci = estimate(pairs, metrics.probability_of_improvement)
    out += [f"Final win rates (one task, the frozen opponent): `rliable`, {BOOTSTRAP_REPS} stratified bootstrap "
            f"resamples of the runs, percentile intervals, seed 0. P(X > {BASELINE}) is the probability that a run of "
            f"X beats a run of {BASELINE} (ties count half).", "",
            f"| method | runs | IQM | 95% interval | P(X > {BASELINE}) | 95% interval |",
            "| --- | --- | --- | --- | --- | --- |"]
    for group, values in scores.items():
        low, high = iqm_ci[group][:, 0]
        cells = [f"`{group}`", str(len(values)), _f(float(iqm[group][0])), f"[{_f(low)}, {_f(high)}]"]
        if group in probs:
            p_low, p_high = prob_ci[group][:, 0]
            cells += [_f(float(probs[group])), f"[{_f(p_low)}, {_f(p_high)}]"]
        else:
            cells += ["-", "-"]
        out.append("| " + " | ".join(cells) + " |")
    return out


# --- learning speed (Table 4) ------------------------------------------------------------

SPEED_THRESHOLDS = (0.5, 0.8, 0.95)
SPEED_POINTS = 5   # the moving mean of "episodes to X": a point and the 4 before it, 250 episodes at e = 50
# The moving mean of rates that reach X exactly may land a rounding error below it (0.95 as a sum of
# five rates / 5); rates of 50-game evaluations differ by 1/250 in such a mean, far above this.
SPEED_ROUNDING = 1e-9


def learning_speed(run: RunData, window: float) -> dict[str, float]:
    """A run's learning-speed measures: the mean win rate over the evaluation points within the
    first ``window`` episodes and over the whole run (areas under the win-rate curve), and the
    episodes to each threshold X: the first evaluation point at which the mean win rate of that
    point and the ``SPEED_POINTS - 1`` before it is at or above X (the run's length if none is).
    One 50-game evaluation at X would be noise as much as skill; five in a row are steadier."""
    episodes, wins = run.episodes, run.columns["win_rate"]
    measures = {"auc_first": float(wins[episodes <= window].mean()), "auc_all": float(wins.mean())}
    length = float(run.target if run.target is not None else run.last_episode)
    trailing = np.convolve(wins, np.ones(SPEED_POINTS) / SPEED_POINTS, mode="valid")  # [k]: points k..k+4
    for threshold in SPEED_THRESHOLDS:
        reached = np.flatnonzero(trailing >= threshold - SPEED_ROUNDING)
        measures[f"to_{threshold:g}"] = float(episodes[reached[0] + SPEED_POINTS - 1]) if reached.size else length
        measures[f"missed_{threshold:g}"] = float(not reached.size)
    return measures


def _span(study: Study, intervals: int) -> str:
    """``, i.e. 250 episodes`` for ``intervals`` evaluation intervals of the study's runs, where one spacing is known."""
    every = {r.eval_every for g in study.groups for r in study.finished(g).values() if r.eval_every}
    return f", i.e. {(intervals + 1) * every.pop():,} episodes" if len(every) == 1 else ""


def speed_measures(study: Study, window: float) -> dict[str, dict[str, dict[int, float]]]:
    """Measure -> group -> seed -> value, over finished runs."""
    table: dict[str, dict[str, dict[int, float]]] = {}
    for group in study.groups:
        for seed, run in study.finished(group).items():
            for name, value in learning_speed(run, window).items():
                table.setdefault(name, {g: {} for g in study.groups})[group][seed] = value
    return table


def render_table4(study: Study) -> list[str]:
    zoom = early_window(study)
    window = zoom.width
    scaled = " (the early zoom figure's window; its caption says why)" if zoom.first_note else ""
    table = speed_measures(study, window)
    if not table:
        return ["", "## Table 4: learning speed", "", "No finished runs."]
    labels = {"auc_first": f"mean win rate, first {window:,.0f} episodes",
              "auc_all": "mean win rate, whole run",
              **{f"to_{t:g}": f"episodes to a win rate of {t:g}" for t in SPEED_THRESHOLDS}}
    out = ["", "## Table 4: learning speed", "",
           f"Per run: the mean of its win rates over the evaluation points in the first {window:,.0f} episodes{scaled} "
           "and over the whole run (the area under its win-rate curve), and its episodes to a win rate of 0.5, 0.8 "
           f"and 0.95: the first evaluation point at which the trailing {SPEED_POINTS}-point moving mean of its win "
           f"rate (that point and the {SPEED_POINTS - 1} before it{_span(study, SPEED_POINTS - 1)}) is at or above "
           "the threshold, steadier than a single evaluation (a run that never got there counts as its length; "
           f"the column `not reached` counts those runs). Each method against `{BASELINE}` as in Table 3: seed-paired Wilcoxon, d_z, stars.",
           "", "| method | measure | seeds | mean | not reached | difference to ppo | p | p (Holm) | d_z | sig. |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows, tests = measure_rows(study.groups, table, labels, not_reached=True)
    return out + rows + ["", holm_note(tests) + " Stars on the raw p."]


def measure_rows(groups: list[str], table: dict[str, dict[str, dict[int, float]]], labels: dict[str, str],
                 not_reached: bool = False) -> tuple[list[str], int]:
    """Table rows of per-run measures (measure -> group -> seed), each method against ``ppo`` as in
    Table 3, with Holm's adjustment over every test of the table, and how many tests that is; with
    ``not_reached``, a column that counts the runs ``missed_X`` of each ``to_X`` (episodes to a
    threshold), "-" for other measures."""
    cells_of, tests = {}, {}
    for group in groups:
        for key, label in labels.items():
            by_seed = table[key][group]
            if not by_seed:
                continue
            episodes = key.startswith("to_")
            mean = float(np.mean(list(by_seed.values())))
            cells = [f"`{group}`", label, str(len(by_seed)), _f(mean, ",.0f" if episodes else ".3f")]
            if not_reached:
                cells.append(str(int(sum(table[f"missed_{key[3:]}"][group].values()))) if episodes else "-")
            cells_of[group, key] = cells
            if group != BASELINE:
                tests[group, key] = table3({group: by_seed, BASELINE: table[key].get(BASELINE, {})})[group][1]
    holm = adjusted(tests)
    out = []
    for (group, key), cells in cells_of.items():
        test = tests.get((group, key))
        spec = "+,.0f" if key.startswith("to_") else "+.3f"
        if group == BASELINE:
            cells += ["-", "-", "-", "-", ""]
        elif test is None or test.reason is not None:
            cells += [_f(test.mean_diff, spec) if test is not None else "n/a", "n/a", "n/a",
                      stats.format_dz(test), "skipped"]
        else:
            cells += [_f(test.mean_diff, spec), f"{test.p_value:.4g}", f"{holm[group, key]:.4g}",
                      stats.format_dz(test), test.stars]
        out.append("| " + " | ".join(cells) + " |")
    return out, sum(math.isfinite(p) for p in holm.values())


def render_table5(study: Study, last: int) -> list[str]:
    """The final draw rate and J_hat, each method against ``ppo``: whether a method that wins as
    often (or more) scores less preset reward, the paper's Figure 6."""
    table = {column: final_rates(study, last, column) for column in ("draw_rate", "j_hat")}
    out = ["", "## Table 5: final draw rate and J_hat", "",
           f"Per run: the mean of its last {last} evaluation points, as for the final win rate. J_hat is the mean "
           "discounted return under the preset reward r (docs/model.md §4). Each method against "
           f"`{BASELINE}` as in Table 3.",
           "", "| method | measure | seeds | mean | difference to ppo | p | p (Holm) | d_z | sig. |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows, tests = measure_rows(study.groups, table, {"draw_rate": "final draw rate", "j_hat": "final J_hat"})
    return out + rows + ["", holm_note(tests) + " Stars on the raw p."]


# --- figures ---------------------------------------------------------------------------

def curve(runs: list[RunData], column: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Mean and 95% t-interval over seeds at the evaluation episodes every run has."""
    runs = [r for r in runs if column in r.columns and r.episodes.size]
    if not runs:
        return None
    common = runs[0].episodes
    for run in runs[1:]:
        common = np.intersect1d(common, run.episodes)
    if not common.size:
        return None
    values = np.stack([r.columns[column][np.searchsorted(r.episodes, common)] for r in runs])
    mean = values.mean(axis=0)
    bands = np.array([stats.t_interval(values[:, i]) for i in range(common.size)])
    return common, mean, bands[:, 0], bands[:, 1]


@dataclass
class Figure:
    file: str
    caption: str


class Plotter:
    def __init__(self, study: Study):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        self.plt = plt
        self.study = study
        palette = plt.get_cmap("tab10").colors
        self.colors = {g: palette[i % len(palette)] for i, g in enumerate(study.groups)}

    def draw(self, file: str, series: list[tuple[str, str]], column: str, ylabel: str, title: str,
             xlim: tuple[float, float] | None = None, ylim: tuple[float, float] | None = None,
             within: tuple[float, float] | None = None) -> bool:
        """One line and band per (group, label); bands clipped to ``within`` (a rate's [0, 1]);
        False when nothing could be drawn."""
        fig, ax = self.plt.subplots(figsize=(8, 4.8))
        drawn = False
        for group, label in series:
            runs = list(self.study.finished(group).values())
            result = curve(runs, column)
            if result is None:
                continue
            x, mean, low, high = result
            if xlim is not None:
                keep = (x >= xlim[0]) & (x <= xlim[1])
                x, mean, low, high = x[keep], mean[keep], low[keep], high[keep]
                if not x.size:
                    continue
            color = self.colors.get(group)
            marker = "o" if x.size <= 25 else None
            ax.plot(x, mean, color=color, marker=marker, markersize=3, lw=1.4, label=f"{label} (n={len(runs)})")
            if within is not None:
                low, high = np.clip(low, *within), np.clip(high, *within)
            if np.isfinite(low).any():
                ax.fill_between(x, low, high, color=color, alpha=0.18, lw=0)
            drawn = True
        if drawn:
            ax.set_xlabel("training episodes")
            ax.set_ylabel(ylabel)
            ax.set_title(title)
            if xlim is not None:
                ax.set_xlim(*xlim)
            if ylim is not None:
                ax.set_ylim(*ylim)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            fig.tight_layout()
            fig.savefig(self.study.root / file, dpi=110)
        self.plt.close(fig)
        return drawn


def run_length(study: Study) -> int:
    targets = [r.target for g in study.groups for r in study.finished(g).values() if r.target]
    if targets:
        return max(targets)
    ends = [r.last_episode for g in study.groups for r in study.finished(g).values()]
    return max(ends, default=0)


@dataclass(frozen=True)
class Window:
    """The early and late windows of a study: Table 4's and the schedule table's first ``width``
    episodes, and the zoom figures on the first and the last ``width``."""

    width: float
    length: int          # the runs' length: the late window is (length - width, length]
    first_note: str = ""  # what the captions add for runs shorter than the paper's
    last_note: str = ""


def early_window(study: Study) -> Window:
    """The paper's 4,000 of 20,000 episodes; a fifth of the run for shorter runs, widened to two
    evaluation intervals (three points) if that is narrower, and never past the run's end."""
    length = run_length(study)
    if not length or length >= PAPER_EPISODES:
        return Window(float(ZOOM_EPISODES), length)
    fifth = length * ZOOM_EPISODES / PAPER_EPISODES
    width = fifth
    every = min((r.eval_every for g in study.groups for r in study.finished(g).values() if r.eval_every),
                default=None)
    widen = bool(every) and fifth < 2 * every
    head = (f" These runs have {length:,} episodes, shorter than the paper's {PAPER_EPISODES:,}, so the window "
            f"{'would be' if widen else 'is'} the same fraction of the run ({ZOOM_EPISODES:,}/{PAPER_EPISODES:,}): "
            f"its {{}} fifth, {fifth:,.0f} episodes")
    tail = "."
    if widen:
        width = float(min(2 * every, length))
        reach = "so that it holds three" if width == 2 * every else "the whole run"
        tail = (f", which hold a single evaluation point (one every {every:,} episodes); it is widened to "
                f"{width:,.0f} episodes, {reach}.")
    return Window(width, length, head.format("first") + tail, head.format("last") + tail)


def dynamic_groups(study: Study) -> list[tuple[str, float]]:
    """The groups of dynamic VBRS with their beta_max, by beta_max."""
    return sorted(((g, b) for g, b in study.meta["beta_max"].items() if g in study.groups), key=lambda item: item[1])


def render_schedule(study: Study) -> list[str]:
    """How far dynamic VBRS's schedule moves beta_k off beta_max: the mean confidence c_k (train.csv)
    and the mean applied beta_k / beta_max over each run's evaluation points, averaged over runs."""
    window = early_window(study).width
    rows = []
    for group, beta_max in dynamic_groups(study):
        runs = [r for r in study.finished(group).values() if "confidence" in r.columns]
        if not runs:
            continue
        first = np.mean([r.columns["confidence"][r.episodes <= window].mean() for r in runs])
        whole = np.mean([r.columns["confidence"].mean() for r in runs])
        share = np.mean([r.columns["beta"].mean() for r in runs]) / beta_max if beta_max > 0 else math.nan
        rows.append(f"| `{group}` | {beta_max:g} | {len(runs)} | {_f(first)} | {_f(whole)} | {_f(share)} |")
    if not rows:
        return []
    return ["", "## The dynamic schedule: c_k and beta_k", "",
            "Per run, the mean over its evaluation points of the confidence c_k = exp(-Lbar_k / L_0) (from train.csv) "
            "and of the applied beta_k / beta_max; the mean over runs. Where c_k sits near 1, dynamic VBRS applies "
            "nearly beta_max throughout, as fixed-beta VBRS does.", "",
            f"| method | beta_max | runs | mean c_k, first {window:,.0f} episodes | mean c_k, whole run | "
            "mean beta_k / beta_max, whole run |", "| --- | --- | --- | --- | --- | --- |", *rows]


def make_figures(study: Study) -> tuple[list[Figure], list[str]]:
    """Draw every figure; returns those drawn and a line for each that had no data."""
    plot = Plotter(study)
    main = [(g, g) for g in study.groups if g in MAIN_METHODS]
    dynamic = dynamic_groups(study)
    sweep = [(g, b) for g, b in dynamic if ablation(g) is None]
    ablations = [(g, g) for g in study.groups if ablation(g) is not None]
    win = (-0.02, 1.02)
    figures, missing = [], []
    band = "mean over seeds, band: 95% t-interval"
    win_band = band + ", drawn within [0, 1]"

    def add(ok: bool, file: str, caption: str, what: str):
        (figures.append(Figure(file, caption)) if ok else missing.append(f"{what}: no finished runs to draw"))

    add(plot.draw("win_rate.png", main, "win_rate", "win rate", "Evaluation win rate", ylim=win, within=(0, 1)),
        "win_rate.png", f"Win rate of every method against training episodes ({win_band}).", "win-rate curves")
    zoom = early_window(study)
    if zoom.length:
        width, length = zoom.width, zoom.length
        span = "" if not zoom.first_note else f", episodes 0 to {width:,.0f} of {length:,}"
        add(plot.draw("win_rate_first.png", main, "win_rate", "win rate",
                      f"First {width:,.0f} episodes", xlim=(0, width), ylim=win, within=(0, 1)),
            "win_rate_first.png", f"Zoom on the first {width:,.0f} training episodes{span} ({win_band})."
                                  f"{zoom.first_note}", "zoom on the first episodes")
        span = "" if not zoom.last_note else f", episodes {length - width:,.0f} to {length:,} of {length:,}"
        add(plot.draw("win_rate_last.png", main, "win_rate", "win rate",
                      f"Last {width:,.0f} episodes", xlim=(length - width, length), ylim=win,
                      within=(0, 1)),
            "win_rate_last.png", f"Zoom on the last {width:,.0f} training episodes{span} ({win_band})."
                                 f"{zoom.last_note}", "zoom on the last episodes")
    add(plot.draw("beta.png", [(g, f"{g} (beta_max {b:g})") for g, b in dynamic], "beta", "beta_k",
                  "beta of dynamic VBRS"),
        "beta.png", f"The applied coefficient beta_k of dynamic VBRS at each evaluation ({band}).",
        "beta of dynamic VBRS")
    if ablations:
        add(plot.draw("ablations.png", [(VBRS_BASELINE, VBRS_BASELINE)] * (VBRS_BASELINE in study.groups)
                      + ablations, "win_rate", "win rate", "Ablations of dynamic VBRS", ylim=win, within=(0, 1)),
            "ablations.png", f"Win rate of each ablation group (`<method>-<key>=<value>`: one key of the "
                             f"method's table set) beside dynamic `vbrs` ({win_band}).", "ablations")
    add(plot.draw("beta_max_sweep.png", [(g, f"beta_max = {b:g}") for g, b in sweep], "win_rate", "win rate",
                  "beta_max sweep (dynamic VBRS)", ylim=win, within=(0, 1)),
        "beta_max_sweep.png", f"Win rate of dynamic VBRS for each beta_max of the sweep ({win_band}); "
                              f"beta_max = {dict(sweep).get('vbrs', 0.01):g} is the plain `vbrs` run.",
        "beta_max sweep")
    add(plot.draw("confidence.png", [(g, f"{g} (beta_max {b:g})") for g, b in dynamic], "confidence", "c_k",
                  "Confidence c_k = exp(-Lbar_k / L_0) of dynamic VBRS", ylim=(-0.02, 1.02), within=(0, 1)),
        "confidence.png", f"The confidence c_k = exp(-Lbar_k / L_0) that sets dynamic VBRS's target beta*_k = "
                          f"beta_max c_k, from each run's train.csv at its evaluation episodes ({band}, clipped "
                          f"to [0, 1]). Near 1, dynamic and fixed beta barely differ.", "confidence of dynamic VBRS (train.csv)")
    add(plot.draw("j_hat.png", main, "j_hat", "J_hat (discounted return under r)", "Evaluation J_hat"),
        "j_hat.png", f"J_hat, the mean discounted return under the preset reward r, of every method ({band}).",
        "J_hat curves")
    return figures, missing


# --- REPORT.md -------------------------------------------------------------------------

def render_wall_time(study: Study) -> list[str]:
    """The wall time of each method's finished runs: that of its slowest run, which is a
    cohort's, since the runs of a cohort step together."""
    rows = []
    for group in study.groups:
        walls = [r.wall_s for r in study.finished(group).values() if r.wall_s is not None]
        if walls:
            rows.append((group, len(walls), max(walls)))
    if not rows:
        return []
    out = ["", "## Wall time", "", "| method | finished runs | wall time of its slowest run |", "| --- | --- | --- |"]
    out += [f"| `{group}` | {n} | {hms(wall)} |" for group, n, wall in rows]
    out += ["", f"Sum over methods: {hms(sum(wall for _, _, wall in rows))}. A run's time is the last `wall_s` "
                "of its train.csv, summed over resumes; the runs of a cohort step together, so a cohort's time is "
                "its slowest run's, and the sum is the study's time had the cohorts run one after another. What "
                "else shared the machine is not recorded."]
    return out


def _f(x: float, spec: str = ".3f") -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def plural(n: int, noun: str) -> str:
    """``1 run``, ``2 runs``."""
    return f"{n:,} {noun}{'' if n == 1 else 's'}"


def _seeds(seeds: list[int]) -> str:
    return ", ".join(str(s) for s in seeds) if seeds else "none"


def coverage(study: Study) -> tuple[list[str], list[str]]:
    """Markdown table rows of what each group has, and lines naming what is missing or damaged."""
    rows, missing = [], []
    expected_seeds = [s for s in study.meta.get("seeds", []) if isinstance(s, int)] or study.seeds
    absent = [g for g in study.groups if g not in study.runs and g not in study.damaged]
    if absent:
        missing.append("Methods with no runs: " + ", ".join(f"`{g}`" for g in absent) + ".")
    for group in study.groups:
        runs, damaged = study.runs.get(group, {}), study.damaged.get(group, {})
        done = sorted(s for s, r in runs.items() if r.finished)
        unfinished = sorted(s for s, r in runs.items() if not r.finished)
        lost = [s for s in expected_seeds if s not in runs and s not in damaged]
        detail = "; ".join(f"seed {s} at episode {runs[s].last_episode} of {runs[s].target}"
                           if runs[s].episodes.size else f"seed {s}: no evaluation yet" for s in unfinished)
        rows.append(f"| `{group}` | {len(done)} | {_seeds(done)} | {detail or '-'} | "
                    f"{_seeds(sorted(damaged)) if damaged else '-'} | {_seeds(lost) if lost else '-'} |")
        if lost and (runs or damaged):
            missing.append(f"`{group}`: seeds {_seeds(lost)} missing.")
        if unfinished:
            missing.append(f"`{group}`: unfinished runs left out of the tables and figures ({detail}).")
    missing += [f"`{name}` left out, damaged (`--skip-damaged`): {note}" for name, note in damaged_runs(study)]
    return rows, missing


def refuse_damage(study: Study, consequence: str, remedy: str) -> None:
    """StudyError naming every damaged run of the study, where it has any."""
    damaged = damaged_runs(study)
    if damaged:
        raise StudyError(f"{study.root}: {plural(len(damaged), 'damaged run')}, {consequence}: "
                         + "; ".join(f"{name}: {note}" for name, note in damaged) + f" ({remedy})")


def damaged_runs(study: Study) -> list[tuple[str, str]]:
    """(``group/seedNN``, what is wrong) of every damaged run, in report order."""
    return [(f"{g}/seed{s:02d}", note) for g in study.groups for s, note in sorted(study.damaged.get(g, {}).items())]


def short_runs(study: Study, last: int) -> list[str]:
    """A line on the finished runs with fewer than ``last`` evaluation points, if any."""
    finished = [(g, s, r) for g in study.groups for s, r in study.finished(g).items()]
    short = [(g, s, r.episodes.size) for g, s, r in finished if r.episodes.size < last]
    if not short:
        return []
    head = f"Runs with fewer than {last} evaluation points: their final win rate is the mean of all of them"
    sizes = {size for _, _, size in short}
    if len(short) == len(finished) and len(sizes) == 1:
        return [f"{head}. Every run has {sizes.pop()} evaluation points."]
    return [f"{head}: " + ", ".join(f"`{g}/seed{s:02d}` ({size})" for g, s, size in short) + "."]


def render(study: Study, last: int, figures: list[Figure], figure_gaps: list[str]) -> tuple[str, dict]:
    rates = final_rates(study, last)
    t2 = table2(rates)
    t3 = table3(rates)
    meta = study.meta
    out = ["# VBRS study report", ""]
    grid = []
    for key, label in (("preset", "preset"), ("opponent", "opponent"), ("episodes", "episodes per run")):
        if key in meta:
            grid.append(f"{label} {meta[key]:,}" if isinstance(meta[key], int) else f"{label} `{meta[key]}`")
    out.append(f"Study `{study.root}`" + (f": {', '.join(grid)}" if grid else " (no study.toml: grid inferred "
                                                                              "from the run directories)") + ".")
    found = opponents(study)
    if found:
        out.append(f"Opponent of every run in the tables: {describe_opponent(next(iter(found)))}, from each "
                   f"run's `config.toml` (else `study.toml`).")
    out.append(f"Written by `duel2d-league report` from each run's `eval.csv`. Final win rate of a run: the mean "
               f"of its last {last} evaluation points (docs/model.md §4); seeds are paired by seed number.")
    out += ["", "## Coverage", "",
            "| method | finished seeds | seeds | unfinished (left out) | damaged (left out) | missing seeds |",
            "| --- | --- | --- | --- | --- | --- |"]
    rows, missing = coverage(study)
    out += rows
    extra = missing + short_runs(study, last)
    if extra:
        out += [""] + [f"- {line}" for line in extra]
    else:
        out += ["", "Every expected run is present and finished."]

    out += ["", "## Table 2: final win rate", "",
            "| method | seeds | mean | 95% t-interval | SD |", "| --- | --- | --- | --- | --- |"]
    for group in study.groups:
        s = t2[group]
        if s.n == 0:
            out.append(f"| `{group}` | 0 | n/a | n/a | n/a |")
            continue
        interval = f"[{_f(s.ci_low)}, {_f(s.ci_high)}]" if s.n > 1 else "n/a (1 seed)"
        out.append(f"| `{group}` | {s.n} | {_f(s.mean)} | {interval} | {_f(s.sd) if s.n > 1 else 'n/a'} |")
    out += ["", "Mean over seeds of the final win rates; interval: `scipy.stats.t.interval(0.95, n - 1, "
                "mean, SD / sqrt(n))`; SD with ddof = 1."]

    out += render_paired(f"Table 3: each method against `{BASELINE}`", t3, study.groups, BASELINE)
    variant_groups = vbrs_variants(study.groups)
    if VBRS_BASELINE in rates and variant_groups:
        variants = {g: rates[g] for g in [VBRS_BASELINE, *variant_groups]}
        out += render_paired(f"Table 3b: each VBRS variant against `{VBRS_BASELINE}`",
                             table3(variants, VBRS_BASELINE), list(variants), VBRS_BASELINE)
    out += render_aggregate(rates)
    out += render_table4(study)
    out += render_table5(study, last)
    out += render_schedule(study)
    out += render_wall_time(study)

    out += ["", "## Figures", ""]
    for i, fig in enumerate(figures, 1):
        out += [f"![Figure {i}]({fig.file})", "", f"*Figure {i}.* {fig.caption}", ""]
    out += [f"- Not drawn: {gap}." for gap in figure_gaps]
    data = {"final": rates, "table2": t2, "table3": t3}
    return "\n".join(out).rstrip() + "\n", data


def write_report(root: str | Path, last: int = stats.FINAL_POINTS, skip_damaged: bool = False) -> dict:
    """Write REPORT.md and the figures into the study directory; returns the tables' data.
    StudyError for a study with damaged runs, unless ``skip_damaged`` leaves them out (and the
    report names them)."""
    study = load_study(root)
    check_one_opponent(study)
    if not skip_damaged:
        refuse_damage(study, "nothing written", "--skip-damaged reports the study without them")
    figures, gaps = make_figures(study)
    text, data = render(study, last, figures, gaps)
    (study.root / REPORT_FILE).write_text(text)
    data.update(study=study, figures=[f.file for f in figures], text=text)
    return data


# --- command line ----------------------------------------------------------------------

def add_report_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``report`` on the main parser's subparsers."""
    parser = subparsers.add_parser("report", help="write REPORT.md (Tables 2, 3) and figures of a study",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("study", metavar="STUDY", help="the study directory (the --out of duel2d-league sweep)")
    parser.add_argument("--last", type=int, default=stats.FINAL_POINTS,
                        help=f"evaluation points averaged into a run's final win rate (default "
                             f"{stats.FINAL_POINTS}, docs/model.md §4)")
    parser.add_argument("--skip-damaged", action="store_true",
                        help="leave damaged runs out of the report, which names them (default: refuse the study)")
    parser.set_defaults(handler=run_report_command)
    return parser


def run_report_command(args: argparse.Namespace) -> int:
    if args.last < 1:
        print("duel2d-league report: error: --last must be at least 1", file=sys.stderr)
        return 2
    try:
        data = write_report(args.study, args.last, args.skip_damaged)
    except StudyError as err:
        print(f"duel2d-league report: error: {err}", file=sys.stderr)
        return 2
    study = data["study"]
    for name, note in damaged_runs(study):
        print(f"duel2d-league report: left out, damaged: {name}: {note}", file=sys.stderr)
    finished = sum(len(study.finished(g)) for g in study.groups)
    print(f"report: wrote {study.root / REPORT_FILE} and {plural(len(data['figures']), 'figure')} "
          f"({plural(finished, 'finished run')} of {plural(len(study.groups), 'method')})")
    return 0
