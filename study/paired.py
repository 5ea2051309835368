"""``duel2d-league paired STUDY... --method M --baseline B``: one seed-paired test of two groups whose
seeds are spread over several studies of one grid.

A study that grows past its registered seeds keeps its tables as registered and trains the extra
seeds into a study directory of their own (results/hard's primary test: seeds 0-9 of `vbrs` and
`ppo-rerun` in results/hard, seeds 10-29 in results/hard-primary). This pools the finished runs of
the two groups over the studies, pairs them by seed, and gives the two-sided Wilcoxon signed-rank
test of the differences (method - baseline) of final win rate (the mean of the last 10 evaluation
points, docs/model.md §4), Cohen's d_z and the 95% t interval of the mean difference; then the same
by machine (the CPU kind and bf16 path of both runs' provenance.toml), since a run retrains bit for
bit only where it trained; and each seed's pair. ``--plot FILE`` draws the pairs and their differences.

Refused, as by ``compare``: a damaged run, studies of two grids (opponent, episodes, precision,
hyperparameters, arena), a run of a group whose config.toml differs from the group's other runs'
(besides its seed), and a seed of a group found in two studies.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from study import stats
from study.compare import mismatches, paired_cells, run_config_differences
from study.report.tables import cpu, seed_list
from study.studydir import RunData, StudyError, check_comparable, load_study, refuse_damage
from study.text import plural

MIXED = ("(the two runs trained on different machines, or one across machines)", "-")


def machine_of(run: RunData) -> tuple[str, str]:
    """The CPU kind and bf16 path a run trained on, each joined over its segments where it resumed elsewhere."""
    kinds = dict.fromkeys((cpu(entry), entry.bf16_path) for entry in run.provenance)
    return "; ".join(kind[0] for kind in kinds) or "unknown", "; ".join(kind[1] for kind in kinds) or "-"


def pooled_runs(roots: list[str], groups: tuple[str, ...], last: int) -> dict[str, dict[int, tuple[str, RunData]]]:
    """Group -> seed -> (its study, its finished run), over every study; StudyError as the module says."""
    studies = [load_study(root) for root in roots]
    for study in studies:
        refuse_damage(study, "nothing tested", "repair or delete them")
        check_comparable(study)
    for root, study in zip(roots[1:], studies[1:]):
        found = mismatches(studies[0], study, None)
        if found:
            raise StudyError(f"{roots[0]} and {root} are not studies of the same grid: they differ in "
                             + "; ".join(found))
    pooled: dict[str, dict[int, tuple[str, RunData]]] = {group: {} for group in groups}
    for root, study in zip(roots, studies):
        for group in groups:
            for seed, run in study.finished(group).items():
                if seed in pooled[group]:
                    raise StudyError(f"`{group}` seed {seed} is in both {pooled[group][seed][0]} and {root}: "
                                     "a seed pairs once")
                if run.episodes.size < last:
                    raise StudyError(f"{run.path}: {run.episodes.size} evaluation points, fewer than the "
                                     f"{last} a final win rate averages")
                pooled[group][seed] = (root, run)
    for group, runs in pooled.items():
        if not runs:
            raise StudyError(f"`{group}`: no finished run in " + ", ".join(roots))
        _, reference = next(iter(runs.values()))
        for _, run in runs.values():
            differences = run_config_differences(reference, run)
            if differences:
                raise StudyError(f"{run.path} and {reference.path}, two runs of `{group}`, differ in "
                                 + "; ".join(f"{key} ({a!r}, {b!r})" for key, a, b in differences))
    return pooled


@dataclass(frozen=True)
class PairedRuns:
    """Two groups' finished runs pooled over ``roots`` and paired by seed."""

    roots: list[str]
    method: str
    baseline: str
    last: int
    pooled: dict[str, dict[int, tuple[str, RunData]]]
    seeds: list[int]                       # the seeds both groups have
    final: dict[str, dict[int, float]]     # group -> seed -> final win rate

    def values(self, group: str, seeds: list[int] | None = None) -> list[float]:
        return [self.final[group][s] for s in (self.seeds if seeds is None else seeds)]


def pair_runs(roots: list[str], method: str, baseline: str, last: int = stats.FINAL_POINTS) -> PairedRuns:
    """The runs of the test (module docstring); StudyError where it cannot be made."""
    if method == baseline:
        raise StudyError(f"--method and --baseline are both `{method}`")
    pooled = pooled_runs(roots, (method, baseline), last)
    seeds = sorted(set(pooled[method]) & set(pooled[baseline]))
    if len(seeds) < 2:
        raise StudyError(f"{plural(len(seeds), 'seed')} of `{method}` and `{baseline}` paired: a test needs 2")
    final = {group: {s: stats.final_value(run.columns["win_rate"], last) for s, (_, run) in runs.items()}
             for group, runs in pooled.items()}
    return PairedRuns(roots, method, baseline, last, pooled, seeds, final)


def paired(roots: list[str], method: str, baseline: str, last: int = stats.FINAL_POINTS) -> str:
    """The markdown of the test (module docstring) of ``method`` against ``baseline`` over ``roots``."""
    return markdown(pair_runs(roots, method, baseline, last))


