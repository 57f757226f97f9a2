"""Named references: the constant speed of the A scenarios, the varying profile of the B
scenarios, and the evaluation path — defined once, here, and kept fixed.

Choice of speeds (docs/method.md, Scenarios): the paper gives none, and its implied
references (above 5 m/s) are out of reach of a HMMWV with Chrono's default powertrain on loose soil,
which never leaves first gear and plateaus near 4.4 m/s on terrain-1 and terrain-2 (our
plant: 4.2 to 4.6 m/s at throttle 0.3 to 1.0 on terrain-2, the slowest soil). A reference no
controller can reach measures nothing, so:

* constant (A): 3.0 m/s — reachable on every soil with throttle to spare;
* varying (B): ``2.5 + 1.0 sin(2 pi s / 40 m)`` m/s along the path — swings between 1.5
  and 3.5 m/s, a full period every 40 m (about 16 s);
* evaluation path: a gentle S-curve ``y = 2 (1 - cos(2 pi x / 60 m))``, leaving the start
  along the vehicle's initial heading; 4 m of lateral swing per 60 m, curvature up to
  0.022 1/m (steering within 0.06 rad and its 0.05 rad/s rate limit at these speeds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.errors import ParameterError

CONSTANT_SPEED = 3.0  # [m/s]
VARYING_MEAN = 2.5  # [m/s]
VARYING_AMPLITUDE = 1.0  # [m/s]
VARYING_PERIOD = 40.0  # [m]
PATH_AMPLITUDE = 2.0  # [m]
PATH_WAVELENGTH = 60.0  # [m]
COURSE_LENGTH = 2000.0  # [m], longer than any run


def constant_profile(speed: float = CONSTANT_SPEED) -> SpeedProfile:
    return SpeedProfile.constant(speed)


def varying_profile() -> SpeedProfile:
    s = np.arange(0.0, COURSE_LENGTH + 0.5, 0.5)
    v = VARYING_MEAN + VARYING_AMPLITUDE * np.sin(2 * math.pi * s / VARYING_PERIOD)
    return SpeedProfile(s, v, name="varying")


def s_curve_path() -> ReferencePath:
    x = np.arange(0.0, COURSE_LENGTH + 0.25, 0.5)
    y = PATH_AMPLITUDE * (1.0 - np.cos(2 * math.pi * x / PATH_WAVELENGTH))
    return ReferencePath(np.column_stack([x, y]), name="s-curve")


def resolve_profile(spec: str) -> SpeedProfile:
    """``constant:V`` (m/s), ``varying``, or a CSV file with columns ``s_m,v_mps``."""
    if spec == "varying":
        return varying_profile()
    if spec.startswith("constant:"):
        try:
            v = float(spec.split(":", 1)[1])
        except ValueError:
            raise ParameterError(f"profile = {spec!r}: constant:V needs a number V [m/s]") \
                from None
        return SpeedProfile.constant(v)
    if spec == "constant":
        return constant_profile()
    if spec.endswith(".csv"):
        return SpeedProfile.from_csv(spec)
    raise ParameterError(f"profile = {spec!r}: use constant:V, varying or a .csv file")


def resolve_path(spec: str) -> ReferencePath:
    """``straight``, ``s-curve`` (the evaluation path) or a CSV file with columns ``x_m,y_m``."""
    if spec == "straight":
        return ReferencePath.straight(COURSE_LENGTH * 5)
    if spec == "s-curve":
        return s_curve_path()
    if spec.endswith(".csv"):
        return ReferencePath.from_csv(spec)
    raise ParameterError(f"path = {spec!r}: use straight, s-curve or a .csv file")


@dataclass(frozen=True)
class Scenario:
    name: str
    terrain: str
    reference: str  # "constant" or "varying"


PAPER_SCENARIOS: dict[str, Scenario] = {
    f"{i}{r}": Scenario(f"{i}{r}", f"terrain-{i}", "constant" if r == "A" else "varying")
    for i in (1, 2, 3) for r in ("A", "B")
}
"""The paper's six: one uniform soil each, flat."""
COURSE_SCENARIOS: dict[str, Scenario] = {
    "4A": Scenario("4A", "mixed-course", "constant"),
    "4B": Scenario("4B", "mixed-course", "varying"),
}
"""Terrain that changes under the wheels: ``mixed-course`` (:data:`ac2mpc.soil.course.
MIXED_COURSE`: three soils, a 10% climb and a 10% descent), never seen in training."""
SCENARIOS: dict[str, Scenario] = {**PAPER_SCENARIOS, **COURSE_SCENARIOS}
