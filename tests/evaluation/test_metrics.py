"""Known answers of the run metrics that benchmarks share (ac2mpc.evaluation.metrics)."""

import math

import numpy as np
import pytest

from ac2mpc.evaluation.metrics import command_change_rms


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
