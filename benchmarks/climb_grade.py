"""The steepest grade each soil lets the vehicle climb from rest at full throttle, against
the gross traction limit of Mohr-Coulomb.

    python benchmarks/climb_grade.py [--seconds 20]

Climbing: on a course of one soil at that grade (the vehicle starts on it, dropped as on flat
ground), full throttle for ``--seconds``; it climbs if it ends faster than 0.5 m/s and at
least 5 m up the slope. Bisection on the grade (0-100%, to 0.5%). Where it fails the wheels
spin out: the table prints the mean slip and speed of the run just beyond the limit.

The limit: a wheel on soil carries at most c A + W cos(theta) tan(phi) along the ground
(Mohr-Coulomb on its contact area A under the normal load W cos(theta)); it must beat
W sin(theta) plus the motion resistance R, taken as the compaction resistance the wheel rig
measures at the static wheel load at 20% slip (``ac2mpc wheel-test``); A is the chord of the
wheel at the rig's sinkage times its width. Every preset has c = 0, so the limit is
tan(phi) cos(theta) - sin(theta) = R / W.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ac2mpc.soil.course import Course, Segment  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402
from ac2mpc.soil.rig import wheel_test  # noqa: E402
from ac2mpc.vehicle.plant import Plant  # noqa: E402


def climb(soil, grade: float, seconds: float) -> tuple[bool, float, float]:
    plant = Plant(Course((Segment(-20.0, soil, grade),), name=f"{soil.name}@{grade:g}%"))
    slips = []
    m = plant.measurement()
    for _ in range(int(seconds * 10)):
        m = plant.step(1.0)
        slips.append(np.mean(plant.internals().slip))
        if m.speed < -1.0:  # sliding back down: the soil cannot hold the vehicle here
            return False, m.speed, float(np.mean(slips[-20:]))
    up = plant.course.arc_length(m.x)
    return m.speed > 0.5 and up > 5.0, m.speed, float(np.mean(slips[-20:]))


def traction_limit(soil, wheel_load: float, ruts: bool = False) -> tuple[float, float]:
    """The grade [%] where tan(phi) cos(theta) - sin(theta) = R / W (c = 0) or, with cohesion,
    where c A + W cos tan(phi) = W sin + R; solved by bisection on theta. ``ruts``: the rear
    wheels run in the front wheels' ruts and meet no compaction resistance (half of R per
    wheel on average)."""
    rig = wheel_test(soil, wheel_load, 0.2)
    r = rig.compaction_resistance_n or rig.bekker_compaction_resistance_n
    if ruts:
        r *= 0.5
    # the contact patch: the chord of a 0.467 m wheel at the rig's sinkage, times its width
    z = min(rig.sinkage_m, 0.467)
    area = 0.254 * 2.0 * math.sqrt(max(2.0 * 0.467 * z - z * z, 0.0))
    lo, hi = 0.0, math.pi / 2
    for _ in range(60):
        th = 0.5 * (lo + hi)
        push = soil.mohr_cohesion * area + wheel_load * math.cos(th) * soil.tan_friction
        need = wheel_load * math.sin(th) + r
        lo, hi = (th, hi) if push > need else (lo, th)
    return 100.0 * math.tan(lo), r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    load = Plant(PRESETS["terrain-1"]).vehicle.total_mass * 9.81 / 4
    print("| soil | steepest grade climbed from rest [%] | just beyond: end speed [m/s], mean "
          "slip | Mohr-Coulomb limit [%], fresh soil at every wheel (motion resistance per "
          "wheel [N]) | the same, rear wheels in the front's ruts |")
    print("|---|---|---|---|---|")
    for name, soil in PRESETS.items():
        lo, hi = 0.0, 100.0
        beyond = (math.nan, math.nan)
        while hi - lo > 0.5:
            mid = 0.5 * (lo + hi)
            ok, speed, slip = climb(soil, mid, args.seconds)
            if ok:
                lo = mid
            else:
                hi, beyond = mid, (speed, slip)
        limit, r = traction_limit(soil, load)
        in_ruts, _ = traction_limit(soil, load, ruts=True)
        print(f"| {name} | {lo:.1f} | {beyond[0]:.2f}, {beyond[1]:.2f} | {limit:.1f} "
              f"({r:.0f}) | {in_ruts:.1f} |")


if __name__ == "__main__":
    main()
