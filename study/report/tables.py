"""The report's tables of final values: Tables 2, 3, 3b and 5, the dynamic schedule and the wall time.

Table 2 summarizes each method's final win rates over seeds; Table 3 tests each method
against ``ppo`` on seed-paired final win rates (paired by seed number), Table 3b each VBRS
variant against dynamic ``vbrs``; Table 5 does the same for the final draw rate and J_hat.
:func:`measure_rows` renders any table of per-run measures against ``ppo``, Table 4's too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.methods import METHODS
from agents.run.progress import hms
from agents.run.record import UNKNOWN, Segment
from study import stats
from study.grid import parse_group
from study.report.window import early_window
from study.studydir import Study, dynamic_groups
from study.text import cell, plural

BASELINE = "ppo"
VBRS_BASELINE = "vbrs"   # what fixed beta and the beta_max sweep vary

# A method's seed-paired test against a baseline: the paired seeds, the test or None, why it was skipped.
PairedRow = tuple[list[int], stats.PairedTest | None, str | None]


def final_rates(study: Study, last: int, column: str = "win_rate") -> dict[str, dict[int, float]]:
    """Group -> seed -> final value of an eval.csv column (the win rate by default), over finished runs."""
    return {g: {s: stats.final_value(r.columns[column], last) for s, r in study.finished(g).items()}
            for g in study.groups}


def table2(rates: dict[str, dict[int, float]]) -> dict[str, stats.Summary]:
    return {g: stats.summarize([v for _, v in sorted(by_seed.items())]) for g, by_seed in rates.items()}


def table3(rates: dict[str, dict[int, float]], baseline: str = BASELINE) -> dict[str, PairedRow]:
    """Group -> (paired seeds, the test or None, why it was skipped)."""
    base = rates.get(baseline, {})
    rows: dict[str, PairedRow] = {}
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


def render_table2(groups: list[str], summaries: dict[str, stats.Summary]) -> list[str]:
    out = ["", "## Table 2: final win rate", "",
           "| method | seeds | mean | 95% t-interval | SD |", "| --- | --- | --- | --- | --- |"]
    for group in groups:
        s = summaries[group]
        if s.n == 0:
            out.append(f"| `{group}` | 0 | n/a | n/a | n/a |")
            continue
        interval = f"[{cell(s.ci_low)}, {cell(s.ci_high)}]" if s.n > 1 else "n/a (1 seed)"
        out.append(f"| `{group}` | {s.n} | {cell(s.mean)} | {interval} | {cell(s.sd) if s.n > 1 else 'n/a'} |")
    return out + ["", "Mean over seeds of the final win rates; interval: `scipy.stats.t.interval(0.95, n - 1, "
                      "mean, SD / sqrt(n))`; SD with ddof = 1."]


def render_paired(title: str, tests: dict[str, PairedRow], groups: list[str], baseline: str) -> list[str]:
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
            diff = cell(test.mean_diff, "+.3f") if test is not None else "n/a"
            out.append(f"| `{group}` | {len(paired)} | {diff} | n/a | n/a | n/a | "
                       f"{stats.format_dz(test)} | skipped |")
            notes.append(f"`{group}`: {reason}")
            continue
        out.append(f"| `{group}` | {test.n} | {cell(test.mean_diff, '+.3f')} | {test.statistic:g} | "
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
            cells = [f"`{group}`", label, str(len(by_seed)), cell(mean, ",.0f" if episodes else ".3f")]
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
            cells += [cell(test.mean_diff, spec) if test is not None else "n/a", "n/a", "n/a",
                      stats.format_dz(test), "skipped"]
        else:
            cells += [cell(test.mean_diff, spec), f"{test.p_value:.4g}", f"{holm[group, key]:.4g}",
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
        rows.append(f"| `{group}` | {beta_max:g} | {len(runs)} | {cell(first)} | {cell(whole)} | {cell(share)} |")
    if not rows:
        return []
    return ["", "## The dynamic schedule: c_k and beta_k", "",
            "Per run, the mean over its evaluation points of the confidence c_k = exp(-Lbar_k / L_0) (from train.csv) "
            "and of the applied beta_k / beta_max; the mean over runs. Where c_k sits near 1, dynamic VBRS applies "
            "nearly beta_max throughout, as fixed-beta VBRS does.", "",
            f"| method | beta_max | runs | mean c_k, first {window:,.0f} episodes | mean c_k, whole run | "
            "mean beta_k / beta_max, whole run |", "| --- | --- | --- | --- | --- | --- |", *rows]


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


def cpu(entry: Segment) -> str:
    """A provenance segment's CPU in words: its name (family, model; flags)."""
    if entry.cpu == UNKNOWN:
        return entry.cpu
    return (f"{entry.cpu} (family {entry.cpu_family or '?'}, model {entry.cpu_model or '?'}; "
            f"{' '.join(entry.cpu_flags or ()) or 'none of amx_tile, avx512_bf16, avx2'})")


def machine(entry: Segment) -> str:
    """A provenance segment's machine in words: CPU (family, model; flags), bf16 path, torch, numpy."""
    return f"{cpu(entry)} | {entry.bf16_path} | {entry.torch} | {entry.numpy}"


def render_machines(study: Study) -> list[str]:
    """Where each group's finished runs trained (their provenance.toml, agents/run/provenance.py): one row
    per group and machine, commit and cohort sizes; a run resumed elsewhere shows in two rows."""
    rows = []
    for group in study.groups:
        seen: dict[str, tuple[set[int], set[str], set[str]]] = {}
        for seed, run in study.finished(group).items():
            for entry in run.provenance or (Segment(0, 0),):   # a run without provenance.toml: all unknown
                seeds, commits, sizes = seen.setdefault(machine(entry), (set(), set(), set()))
                seeds.add(seed)
                commit = entry.commit[:12]
                if commit == UNKNOWN and entry.published_in is not None:   # a run backfilled from git
                    commit = f"unknown (published in {entry.published_in[:12]})"
                commits.add(commit)
                sizes.add(str(entry.cohort_size))
        rows += [f"| `{group}` | {seed_list(sorted(seeds))} | {where} | {', '.join(sorted(commits))} | "
                 f"{', '.join(sorted(sizes, key=lambda size: (len(size), size)))} |"
                 for where, (seeds, commits, sizes) in seen.items()]
    if not rows:
        return []
    return ["", "## Machines", "",
            "| method | seeds | CPU | bf16 path | torch | numpy | commit | cohort sizes |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |", *rows,
            "", "From each run's `provenance.toml` (a segment per start or resume); \"unknown\" where it was not "
                "recorded. A run retrains bit for bit only on the CPU kind, torch and bf16 path that made it."]


def seed_list(seeds: list[int]) -> str:
    """0-9, 12, 14-15: runs of consecutive seeds as ranges."""
    parts: list[str] = []
    for seed in seeds:
        if parts and parts[-1].split("-")[-1] == str(seed - 1):
            parts[-1] = parts[-1].split("-")[0] + f"-{seed}"
        else:
            parts.append(str(seed))
    return ", ".join(parts)