def markdown(runs: PairedRuns) -> str:
    """PRIMARY.md's text: the test, the same by machine, each seed's pair."""
    roots, method, baseline, last, pooled, seeds, final = (runs.roots, runs.method, runs.baseline, runs.last,
                                                           runs.pooled, runs.seeds, runs.final)
    head = f"| pairs | mean `{baseline}` | mean `{method}` | mean difference | Wilcoxon p | d_z | 95% t interval |"
    rule = "| --- | --- | --- | --- | --- | --- | --- |"
    where = {root: seed_list([s for s in seeds if pooled[method][s][0] == root]) or "none" for root in roots}
    command = " ".join(["duel2d-league paired", *roots, "--method", method, "--baseline", baseline]
                       + ([] if last == stats.FINAL_POINTS else ["--last", str(last)]))
    lines = [f"# `{method}` against `{baseline}`, paired by seed", "", f"Written by `{command}`.",
             "Studies: " + "; ".join(f"`{root}` (seeds {listed})" for root, listed in where.items()) + ".",
             f"Final win rate: the mean of a run's last {last} evaluation points. Difference `{method}` - "
             f"`{baseline}`; two-sided Wilcoxon signed-rank test, one test.", "", head, rule,
             "| " + paired_cells(runs.values(baseline), runs.values(method)) + " |"]
    unpaired = {group: sorted(set(final[group]) - set(seeds)) for group in (method, baseline)}
    lines += [f"\nUnpaired, left out: `{group}` seeds {seed_list(left)}." for group, left in unpaired.items() if left]
    by_machine: dict[tuple[str, str], list[int]] = {}
    for seed in seeds:
        kinds = {machine_of(pooled[group][seed][1]) for group in (method, baseline)}
        by_machine.setdefault(kinds.pop() if len(kinds) == 1 else MIXED, []).append(seed)
    lines += ["", "## By machine", "", "| CPU of both runs | bf16 path | seeds | " + head[2:],
              "| --- | --- | --- " + rule]
    for (cpu_kind, path), group_seeds in by_machine.items():
        cells = paired_cells(runs.values(baseline, group_seeds), runs.values(method, group_seeds))
        lines.append(f"| {cpu_kind} | {path} | {seed_list(group_seeds)} | {cells} |")
    lines += ["", "## Per seed", "", f"| seed | study | `{baseline}` | `{method}` | difference |",
              "| --- | --- | --- | --- | --- |"]
    lines += [f"| {s} | `{pooled[method][s][0]}` | {final[baseline][s]:.3f} | {final[method][s]:.3f} | "
              f"{final[method][s] - final[baseline][s]:+.3f} |" for s in seeds]
    return "\n".join(lines) + "\n"


def draw_paired(runs: PairedRuns, path: str | Path) -> None:
    """A PNG of the test: each seed's two final win rates joined by a line (left), and the differences with
    their mean and 95% t interval (right)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    base, tested = np.array(runs.values(runs.baseline)), np.array(runs.values(runs.method))
    differences = tested - base
    test = stats.paired_test(tested, base)
    low, high = stats.t_interval(differences)
    figure = Figure(figsize=(9.0, 4.5), layout="constrained")
    FigureCanvasAgg(figure)
    pairs, spread = figure.subplots(1, 2, width_ratios=(1.2, 1.0))
    colours = np.where(differences > 0, "tab:green", np.where(differences < 0, "tab:red", "0.5"))
    for b, t, colour in zip(base, tested, colours):
        pairs.plot([0, 1], [b, t], color=colour, alpha=0.6, marker="o", markersize=3)
    pairs.plot([0, 1], [base.mean(), tested.mean()], color="black", marker="D", linewidth=2.5, label="mean")
    pairs.set_xticks([0, 1], [runs.baseline, runs.method])
    pairs.set_xlim(-0.3, 1.3)
    pairs.set_ylabel(f"final win rate (mean of the last {runs.last} evaluations)")
    pairs.set_title("each seed's two runs")
    pairs.legend(loc="lower left")
    jitter = np.linspace(-0.15, 0.15, differences.size)[np.argsort(np.argsort(differences))]
    spread.axhline(0.0, color="0.5", linewidth=1)
    spread.scatter(jitter, differences, c=list(colours), s=18, alpha=0.8)
    spread.errorbar([0.4], [differences.mean()], yerr=[[differences.mean() - low], [high - differences.mean()]],
                    fmt="D", color="black", capsize=6, label="mean, 95% t interval")
    spread.set_xticks([])
    spread.set_xlim(-0.3, 0.6)
    spread.set_ylabel(f"{runs.method} - {runs.baseline}, same seed")
    spread.set_title(f"{differences.mean():+.3f} [{low:+.3f}, {high:+.3f}], Wilcoxon p {test.p_value:.2g}")
    spread.legend(loc="lower center")
    figure.suptitle(f"{runs.method} against {runs.baseline}: {plural(len(runs.seeds), 'seed pair')}")
    figure.savefig(path, dpi=110)
