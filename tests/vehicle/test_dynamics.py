"""The vehicle kernel's linear algebra."""

import numpy as np

from ac2mpc.vehicle.dynamics import _solve_spd


def test_ldl_solve_matches_numpy_and_rejects_indefinite_matrices():
    rng = np.random.default_rng(7)
    for _ in range(50):
        m = rng.normal(size=(7, 7))
        # masses of very different size, as in the step matrix (kg, kg m^2, shaft inertias)
        a = m @ m.T + np.diag(10.0 ** rng.uniform(-2, 4, size=7))
        b = rng.normal(size=7)
        expected = np.linalg.solve(a, b)
        work, x = a.copy(), b.copy()
        assert _solve_spd(work, x, 7)
        # LDL^T without pivoting is backward stable for SPD matrices: the residual is at
        # rounding level relative to |a| |x|
        assert np.abs(a @ x - b).max() <= 1e-12 * np.abs(a).max() * np.abs(x).max() + 1e-12
        assert np.allclose(x, expected, rtol=1e-8, atol=1e-10)
    indefinite = np.diag([1.0, 2.0, -1.0, 1.0, 1.0, 1.0, 1.0])
    assert not _solve_spd(indefinite, np.ones(7), 7)
    assert not _solve_spd(np.full((7, 7), np.nan), np.ones(7), 7)
