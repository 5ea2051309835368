"""The statistics of the study report (docs/model.md §4): final win rates, t-intervals, paired tests.

Everything but Cohen's d_z comes from numpy and scipy.stats:

- the final win rate of a run is the mean of its last ``last`` (10) evaluation points;
- a method's summary over seeds: mean, SD (``ddof=1``) and the 95% t-interval
  ``scipy.stats.t.interval(0.95, n - 1, loc=mean, scale=SD / sqrt(n))``;
- a method against the baseline: the two-sided Wilcoxon signed-rank test
  (``scipy.stats.wilcoxon``, its defaults: zero differences dropped, ``zero_method="wilcox"``,
  the exact distribution for small samples) on the seed-paired final win rates, and
  Cohen's d_z = mean(d) / SD(d) (``ddof=1``) on the paired differences d = method - baseline,
  the one formula written here by hand, as is Holm's step-down adjustment of a table's
  p-values (scipy.stats has none). d_z is undefined (nan, printed "undefined") when
  SD(d) <= 1e-12 * max(1, |mean(d)|): differences equal but for float rounding would
  otherwise give a d_z of 1e14 or more. The measures compared (rates, J_hat, episode counts)
  are of order 1 or larger and resolved no finer than 1/500 (a 10-point mean of 50-game
  rates), so that bound sits far below any real spread and far above float64's rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

CONFIDENCE = 0.95
FINAL_POINTS = 10
SD_ROUNDING = 1e-12   # an SD at most this (times max(1, |mean|)) is zero but for rounding


def final_value(points: ArrayLike, last: int = FINAL_POINTS) -> float:
    """A run's final value of an evaluation column (its win rate, draw rate, J_hat): the mean of
    its last ``last`` evaluation points (all of them if the run has fewer)."""
    values = np.asarray(points, dtype=float)
    if values.size == 0:
        raise ValueError("a run without evaluation points has no final value")
    return float(values[-last:].mean())


def t_interval(values: ArrayLike, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The t-interval of the mean of ``values``; (nan, nan) below two values.

    Identical values give the degenerate interval (mean, mean), where scipy, asked for a
    zero scale, would answer nan.
    """
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return math.nan, math.nan
    mean, sd = float(x.mean()), float(x.std(ddof=1))
    if np.all(x == x[0]):  # sd is 0 but for rounding in the mean
        return mean, mean
    low, high = stats.t.interval(confidence, x.size - 1, loc=mean, scale=sd / math.sqrt(x.size))
    return float(low), float(high)


@dataclass(frozen=True)
class Summary:
    """One method's final win rates over its seeds."""

    n: int
    mean: float
    sd: float        # nan below two seeds
    ci_low: float    # nan below two seeds
    ci_high: float


def summarize(values: ArrayLike, confidence: float = CONFIDENCE) -> Summary:
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return Summary(0, math.nan, math.nan, math.nan, math.nan)
    sd = (0.0 if np.all(x == x[0]) else float(x.std(ddof=1))) if x.size > 1 else math.nan
    low, high = t_interval(x, confidence)
    return Summary(int(x.size), float(x.mean()), sd, low, high)


def cohens_dz(differences: ArrayLike) -> float:
    """Cohen's d_z = mean(d) / SD(d), ddof=1; nan (undefined) below two differences or when SD(d)
    is zero or within rounding of zero (see :data:`SD_ROUNDING`)."""
    d = np.asarray(differences, dtype=float)
    if d.size < 2:
        return math.nan
    mean, sd = float(d.mean()), float(d.std(ddof=1))
    if sd <= SD_ROUNDING * max(1.0, abs(mean)):
        return math.nan
    return mean / sd


def stars(p: float) -> str:
    """``**`` for p < 0.01, ``*`` for p < 0.05, else nothing."""
    if not math.isfinite(p):
        return ""
    return "**" if p < 0.01 else "*" if p < 0.05 else ""


@dataclass(frozen=True)
class PairedTest:
    """A method against the baseline on seed-paired final win rates."""

    n: int                 # pairs
    mean_diff: float       # mean of method - baseline
    statistic: float       # Wilcoxon's W (the smaller signed-rank sum); nan when not tested
    p_value: float         # two-sided; nan when not tested
    d_z: float
    nonzero: int           # pairs with a non-zero difference (those the test ranks)
    reason: str | None     # why no test was possible, else None

    @property
    def stars(self) -> str:
        return stars(self.p_value)


def paired_test(method: ArrayLike, baseline: ArrayLike) -> PairedTest:
    """Two-sided Wilcoxon signed-rank test and d_z on the differences ``method - baseline``."""
    x, y = np.asarray(method, dtype=float), np.asarray(baseline, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired samples differ in length: {x.size} and {y.size}")
    d = x - y
    n = int(d.size)
    nonzero = int(np.count_nonzero(d))
    mean_diff = float(d.mean()) if n else math.nan
    if n < 2:
        return PairedTest(n, mean_diff, math.nan, math.nan, math.nan, nonzero,
                          f"{n} paired seed{'s' if n != 1 else ''}: a paired test needs at least 2")
    d_z = cohens_dz(d)
    if nonzero == 0:
        return PairedTest(n, mean_diff, math.nan, math.nan, d_z, 0,
                          "every paired difference is zero: no test possible (and d_z undefined)")
    result = stats.wilcoxon(d, alternative="two-sided")
    return PairedTest(n, mean_diff, float(result.statistic), float(result.pvalue), d_z, nonzero, None)


def format_dz(test: PairedTest | None) -> str:
    """A table cell for a test's d_z: ``undefined`` where two or more pairs have an SD of zero (up
    to rounding), ``n/a`` where there is no test."""
    if test is None or test.n < 2:
        return "n/a"
    return "undefined" if math.isnan(test.d_z) else f"{test.d_z:.2f}"


def holm(p_values: ArrayLike) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (nan: no test, left out of the family
    and kept nan): the i-th smallest of m becomes max over j <= i of min(1, (m - j + 1) p_(j))."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full(p.shape, math.nan)
    tested = np.flatnonzero(np.isfinite(p))
    order = tested[np.argsort(p[tested], kind="stable")]
    m = order.size
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[index]))
        adjusted[index] = running
    return adjusted.tolist()
