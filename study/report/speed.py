"""Table 4, learning speed: areas under the win-rate curve and episodes to a win rate of 0.5, 0.8 and 0.95."""

from __future__ import annotations

import numpy as np

from study.report.tables import BASELINE, holm_note, measure_rows
from study.report.window import early_window
from study.studydir import RunData, Study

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
    """``, i.e. 250 episodes`` for ``intervals`` evaluation intervals of the study's runs, where they
    have one spacing."""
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
           f"the column `not reached` counts those runs). Each method against `{BASELINE}` as in Table 3: "
           "seed-paired Wilcoxon, d_z, stars.",
           "", "| method | measure | seeds | mean | not reached | difference to ppo | p | p (Holm) | d_z | sig. |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows, tests = measure_rows(study.groups, table, labels, not_reached=True)
    return out + rows + ["", holm_note(tests) + " Stars on the raw p."]
