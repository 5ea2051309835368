"""``duel2d-league compare A B``: two studies of the same grid, run against each other seed by seed.

For every method that both studies finished, and each seed that both have: the final win
rate (mean of the last 10 evaluation points, docs/model.md §4), the mean win rate over the
whole run (the area under the win-rate curve), the final draw rate and the final J_hat
(the preset reward's discounted return, comparable only between studies of one reward),
with the mean difference B - A, a two-sided Wilcoxon signed-rank test, Cohen's d_z and the
95% t interval of the mean difference (study/stats.py); then each measure pooled over every
(method, seed) pair, whose tests form one family, Holm-adjusted (a few seeds per method test
nothing alone; the pooled rows ask whether the two studies are one process).
``--episodes N`` compares the evaluations up to episode N only, so that a long study can
be set against a shorter one over the shorter one's span (a run's first N episodes do not
depend on how long it goes on). It answers questions such as "does bf16 change the
results?" (README, "Precision"), and prints a markdown table.

Only studies of the same grid are compared: a difference of opponent (name and sha256),
episode count (beyond ``--episodes``), precision or config (``study.toml``'s hyperparameters
and arena, the paired runs' ``config.toml``) is refused, unless ``--allow-mismatch``, whose
output then lists each difference above the table.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from typing import Any

import numpy as np

from duel2d.physics import DuelConfig
from study import stats
from study.report.window import run_length
from study.studydir import (
    RunData,
    Study,
    StudyError,
    check_comparable,
    describe_opponent,
    load_study,
    opponent_key,
    opponents,
    refuse_damage,
)
from tomlconfig import toml_value

# (what the table calls it, the eval.csv column, the value of a run's column)
MEASURES: tuple[tuple[str, str, Callable[..., Any]], ...] = (
    ("final win rate", "win_rate", stats.final_value), ("mean win rate over the run", "win_rate", np.mean),
    ("final draw rate", "draw_rate", stats.final_value), ("final J_hat", "j_hat", stats.final_value))


# the keys of a run's config.toml that mismatches() weighs on their own, or that differ by design
OWN_KEYS = {"precision", "run.seed", "run.episodes", "run.opponent", "run.opponent_sha256"}


def _differences(a: Any, b: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(``table.key``, value in a, value in b) of every key whose values differ."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [] if a == b else [(prefix.rstrip("."), a, b)]
    return [d for key in sorted(set(a) | set(b)) for d in _differences(a.get(key), b.get(key), f"{prefix}{key}.")]


def _arena(changes: dict[str, Any] | None) -> dict[str, Any]:
    """The whole arena, as TOML reads it back, from the keys that differ from configs/duel2d.toml's
    (study.toml's [env]) or from the whole table (a run's [env], which it has only where the arena
    is not the default one)."""
    default = tomllib.loads("\n".join(f"{k} = {toml_value(v)}" for k, v in DuelConfig().to_dict().items()))
    return {**default, **(changes or {})}


def run_config_differences(a: RunData, b: RunData) -> list[tuple[str, Any, Any]]:
    """(``table.key``, value in a, value in b) of every key of two runs' config.toml that differs,
    besides the ones that differ by design (OWN_KEYS); the arena compared whole."""
    config_a, config_b = ({**run.config, "env": _arena(run.config.get("env"))} for run in (a, b))
    return [(key, va, vb) for key, va, vb in _differences(config_a, config_b) if key not in OWN_KEYS]


def _precision(study: Study) -> list[str]:
    found = {r.config["precision"] for g in study.groups for r in study.finished(g).values()
             if isinstance(r.config.get("precision"), str)}
    stored = study.meta.get("hyperparameters", {}).get("precision")
    return sorted(found or ({stored} if isinstance(stored, str) else set()))


def mismatches(first: Study, second: Study, episodes: int | None) -> list[str]:
    """What sets the two studies apart besides their results, each as one phrase (none: the same grid)."""
    found = []
    identities = [list(opponents(study)) for study in (first, second)]
    keys = [[opponent_key(identity) for identity in found] for found in identities]   # weights, not path spellings
    if keys[0] != keys[1]:
        found.append("opponent (A " + ", ".join(map(describe_opponent, identities[0])) + "; B "
                     + ", ".join(map(describe_opponent, identities[1])) + ")")
    lengths = [run_length(study) or study.meta.get("episodes") for study in (first, second)]
    if episodes is None and lengths[0] != lengths[1]:
        found.append(f"episodes per run (A {lengths[0]}, B {lengths[1]}; --episodes N compares both up to N)")
    elif episodes is not None and any(n is not None and n < episodes for n in lengths):
        found.append(f"episodes per run (A {lengths[0]}, B {lengths[1]}): --episodes {episodes} goes past the end")
    precisions = [_precision(study) for study in (first, second)]
    if precisions[0] != precisions[1]:
        named = [", ".join(p) or "unknown" for p in precisions]
        found.append(f"precision (A {named[0]}, B {named[1]})")
    config: dict[str, tuple[Any, Any]] = {}
    for key, va, vb in _differences(first.meta.get("hyperparameters", {}), second.meta.get("hyperparameters", {}),
                                    "hyperparameters."):
        if key != "hyperparameters.precision":
            config.setdefault(f"study.toml {key}", (va, vb))
    for key, va, vb in _differences(_arena(first.meta.get("env")), _arena(second.meta.get("env")), "env."):
        config.setdefault(f"study.toml {key}", (va, vb))
    for group in [g for g in first.groups if g in second.groups]:
        runs_a, runs_b = first.finished(group), second.finished(group)
        for seed in sorted(set(runs_a) & set(runs_b)):
            for key, va, vb in run_config_differences(runs_a[seed], runs_b[seed]):
                config.setdefault(f"config.toml {key}", (va, vb))
    found += [f"{key} (A {va!r}, B {vb!r})" for key, (va, vb) in config.items()]
    return found


def compare(a: str, b: str, episodes: int | None = None, allow_mismatch: bool = False) -> str:
    """The markdown table of :mod:`study.compare` for studies ``a`` and ``b``, up to ``episodes``;
    StudyError for studies of two grids unless ``allow_mismatch``, or for ``episodes`` below 1."""
    if episodes is not None and episodes < 1:
        raise StudyError(f"episodes: must be at least 1, got {episodes}")
    first, second = load_study(a), load_study(b)
    for study in (first, second):
        refuse_damage(study, "nothing compared", "repair or delete them")
        check_comparable(study)
    found = mismatches(first, second, episodes)
    if found and not allow_mismatch:
        raise StudyError(f"{a} and {b} are not studies of the same grid: they differ in " + "; ".join(found)
                         + " (--allow-mismatch compares them anyway)")
    span = "" if episodes is None else f"; evaluations up to episode {episodes:,}"
    lines = [f"Mismatches allowed by --allow-mismatch: {'; '.join(found)}.", ""] if found else []
    lines += [f"Paired by seed: A = `{a}`, B = `{b}`; difference B - A; Wilcoxon two-sided{span}.", "",
              "| method | measure | pairs | mean A | mean B | mean difference | p | d_z | 95% CI |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    pooled: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name, _, _ in MEASURES}
    for group in [g for g in first.groups if g in second.groups]:
        runs_a, runs_b = first.finished(group), second.finished(group)
        seeds = sorted(set(runs_a) & set(runs_b))
        if not seeds:
            continue
        for name, column, measure in MEASURES:
            va = [float(measure(_upto(runs_a[s].columns, column, episodes))) for s in seeds]
            vb = [float(measure(_upto(runs_b[s].columns, column, episodes))) for s in seeds]
            pooled[name][0].extend(va)
            pooled[name][1].extend(vb)
            lines.append(f"| `{group}` | {name} | " + paired_cells(va, vb) + " |")
    pairs = len(pooled[MEASURES[0][0]][0])
    if pairs:
        tests = {name: stats.paired_test(vb, va) for name, (va, vb) in pooled.items()}
        adjusted = dict(zip(tests, stats.holm([t.p_value for t in tests.values()])))
        lines += ["", f"Pooled over all {pairs} (method, seed) pairs; Holm's adjustment over these "
                      f"{len(tests)} tests.", "",
                  "| measure | pairs | mean A | mean B | mean difference | p | d_z | 95% CI | Holm p |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for name, (va, vb) in pooled.items():
            holm = "n/a" if np.isnan(adjusted[name]) else f"{adjusted[name]:.4g}"
            lines.append(f"| {name} | " + paired_cells(va, vb) + f" | {holm} |")
    return "\n".join(lines)


def paired_cells(va: list[float], vb: list[float]) -> str:
    """pairs | mean A | mean B | mean difference | p | d_z | 95% CI, of paired values (B - A)."""
    test = stats.paired_test(vb, va)
    p = f"{test.p_value:.4g}" if test.reason is None else f"n/a ({test.reason})"
    low, high = stats.t_interval(np.subtract(vb, va))
    interval = "n/a" if np.isnan(low) else f"[{low:+.3f}, {high:+.3f}]"
    return (f"{len(va)} | {np.mean(va):.3f} | {np.mean(vb):.3f} | {test.mean_diff:+.3f} | {p} | "
            f"{stats.format_dz(test)} | {interval}")


def _upto(columns: dict[str, np.ndarray], column: str, episodes: int | None) -> np.ndarray:
    values = columns[column]
    return values if episodes is None else values[columns["episode"] <= episodes]
