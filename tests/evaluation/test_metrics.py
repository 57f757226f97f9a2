"""Known answers of the run metrics that benchmarks share (ac2mpc.evaluation.metrics)."""

import math

import numpy as np
import pytest

from ac2mpc.evaluation.metrics import command_change_rms, jerk_rms, jerk_rms_split


def test_command_change_rms_sees_a_limit_cycle_after_the_start_only():
    t = np.arange(0.0, 10.0, 0.1) + 0.1
    command = np.where(t < 5.0, np.linspace(1.0, 0.2, len(t)), 0.2)
    # from 5 s on a period-2 cycle of amplitude 0.04: every step changes by 0.08
    late = t >= 5.0
    command[late] += 0.04 * (-1.0) ** np.arange(late.sum())
    assert command_change_rms(t, command, after=5.5) == pytest.approx(0.08, rel=1e-9)
    # a steady command changes by nothing; no step after the end: NaN
    assert command_change_rms(t, np.full(len(t), 0.3), after=2.0) == 0.0
    assert math.isnan(command_change_rms(t, command, after=20.0))


def test_jerk_rms_split_separates_a_launch_from_a_steady_run():
    t = np.arange(1, 101) / 10.0  # 0.1 ... 10 s, with t = 3.0 exactly
    # acceleration ramps by 0.3 m/s^2 per 0.1 s step up to 2.9 s (jerk 3 m/s^3), then is
    # constant: the split at 3 s gives 3 before and 0 after (the step that ends at 3.0 s,
    # with jerk 0, belongs to the part after)
    accel = np.minimum(np.arange(len(t)) * 0.3, 0.3 * 28)
    before, after = jerk_rms_split(t, accel, 3.0)
    assert before == pytest.approx(3.0, rel=1e-9)
    assert after == pytest.approx(0.0, abs=1e-9)
    # the two parts' mean squares, weighted by their steps, give the whole run's
    n_early = int(np.sum(t[1:] < 3.0))
    whole = math.sqrt((n_early * before**2 + (len(t) - 1 - n_early) * after**2) / (len(t) - 1))
    assert jerk_rms(t, accel) == pytest.approx(whole, rel=1e-9)
    # a split before the first step leaves nothing before it: NaN, and the whole run after
    first, rest = jerk_rms_split(t, accel, 0.0)
    assert math.isnan(first) and rest == pytest.approx(jerk_rms(t, accel), rel=1e-12)
