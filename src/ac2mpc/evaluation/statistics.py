"""Statistics over training seeds.

Two kinds, both reported:

* the classical ones: mean with a Student-t 95% confidence interval, paired t-test by seed;
* those of Agarwal et al. (2021), "Deep reinforcement learning at the edge of the
  statistical precipice" (NeurIPS), which hold up with few, unevenly behaving runs: the
  interquartile mean (IQM: the mean of the middle 50% of the runs, scipy's ``trim_mean``
  with 25% cut at each end, as in their ``rliable``), the probability of improvement, and
  percentile confidence intervals from a *stratified* bootstrap: runs are resampled with
  replacement within each scenario (task), never across.

Why not ``rliable`` itself: it needs ``arch`` (and through it ``statsmodels``), ``pandas``,
``seaborn`` and ``absl-py`` for what is here a few lines over ``scipy.stats.bootstrap``
(which resamples several samples independently: the stratified bootstrap).

Lower is better for every metric this project reports (errors, jerk), so the probability
of improvement is ``P(X < Y)``: the chance that a run of X, drawn at random, has a lower
value than a run of Y on the same scenario, ties counting one half; averaged over scenarios.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _stats():
    """``scipy.stats``, imported on first use (half a second: the command line imports this
    module for every command)."""
    from scipy import stats

    return stats

BOOTSTRAP_RESAMPLES = 5000
BOOTSTRAP_SEED = 0
"""Fixed, so that a report is the same every time it is written from the same results."""

Tasks = Sequence[Sequence[float]]


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """(mean, half-width of the two-sided ``level`` Student-t confidence interval)."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        return math.nan, math.nan
    m = float(x.mean())
    if n == 1:
        return m, math.nan
    sd = float(x.std(ddof=1))
    return m, float(_stats().t.ppf(0.5 + level / 2.0, n - 1)) * sd / math.sqrt(n)


def paired_t_test(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """(mean of a - b, two-sided p-value) of the paired t-test; p = nan if undefined."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    n = len(d)
    if n < 2:
        return float(d.mean()) if n else math.nan, math.nan
    if float(d.std(ddof=1)) == 0.0:
        return float(d.mean()), (0.0 if d.mean() != 0.0 else 1.0)
    return float(d.mean()), float(_stats().ttest_rel(a, b).pvalue)


def iqm(values, axis: int | None = -1):
    """Interquartile mean: the mean after cutting 25% of the values at each end."""
    return _stats().trim_mean(values, 0.25, axis=axis)


def _bootstrap(samples: list[np.ndarray], statistic, level: float) -> tuple[float, float, float]:
    """(statistic, low, high): percentile CI of a stratified bootstrap over ``samples``."""
    point = float(statistic(*samples, axis=-1))
    if any(len(s) < 2 for s in samples) or math.isnan(point):
        # a single run resamples to itself, and a NaN run has no rank: no interval
        return point, math.nan, math.nan
    res = _stats().bootstrap(samples, statistic, n_resamples=BOOTSTRAP_RESAMPLES,
                             paired=False, vectorized=True, confidence_level=level,
                             method="percentile", rng=np.random.default_rng(BOOTSTRAP_SEED))
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def _tasks(tasks: Tasks) -> list[np.ndarray]:
    out = [np.asarray(t, dtype=float) for t in tasks]
    if not out or any(len(t) == 0 for t in out):
        raise ValueError("every task needs at least one run")
    return out


def iqm_ci(tasks: Tasks, level: float = 0.95) -> tuple[float, float, float]:
    """(IQM over all runs of all tasks, CI low, CI high); one task is one scenario."""
    x = _tasks(tasks)
    return _bootstrap(x, lambda *s, axis: iqm(np.concatenate(s, axis=axis), axis), level)


def iqm_difference_ci(a: Tasks, b: Tasks, level: float = 0.95) -> tuple[float, float, float]:
    """IQM(a) - IQM(b) with its CI; a and b resampled independently (different trainings),
    each within its tasks."""
    xa, xb = _tasks(a), _tasks(b)
    if len(xa) != len(xb):
        raise ValueError("a and b need the same tasks")
    k = len(xa)

    def diff(*s, axis):
        return (iqm(np.concatenate(s[:k], axis=axis), axis)
                - iqm(np.concatenate(s[k:], axis=axis), axis))

    return _bootstrap(xa + xb, diff, level)


def _p_lower(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(a run of x < a run of y), ties one half, over the last axis (broadcasting); NaN
    where a run of either is NaN (as the IQM is: a missing value has no rank)."""
    d = x[..., :, None] - y[..., None, :]
    p = np.mean((d < 0) + 0.5 * (d == 0), axis=(-2, -1))
    return np.where(np.isnan(d).any(axis=(-2, -1)), np.nan, p)


def probability_of_improvement(a: Tasks, b: Tasks,
                               level: float = 0.95) -> tuple[float, float, float]:
    """P(a < b) averaged over the tasks, with its stratified-bootstrap CI."""
    xa, xb = _tasks(a), _tasks(b)
    if len(xa) != len(xb):
        raise ValueError("a and b need the same tasks")
    k = len(xa)

    def prob(*s, axis):
        return np.mean([_p_lower(s[i], s[k + i]) for i in range(k)], axis=0)

    return _bootstrap(xa + xb, prob, level)


__all__ = ["iqm", "iqm_ci", "iqm_difference_ci", "mean_ci", "paired_t_test",
           "probability_of_improvement"]
