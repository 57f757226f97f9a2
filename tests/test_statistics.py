import math

import pytest

from ac2mpc.evaluation.statistics import mean_ci, paired_t_test, t_quantile, t_sf_two_sided


@pytest.mark.parametrize(("df", "q975"), [(1, 12.7062047362), (4, 2.7764451052),
                                         (9, 2.2621571628), (30, 2.0422724563)])
def test_t_quantiles_match_tables(df, q975):
    assert t_quantile(0.975, df) == pytest.approx(q975, rel=1e-8)
    assert t_sf_two_sided(q975, df) == pytest.approx(0.05, rel=1e-8)


def test_mean_ci_and_paired_test():
    m, h = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    assert m == 3.0 and h == pytest.approx(2.7764451052 * math.sqrt(2.5) / math.sqrt(5))
    # textbook example: differences 1, 2, 3, 4, 5 -> t = 3 / (sqrt(2.5)/sqrt(5)) = 4.2426
    diff, p = paired_t_test([2, 4, 6, 8, 10], [1, 2, 3, 4, 5])
    assert diff == 3.0 and p == pytest.approx(0.013236, rel=1e-4)
    assert paired_t_test([1, 1], [1, 1])[1] == 1.0
