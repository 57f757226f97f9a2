"""Classical terramechanics of a rigid wheel: the ground truth the SCM plant is tested on.

* Resting wheel: the Bekker pressure over the whole chord carries the load,
  ``W = b_w * integral (K_c/b + K_phi) s(x)^n dx`` with ``s(x) = z0 - (r - sqrt(r^2 - x^2))``.
* Rolling wheel (Bekker's closed form): only the front half carries it,
  ``z0 = [3W / ((3 - n)(K_c + b K_phi) sqrt(D))]^(2/(2n+1))`` and compaction resistance
  ``R_c = b (K_c/b + K_phi) z0^(n+1) / (n+1)``.
"""

from __future__ import annotations

import math

import numpy as np

from ac2mpc.errors import check_range
from ac2mpc.soil.params import SoilParams

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


def bekker_modulus(soil: SoilParams, inv_b: float) -> float:
    """K_c/b + K_phi [Pa/m^n] for a patch of characteristic size b = 1/inv_b."""
    return soil.bekker_kc * inv_b + soil.bekker_kphi


def resting_load(soil: SoilParams, radius: float, width: float, sinkage: float,
                 inv_b: float) -> float:
    """Vertical load [N] a resting rigid wheel carries at ``sinkage`` (Bekker over the chord)."""
    if sinkage <= 0.0:
        return 0.0
    z0 = min(sinkage, radius)
    half = math.sqrt(radius**2 - (radius - z0) ** 2)
    x = half * _GL_X
    s = z0 - (radius - np.sqrt(radius**2 - x**2))
    p = bekker_modulus(soil, inv_b) * np.maximum(s, 0.0) ** soil.bekker_n
    return float(width * half * np.sum(_GL_W * p))


def resting_sinkage(soil: SoilParams, radius: float, width: float, load: float,
                    inv_b: float) -> float:
    """Sinkage [m] at which a resting rigid wheel carries ``load`` [N] (bisection)."""
    check_range("load", load, 0.0, None, low_open=True, unit="N")
    lo, hi = 0.0, radius
    if resting_load(soil, radius, width, hi, inv_b) < load:
        return radius
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if resting_load(soil, radius, width, mid, inv_b) < load:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def rolling_sinkage(soil: SoilParams, radius: float, width: float, load: float) -> float:
    """Bekker's closed-form sinkage [m] of a slowly rolling rigid wheel."""
    n = soil.bekker_n
    k = soil.bekker_kc + width * soil.bekker_kphi
    base = 3.0 * load / ((3.0 - n) * k * math.sqrt(2.0 * radius))
    return base ** (2.0 / (2.0 * n + 1.0))


def compaction_resistance(soil: SoilParams, width: float, sinkage: float) -> float:
    """Bekker's compaction resistance [N]: the work of making the rut per unit length (0 for
    a wheel that makes no rut, ``sinkage <= 0``)."""
    n = soil.bekker_n
    s = max(sinkage, 0.0)
    return width * (soil.bekker_kc / width + soil.bekker_kphi) * s ** (n + 1.0) / (n + 1.0)
