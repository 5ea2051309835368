"""``CROSSPLAY.md`` and ``crossplay.png`` of a cross-play (study.crossplay): its games as tables and a heatmap.

- ``CROSSPLAY.md``: the field, what each run played and was spared, and per method the mean
  over its seeds of each run's field win rate (its wins over all its field games) with a 95%
  t-interval, each method against ``ppo`` (seed-paired two-sided Wilcoxon, Holm over the table's
  tests), then the same for the field loss rate;
- ``crossplay.png``: method (rows) x field member (columns), the mean win rate over the method's
  runs that played it; cells that some or all of its runs were spared are marked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.run.rundir import ACTOR_FILE
from agents.run.storage import atomic_write
from study import stats
from study.crossplay import CrossplayResult, Member
from study.report.tables import BASELINE, render_paired, table3
from study.text import plural

MD_FILE, PNG_FILE = "CROSSPLAY.md", "crossplay.png"


def cell_means(result: CrossplayResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per method and field member: the mean win rate over the runs that played it, how many did, of how many."""
    rows, runs, groups, field = result.rows, result.runs, result.groups, result.field
    played = np.zeros((len(groups), len(field)))
    total = np.zeros_like(played)
    size = np.array([[sum(r.group == g for r in runs)] * len(field) for g in groups], dtype=float)
    gi, mi = {g: i for i, g in enumerate(groups)}, {m.name: j for j, m in enumerate(field)}
    for row in rows:
        played[gi[row.group], mi[row.opponent]] += 1
        total[gi[row.group], mi[row.opponent]] += row.wins / row.games
    with np.errstate(invalid="ignore"):
        return total / played, played, size


def draw_heatmap(path: Path, groups: list[str], field: list[Member], means: np.ndarray, played: np.ndarray,
                 size: np.ndarray) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width, height = max(6.0, 0.7 * len(field) + 3.0), max(3.0, 0.5 * len(groups) + 2.0)
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    ax.set_facecolor("0.85")   # what NaN leaves undrawn: cells no run of the method played
    image = ax.imshow(np.ma.masked_invalid(means), vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    for (i, j), value in np.ndenumerate(means):
        if played[i, j] == 0:
            ax.text(j, i, "excl.", ha="center", va="center", fontsize=7, color="0.3")
            continue
        label = f"{value:.2f}" + ("" if played[i, j] == size[i, j] else f"\n{played[i, j]:.0f}/{size[i, j]:.0f}")
        ax.text(j, i, label, ha="center", va="center", fontsize=7, color="black" if value > 0.6 else "white")
    ax.set_xticks(range(len(field)), [m.name for m in field], rotation=90)
    ax.set_yticks(range(len(groups)), groups)
    ax.set_xlabel("field opponent (seat b)")
    ax.set_ylabel("method (seat a)")
    ax.set_title("Cross-play: mean win rate over each method's runs")
    figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
    figure.savefig(path, dpi=120)


def render_rates(title: str, rates: dict[str, dict[int, float]], groups: list[str]) -> list[str]:
    out = ["", f"## {title}", "", "| method | runs | mean | 95% t-interval |", "| --- | --- | --- | --- |"]
    for group in groups:
        s = stats.summarize([v for _, v in sorted(rates[group].items())])
        interval = f"[{s.ci_low:.3f}, {s.ci_high:.3f}]" if s.n > 1 else "n/a (1 run)"
        out.append(f"| `{group}` | {s.n} | {s.mean:.3f} | {interval} |")
    out += ["", "Mean over the method's seeds of each run's rate over all its field games; interval: "
                "`scipy.stats.t.interval(0.95, n - 1, mean, SD / sqrt(n))`."]
    return out + render_paired(f"{title}: each method against `{BASELINE}`", table3(rates), groups, BASELINE)


def command_line(result: CrossplayResult) -> str:
    """The command that plays these games again (or, with its crossplay.csv in place, rewrites the files)."""
    field = f" --field {' '.join(result.field_paths)}" if result.field_paths else ""
    return (f"duel2d-league crossplay {result.study.root}{field} --episodes {result.episodes} --seed {result.seed}"
            + ("" if result.scripted else " --no-scripted"))


def render(result: CrossplayResult) -> str:
    """The text of CROSSPLAY.md."""
    study, field, runs, rows, groups, rates = (result.study, result.field, result.runs, result.rows, result.groups,
                                               result.rates)
    episodes, seed, notes, skipped, command = (result.episodes, result.seed, result.notes, result.skipped,
                                               command_line(result))
    out = ["# Cross-play against a field of unseen opponents", "",
           f"Study `{study.root}`: {plural(len(runs), 'run')} of {plural(len(groups), 'method')}, each run's final "
           f"`{ACTOR_FILE}` in seat a against every field member it did not train against, {episodes:,} games per "
           f"pairing (arenas seeded from {seed} and the member's index, the same for every run; sampling seeds "
           "per member and seed number, shared by the methods: see study/crossplay.py). Written by "
           f"`{command}`, run from the directory the sweep ran in (where the runs' opponent files are "
           "found).", "", f"## The field: {plural(len(field), 'opponent')}", "",
           "| # | opponent | source | weights sha256 |", "| --- | --- | --- | --- |"]
    for j, m in enumerate(field):
        out.append(f"| {j} | `{m.name}` | {'scripted' if m.path is None else f'`{m.path}`'} | "
                   f"{m.digest[:16] or '-'} |")
    if notes:
        out += [""] + [f"- {line}" for line in notes]
    out += ["", "## What each run played", "", "| run | opponents | games | left out: its training opponent |",
            "| --- | --- | --- | --- |"]
    for run in runs:
        mine = [r for r in rows if (r.group, r.seed) == (run.group, run.seed)]
        spared = [f"`{m.name}`" for m in field if run.spared(m)]
        out.append(f"| `{run.name}` | {len(mine)} | {sum(r.games for r in mine):,} | {', '.join(spared) or '-'} |")
    fields = {frozenset(m.name for m in field if not run.spared(m)) for run in runs}
    if len(fields) > 1:
        out += ["", "The runs trained against different members of the field, so their fields differ: a method's "
                    "rate and the paired tests compare rates over the opponents each run did not train against."]
    if skipped:
        out += ["", "Skipped:", ""] + [f"- `{name}`: {why}" for name, why in skipped]
    out += render_rates("Field win rate", rates["win_rate"], groups)
    out += render_rates("Field loss rate", rates["loss_rate"], groups)
    out += ["", "## Figure", "", f"![Cross-play]({PNG_FILE})", "",
            "*Cross-play.* The mean win rate of each method's runs against each field member; `excl.`: every run "
            "of the method trained against it; `k/n` under a value: k of the method's n runs played it (the "
            "others trained against it)."]
    return "\n".join(out) + "\n"


def write_crossplay(result: CrossplayResult) -> str:
    """Write CROSSPLAY.md and crossplay.png beside the result's crossplay.csv; returns CROSSPLAY.md's text."""
    draw_heatmap(result.out / PNG_FILE, result.groups, result.field, *cell_means(result))
    text = render(result)
    atomic_write(result.out / MD_FILE, text.encode())
    return text
