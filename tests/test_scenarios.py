"""The curved paths of lateral training and of the benchmarks' probes: inside the training
family, never the evaluation path."""

import math

import numpy as np
import pytest

from ac2mpc.scenarios import (
    PATH_AMPLITUDE,
    PATH_WAVELENGTH,
    PROBE_CURVES,
    TRAINING_AMPLITUDE,
    TRAINING_MAX_CURVATURE,
    TRAINING_WAVELENGTH,
    VALIDATION_CURVE,
    probe_paths,
    s_curve_path,
    training_path,
    validation_path,
)


def peak_curvature(path) -> float:
    return float(np.abs(path.vertex_curvature).max())


def test_s_curve_curvature_is_the_analytic_one():
    # y = A (1 - cos(k x)) has curvature A k^2 at x = 0; sampled every 0.5 m on a 60 m
    # wavelength the heading-difference estimate is within 0.5% of it (discretisation)
    path = s_curve_path()
    expected = PATH_AMPLITUDE * (2 * math.pi / PATH_WAVELENGTH) ** 2
    assert peak_curvature(path) == pytest.approx(expected, rel=5e-3)
    assert path.points[0].tolist() == [0.0, 0.0]


def test_training_paths_stay_in_their_family_and_away_from_the_evaluation_path():
    rng = np.random.default_rng(7)
    for _ in range(200):
        path = training_path(rng)
        y = path.points[:, 1]
        amplitude = float(np.abs(y).max()) / 2  # the curve swings 0..2A
        assert TRAINING_AMPLITUDE[0] - 1e-9 <= amplitude <= TRAINING_AMPLITUDE[1] + 1e-6
        # 1% over the cap at most: the sampled curvature estimate, as above
        assert peak_curvature(path) <= TRAINING_MAX_CURVATURE * 1.01


@pytest.mark.parametrize("amplitude, wavelength", [*PROBE_CURVES, VALIDATION_CURVE])
def test_probe_and_validation_curves_are_training_family_members(amplitude, wavelength):
    assert TRAINING_AMPLITUDE[0] <= abs(amplitude) <= TRAINING_AMPLITUDE[1]
    assert TRAINING_WAVELENGTH[0] <= wavelength <= TRAINING_WAVELENGTH[1]
    # the training draw's exclusion around the evaluation path (scenarios.training_path)
    assert not (abs(abs(amplitude) - PATH_AMPLITUDE) < 0.4
                and abs(wavelength - PATH_WAVELENGTH) < 12.0)
    assert abs(amplitude) * (2 * math.pi / wavelength) ** 2 <= TRAINING_MAX_CURVATURE


def test_probe_paths_curve_like_the_evaluation_path():
    # the probes stand in for the evaluation path's difficulty: peak curvature within 15% of
    # its 0.022 1/m (0.025, 0.021, 0.024), and each long enough for a 30 s run at 4 m/s
    evaluation = peak_curvature(s_curve_path())
    for path in probe_paths():
        assert peak_curvature(path) == pytest.approx(evaluation, rel=0.15)
        assert path.s[-1] > 30 * 4.0


def test_lateral_validation_is_its_curve_and_neither_probe_nor_evaluation_path():
    path = validation_path()
    amplitude, wavelength = VALIDATION_CURVE
    assert peak_curvature(path) == pytest.approx(amplitude * (2 * math.pi / wavelength) ** 2,
                                                 rel=5e-3)  # 0.039 1/m; sampling as above
    assert VALIDATION_CURVE not in PROBE_CURVES
