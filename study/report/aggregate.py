"""The aggregate view through rliable: each method's IQM and probability of improvement over ``ppo``.

Agarwal et al. (2021), with the ``rliable`` library (the ``report`` extra): 95% stratified
bootstrap intervals over the runs, seeded, so that a report is reproducible.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from study.report.tables import BASELINE
from study.text import cell

BOOTSTRAP_REPS = 2000


def render_aggregate(rates: dict[str, dict[int, float]]) -> list[str]:
    """The interquartile mean of each method's final win rates and the probability that it
    improves on ppo, each with a 95% stratified-bootstrap interval."""
    out = ["", "## Aggregate view: IQM and probability of improvement", ""]
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError:
        return out + ["Not computed: needs the `rliable` library (`pip install 'duel2d-league[report]'`)."]
    scores = {g: np.array([[v] for _, v in sorted(by_seed.items())]) for g, by_seed in rates.items() if by_seed}
    if not scores:
        return out + ["No finished runs."]

    def estimate(entries: dict, func: Callable) -> tuple[dict, dict]:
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
        cells = [f"`{group}`", str(len(values)), cell(float(iqm[group][0])), f"[{cell(low)}, {cell(high)}]"]
        if group in probs:
            p_low, p_high = prob_ci[group][:, 0]
            cells += [cell(float(probs[group])), f"[{cell(p_low)}, {cell(p_high)}]"]
        else:
            cells += ["-", "-"]
        out.append("| " + " | ".join(cells) + " |")
    return out
