"""Metrics of a run (docs/method.md, Metrics), computed the same way for every controller.

* ``v_rms_error_mps``: RMS of (speed - reference speed at the vehicle's position) over every
  control step of the run, start-up included.
* ``jerk_rms_mps3``: RMS of the jerk, the time derivative of the longitudinal acceleration.
  The acceleration is the mean over each control step (the speed's change over the 0.099 s
  step divided by it, which is what a 10 Hz speed sensor gives and what filters the 3 ms
  soil-contact noise); the jerk is its first difference divided by the control period.
  No further filtering.
* ``max_lateral_error_m``: largest distance from the path.
* :func:`jerk_rms_split` (benchmarks): the same jerk's RMS before and after a given time
  (the start-up against the rest of a run).
* :func:`command_change_rms` (benchmarks): RMS change of the command from one control step
  to the next after a given time, the signature of a limit cycle in the command.
"""

from __future__ import annotations

import numpy as np


def v_rms_error(speed: np.ndarray, v_ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(speed) - np.asarray(v_ref)) ** 2)))


def _jerk(t: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """The jerk of each control step (the acceleration's first difference over the step)."""
    return np.diff(np.asarray(accel)) / np.diff(np.asarray(t))


def jerk_rms(t: np.ndarray, accel: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sqrt(np.mean(_jerk(t, accel)**2)))


def jerk_rms_split(t: np.ndarray, accel: np.ndarray, at: float) -> tuple[float, float]:
    """RMS jerk (as :func:`jerk_rms`) over the steps that end before ``at`` [s] and over the
    rest (NaN for a part without steps)."""
    jerk = _jerk(t, accel)
    early = np.asarray(t)[1:] < at

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")

    return rms(jerk[early]), rms(jerk[~early])


def command_change_rms(t: np.ndarray, command: np.ndarray, after: float = 0.0) -> float:
    """RMS of the command's change per control step, over the steps that end at or after
    ``after`` [s] (NaN if none do)."""
    late = np.asarray(t)[1:] >= after
    change = np.diff(np.asarray(command, dtype=float))[late]
    return float(np.sqrt(np.mean(change**2))) if len(change) else float("nan")


def tracking_metrics(t, speed, accel, v_ref, lateral_error) -> dict[str, float]:
    return {
        "v_rms_error_mps": v_rms_error(speed, v_ref),
        "jerk_rms_mps3": jerk_rms(t, accel),
        "max_lateral_error_m": float(np.max(np.abs(lateral_error))) if len(t) else 0.0,
    }
