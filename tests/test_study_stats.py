"""study.stats on small hand-made data whose answers are known independently of the code.

The expectations are worked out here by hand: the exact Wilcoxon null distribution by
enumerating all 2^n sign patterns, the t-interval from its formula with the t quantile for
9 degrees of freedom taken from a table (2.262157), d_z and SD with plain Python sums.
"""

from __future__ import annotations

import itertools
import math

import pytest

from study import stats

T_975_9DF = 2.2621571628  # the 0.975 quantile of Student's t with 9 df (statistical tables)


def exact_two_sided_p(differences: list[float]) -> float:
    """P(min(T+, T-) <= the observed one) under H0, by enumerating every sign pattern.

    The magnitudes must be distinct and non-zero (ranks 1..n, no ties)."""
    magnitudes = sorted(abs(d) for d in differences)
    assert len(set(magnitudes)) == len(magnitudes) and magnitudes[0] > 0
    rank = {m: i + 1 for i, m in enumerate(magnitudes)}
    n = len(differences)
    total = n * (n + 1) // 2
    t_plus = sum(rank[abs(d)] for d in differences if d > 0)
    observed = min(t_plus, total - t_plus)
    hits = 0
    for signs in itertools.product((0, 1), repeat=n):
        t = sum(r for r, s in zip(range(1, n + 1), signs) if s)
        hits += min(t, total - t) <= observed
    return hits / 2 ** n


def hand_mean_sd(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))


def test_wilcoxon_all_positive_distinct_n10_is_two_over_two_to_the_ten():
    method = [0.50 + 0.01 * i for i in range(10)]
    baseline = [0.40 + 0.01 * i - 0.003 * i for i in range(10)]   # differences 0.10 + 0.003 i, all > 0
    test = stats.paired_test(method, baseline)
    assert test.reason is None
    assert test.n == 10 and test.nonzero == 10
    assert test.p_value == pytest.approx(2 / 2 ** 10, abs=1e-12)   # 0.001953125
    assert test.statistic == 0.0                                     # no negative ranks
    assert test.stars == "**"


def test_wilcoxon_mixed_signs_matches_enumeration_of_all_sign_patterns():
    # ranks 4 and 8 negative: T- = 12, T+ = 43
    differences = [0.01, 0.02, 0.03, -0.04, 0.05, 0.06, 0.07, -0.08, 0.09, 0.10]
    baseline = [0.3] * 10
    method = [b + d for b, d in zip(baseline, differences)]
    expected = exact_two_sided_p(differences)
    assert expected == pytest.approx(134 / 1024)                    # 67 patterns on each side
    test = stats.paired_test(method, baseline)
    assert test.statistic == pytest.approx(12.0)
    assert test.p_value == pytest.approx(expected, abs=1e-9)
    assert test.stars == ""


def test_wilcoxon_one_negative_rank_one():
    differences = [-0.01] + [0.01 * (i + 2) for i in range(9)]       # T- = 1
    expected = exact_two_sided_p(differences)
    assert expected == pytest.approx(4 / 1024)                       # T+ <= 1 or >= 54: 2 + 2 patterns
    test = stats.paired_test([0.5 + d for d in differences], [0.5] * 10)
    assert test.p_value == pytest.approx(expected, abs=1e-9)
    assert test.stars == "**"


def test_t_interval_from_its_formula_with_the_tabled_quantile():
    values = [0.31, 0.42, 0.38, 0.29, 0.51, 0.47, 0.36, 0.40, 0.33, 0.45]
    mean, sd = hand_mean_sd(values)
    half = T_975_9DF * sd / math.sqrt(10)
    low, high = stats.t_interval(values)
    assert low == pytest.approx(mean - half, abs=1e-9)
    assert high == pytest.approx(mean + half, abs=1e-9)
    summary = stats.summarize(values)
    assert summary.n == 10
    assert summary.mean == pytest.approx(mean)
    assert summary.sd == pytest.approx(sd)                           # ddof = 1
    assert (summary.ci_low, summary.ci_high) == pytest.approx((mean - half, mean + half), abs=1e-9)


