"""REPORT.md: the study's coverage, every table and the figures, written into the study directory."""

from __future__ import annotations

from pathlib import Path

from study import stats
from study.report.aggregate import render_aggregate
from study.report.figures import Figure, make_figures
from study.report.speed import render_table4
from study.report.tables import (
    BASELINE,
    VBRS_BASELINE,
    final_rates,
    render_machines,
    render_paired,
    render_schedule,
    render_table2,
    render_table5,
    render_wall_time,
    table2,
    table3,
    vbrs_variants,
)
from study.studydir import (
    GIF_DIR,
    Study,
    check_comparable,
    damaged_runs,
    describe_opponent,
    game_of,
    games,
    load_study,
    opponents,
    refuse_damage,
)

REPORT_FILE = "REPORT.md"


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
    played = [game for game in games(study) if game != game_of({})]
    if played:  # a duel study's reports say nothing of the game, as they always have
        out.append(f"Game: {played[0]}, from each run's `config.toml`; win, loss and draw are team a's.")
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

    out += render_table2(study.groups, t2)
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
    out += render_machines(study)

    out += ["", "## Figures", ""]
    for i, fig in enumerate(figures, 1):
        out += [f"![Figure {i}]({fig.file})", "", f"*Figure {i}.* {fig.caption}", ""]
    out += [f"- Not drawn: {gap}." for gap in figure_gaps]
    out += render_gifs(study)
    data = {"final": rates, "table2": t2, "table3": t3}
    return "\n".join(out).rstrip() + "\n", data


def render_gifs(study: Study) -> list[str]:
    """Links to the GIFs of ``duel2d-league gifs`` (study.watch), where they have been written."""
    gifs = [(g, f"{GIF_DIR}/{g}.gif") for g in study.groups if (study.root / GIF_DIR / f"{g}.gif").is_file()]
    if not gifs:
        return []
    return ["", "## Watch them", "",
            "Each method's final policy in seat a (seed 0's `actor.pt`) against the study's opponent, a few "
            "episodes from fixed env seeds (`duel2d-league gifs`):", "",
            *[f"- `{g}`: [{path}]({path})" for g, path in gifs]]


def write_report(root: str | Path, last: int = stats.FINAL_POINTS, skip_damaged: bool = False) -> dict:
    """Write REPORT.md and the figures into the study directory; returns the tables' data.
    StudyError for a study with damaged runs, unless ``skip_damaged`` leaves them out (and the
    report names them)."""
    study = load_study(root)
    check_comparable(study)
    if not skip_damaged:
        refuse_damage(study, "nothing written", "--skip-damaged reports the study without them")
    figures, gaps = make_figures(study)
    text, data = render(study, last, figures, gaps)
    (study.root / REPORT_FILE).write_text(text)
    data.update(study=study, figures=[f.file for f in figures], text=text)
    return data
