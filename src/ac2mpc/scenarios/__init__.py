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


def s_curve(amplitude: float, wavelength: float, length: float = COURSE_LENGTH,
            name: str | None = None) -> ReferencePath:
    """The S-curve family of every path here: ``y = A (1 - cos(2 pi x / lambda))`` for
    ``x`` in [0, ``length``] every 0.5 m, leaving the origin along the x axis."""
    x = np.arange(0.0, length + 0.25, 0.5)
    y = amplitude * (1.0 - np.cos(2 * math.pi * x / wavelength))
    return ReferencePath(np.column_stack([x, y]),
                         name=name or f"A={amplitude:g} lambda={wavelength:g}")


def s_curve_path() -> ReferencePath:
    return s_curve(PATH_AMPLITUDE, PATH_WAVELENGTH, name="s-curve")


TRAINING_AMPLITUDE = (0.5, 3.0)  # [m]
TRAINING_WAVELENGTH = (30.0, 120.0)  # [m]
TRAINING_MAX_CURVATURE = 0.06  # [1/m]
TRAINING_PATH_LENGTH = 400.0  # [m], longer than any training or judging run


def training_path(rng: np.random.Generator) -> ReferencePath:
    """A curved path for training lateral compensation, drawn with ``rng``: the S-curve family
    ``y = +-A (1 - cos(2 pi x / lambda))`` with A and lambda uniform in TRAINING_AMPLITUDE and
    TRAINING_WAVELENGTH, curvature at most TRAINING_MAX_CURVATURE, and never near the
    evaluation path (A within 0.4 m of 2 m together with lambda within 12 m of 60 m is drawn
    again)."""
    while True:
        a = float(rng.uniform(*TRAINING_AMPLITUDE))
        lam = float(rng.uniform(*TRAINING_WAVELENGTH))
        near_eval = abs(a - PATH_AMPLITUDE) < 0.4 and abs(lam - PATH_WAVELENGTH) < 12.0
        if a * (2 * math.pi / lam) ** 2 <= TRAINING_MAX_CURVATURE and not near_eval:
            break
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    return s_curve(sign * a, lam, TRAINING_PATH_LENGTH, name=f"training A={a:.2f} lambda={lam:.1f}")


PROBE_CURVES = ((1.0, 40.0), (3.0, 75.0), (-1.5, 50.0))
"""(A [m], lambda [m]) of three training-family S-curves (:func:`s_curve`, as long as the
training paths) on which benchmarks judge lateral compensation off the evaluation path:
inside TRAINING_AMPLITUDE and TRAINING_WAVELENGTH, outside the draw's exclusion around the
evaluation path, curvature 0.025, 0.021 and 0.024 1/m (the evaluation path's: 0.022)."""


VALIDATION_CURVE = (2.5, 50.0)
"""(A [m], lambda [m]) of the S-curve lateral training validates on (:func:`validation_path`):
a training-family member (curvature 0.039 1/m, the middle of the family's range, tighter
than 92% of :func:`training_path`'s draws; outside the draw's exclusion around the
evaluation path). Chosen over the gentle draw used before (A 2.06 m,
lambda 110.7 m, 0.0066 1/m), on which a policy that tracks the path but not the speed on
tighter curves validated as well as one that tracks both (docs/lateral.md)."""


def validation_path() -> ReferencePath:
    return s_curve(*VALIDATION_CURVE, TRAINING_PATH_LENGTH, name="lateral validation")


def probe_paths() -> list[ReferencePath]:
    return [s_curve(a, lam, TRAINING_PATH_LENGTH) for a, lam in PROBE_CURVES]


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
    if spec.lower().endswith(".csv"):
        return SpeedProfile.from_csv(spec)
    raise ParameterError(f"profile = {spec!r}: use constant:V, varying or a .csv file")


SMOOTHED_PREFIX = "smoothed:"


def smoothed_spec(sigma: float, spec: str) -> str:
    """The path spec of ``spec`` smoothed by a Gaussian of ``sigma`` metres (what the command
    line's ``--smooth-path`` passes on)."""
    return f"{SMOOTHED_PREFIX}{sigma!r}:{spec}"


def resolve_path(spec: str) -> ReferencePath:
    """``straight``, ``s-curve`` (the evaluation path), ``tight-s-curve``, a CSV file with
    columns ``x_m,y_m``, or ``smoothed:SIGMA:SPEC``: any of those smoothed along its arc
    length by a Gaussian of SIGMA metres (:meth:`ReferencePath.smoothed`; for logged paths)."""
    if spec.startswith(SMOOTHED_PREFIX):
        sigma, sep, rest = spec[len(SMOOTHED_PREFIX):].partition(":")
        try:
            value = float(sigma)
        except ValueError:
            value = None
        if not sep or value is None:
            raise ParameterError(f"path = {spec!r}: use smoothed:SIGMA:PATH, SIGMA the "
                                 "smoothing's width in metres (e.g. smoothed:1.0:log.csv)")
        return resolve_path(rest).smoothed(value)
    if spec == "straight":
        return ReferencePath.straight(COURSE_LENGTH * 5)
    if spec == "s-curve":
        return s_curve_path()
    if spec == "tight-s-curve":
        return tight_s_curve_path()
    if spec.lower().endswith(".csv"):
        return ReferencePath.from_csv(spec)
    raise ParameterError(f"path = {spec!r}: use straight, s-curve, tight-s-curve or a .csv "
                         "file")


@dataclass(frozen=True)
class Scenario:
    name: str
    terrain: str
    reference: str
    """"constant", "varying" or a profile spec (``constant:V``)."""
    path: str = "s-curve"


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
TIGHT_AMPLITUDE = 2.0  # [m]
TIGHT_WAVELENGTH = 32.0  # [m]
TIGHT_SPEED = 4.5  # [m/s]


def tight_s_curve_path() -> ReferencePath:
    """The harder lateral case's path: ``y = 2 (1 - cos(2 pi x / 32 m))``, curvature up to
    0.077 1/m (the S-curve's: 0.022), so at 4.5 m/s the lateral acceleration reaches
    1.56 m/s^2, over the MPC's 1.5 limit, and the steering needs more than its 0.05 rad/s."""
    return s_curve(TIGHT_AMPLITUDE, TIGHT_WAVELENGTH, name="tight-s-curve")


LATERAL_SCENARIOS: dict[str, Scenario] = {
    "5A": Scenario("5A", "terrain-3", f"constant:{TIGHT_SPEED}", "tight-s-curve"),
}
"""The harder lateral case: soft clay, the tight S-curve at 4.5 m/s."""
SCENARIOS: dict[str, Scenario] = {**PAPER_SCENARIOS, **COURSE_SCENARIOS, **LATERAL_SCENARIOS}