def test_summary_of_identical_values_and_of_one_value():
    same = stats.summarize([0.25] * 4)
    assert (same.mean, same.sd, same.ci_low, same.ci_high) == (0.25, 0.0, 0.25, 0.25)
    one = stats.summarize([0.7])
    assert one.n == 1 and one.mean == 0.7
    assert math.isnan(one.sd) and math.isnan(one.ci_low) and math.isnan(one.ci_high)
    assert stats.summarize([]).n == 0


def test_cohens_dz_by_hand():
    differences = [0.05, 0.12, -0.02, 0.08, 0.03, 0.10, 0.01, 0.07]
    mean, sd = hand_mean_sd(differences)
    assert stats.cohens_dz(differences) == pytest.approx(mean / sd)
    baseline = [0.4] * 8
    test = stats.paired_test([b + d for b, d in zip(baseline, differences)], baseline)
    assert test.d_z == pytest.approx(mean / sd)
    assert test.mean_diff == pytest.approx(mean)


def test_all_zero_differences_give_no_test_and_a_reason():
    rates = [0.2, 0.4, 0.6, 0.8]
    test = stats.paired_test(rates, list(rates))
    assert test.reason is not None and "zero" in test.reason
    assert math.isnan(test.p_value) and math.isnan(test.statistic)
    assert test.stars == ""


def test_fewer_than_two_pairs_give_a_reason():
    test = stats.paired_test([0.5], [0.3])
    assert test.reason is not None and "at least 2" in test.reason
    assert math.isnan(test.p_value)


def test_dz_is_undefined_where_the_sd_is_zero_up_to_rounding():
    assert math.isnan(stats.cohens_dz([0.1, 0.1, 0.1]))
    assert math.isnan(stats.cohens_dz([-0.1, -0.1]))
    # draw rates whose differences are equal but for float rounding: SD ~1e-17, once a d_z of ~1e15
    differences = [0.1 - 0.0, 0.3 - 0.2, 0.9 - 0.8]
    assert len(set(differences)) > 1
    assert math.isnan(stats.cohens_dz(differences))
    test = stats.paired_test([0.1, 0.3, 0.9], [0.0, 0.2, 0.8])
    assert math.isnan(test.d_z) and stats.format_dz(test) == "undefined"
    assert stats.format_dz(stats.paired_test([0.5], [0.3])) == "n/a"
    assert stats.cohens_dz([0.1, 0.1 + 1e-6]) == pytest.approx(0.1 / (1e-6 / math.sqrt(2)), rel=1e-4)


def test_stars_thresholds():
    assert stats.stars(0.0099) == "**"
    assert stats.stars(0.01) == "*"
    assert stats.stars(0.0499) == "*"
    assert stats.stars(0.05) == ""
    assert stats.stars(math.nan) == ""


def test_final_value_is_the_mean_of_the_last_ten_points():
    rates = [0.0] * 5 + [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    assert stats.final_value(rates) == pytest.approx(0.55)
    assert stats.final_value([0.2, 0.4]) == pytest.approx(0.3)     # fewer than 10: all of them
    assert stats.final_value(rates, last=2) == pytest.approx(0.95)
    with pytest.raises(ValueError):
        stats.final_value([])


def test_holm_by_hand():
    # sorted 0.01, 0.02, 0.03, 0.5 (m = 4): 0.04, 0.06, 0.06 (held up by the running max), 0.5
    adjusted = stats.holm([0.03, 0.5, 0.01, math.nan, 0.02])
    assert adjusted[:3] == pytest.approx([0.06, 0.5, 0.04]) and adjusted[4] == pytest.approx(0.06)
    assert math.isnan(adjusted[3])                 # untested: outside the family
    assert stats.holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])   # capped at 1
    assert stats.holm([]) == []
