import math

import numpy as np
import pytest

from ac2mpc.evaluation.statistics import (
    iqm,
    iqm_ci,
    iqm_difference_ci,
    mean_ci,
    paired_t_test,
    probability_of_improvement,
)


def test_mean_ci_and_paired_test():
    m, h = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    # t(0.975, 4) = 2.7764451052 from the tables
    assert m == 3.0 and h == pytest.approx(2.7764451052 * math.sqrt(2.5) / math.sqrt(5))
    # textbook example: differences 1, 2, 3, 4, 5 -> t = 3 / (sqrt(2.5)/sqrt(5)) = 4.2426
    diff, p = paired_t_test([2, 4, 6, 8, 10], [1, 2, 3, 4, 5])
    assert diff == 3.0 and p == pytest.approx(0.013236, rel=1e-4)
    assert paired_t_test([1, 1], [1, 1])[1] == 1.0


def test_iqm_by_hand():
    # 8 values: 2 cut at each end, mean of 3, 4, 5, 6
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5
    # skewed, so that neither the median (6.5) nor another trim (1 cut at each end: 11)
    # gives the same: mean of 2, 3, 10, 20
    assert iqm([40, 0, 30, 1, 20, 2, 10, 3]) == pytest.approx(8.75)
    # an outlier among 10 runs (a collapsed one) does not move it: mean of the middle 6
    runs = [0.30, 0.31, 0.32, 0.33, 0.34, 0.35, 0.36, 0.37, 0.38, 3.0]
    assert iqm(runs) == pytest.approx(np.mean(runs[2:8]))


def test_bootstrap_is_stratified_by_scenario():
    # Runs identical within each scenario: resampling within scenarios cannot change the
    # IQM (always that of 1,1,1,1,5,5,5,5 = mean(1,1,5,5) = 3), so the CI has no width. A
    # bootstrap that pooled the scenarios would draw 1s and 5s in any proportion.
    assert iqm_ci([[1, 1, 1, 1], [5, 5, 5, 5]]) == (3.0, 3.0, 3.0)
    point, lo, hi = iqm_ci([[1, 2, 3, 4], [5, 6, 7, 8]])
    assert point == 4.5 and lo < point < hi and 3.0 <= lo and hi <= 6.0


def test_probability_of_improvement_by_hand():
    # scenario 1: 1 < 1.5 twice, 2 > 1.5 twice -> 2/4; scenario 2: 3 = 3 twice (one half
    # each), 4 > 3 twice -> 1/4; mean over scenarios 0.375
    p, lo, hi = probability_of_improvement([[1, 2], [3, 4]], [[1.5, 1.5], [3, 3]])
    assert p == 0.375 and 0.0 <= lo <= p <= hi <= 1.0
    # every run below every run of the other: 1 with no uncertainty
    assert probability_of_improvement([[1, 2, 3]], [[4, 5, 6]]) == (1.0, 1.0, 1.0)


def test_iqm_difference_against_a_deterministic_baseline():
    # b is one value repeated (a deterministic controller): the CI is a's shifted
    d, lo, hi = iqm_difference_ci([[1, 2, 3, 4]], [[5, 5, 5, 5]])
    a, alo, ahi = iqm_ci([[1, 2, 3, 4]])
    assert d == -2.5 and (lo, hi) == pytest.approx((alo - 5, ahi - 5))
    with pytest.raises(ValueError, match="same tasks"):
        iqm_difference_ci([[1]], [[1], [2]])


def test_the_two_sides_of_a_difference_are_resampled_independently():
    # Two controllers trained apart whose runs happen to hold the same values: resampled
    # together (paired) the difference would be 0 in every resample; independently it
    # spreads around 0.
    runs = [[float(k) for k in range(10)]]
    d, lo, hi = iqm_difference_ci(runs, runs)
    assert d == 0.0 and lo < -0.5 and hi > 0.5
    p, plo, phi = probability_of_improvement(runs, runs)
    assert p == 0.5 and plo < 0.4 and phi > 0.6


def test_a_missing_run_makes_the_probability_of_improvement_undefined_as_the_iqm():
    # P(a < b) with a NaN run once read 0.5 one way and 0.0 the other (not summing to 1)
    # while the IQM of the same runs was NaN: a missing value has no rank
    a, b = [[math.nan, 1.0]], [[2.0, 2.0]]
    assert math.isnan(probability_of_improvement(a, b)[0])
    assert math.isnan(probability_of_improvement(b, a)[0])
    assert math.isnan(iqm_ci(a)[0])


def test_a_scenario_with_a_single_run_has_no_interval_and_no_error():
    # scipy's bootstrap refuses a sample of one run (it raised once another had two)
    point, lo, hi = iqm_ci([[1.0, 2.0, 3.0], [4.0]])
    assert point == pytest.approx(2.5) and math.isnan(lo) and math.isnan(hi)
    d, lo, hi = iqm_difference_ci([[1.0, 2.0], [3.0]], [[2.0, 2.0], [2.0, 2.5]])
    assert math.isnan(lo) and math.isnan(hi)
