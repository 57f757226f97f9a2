"""The steepest grade each soil lets the vehicle climb from rest at full throttle, against
the friction limit of its wheels, and what stops it just beyond.

    python benchmarks/climb_grade.py [--seconds 20]

Climbing: on a course of one soil at that grade (the vehicle starts on it, dropped as on flat
ground), full throttle for ``--seconds``; it climbs if it ends faster than 0.5 m/s and at
least 5 m up the slope. Bisection on the grade (0-100%, to 0.5%).

The friction limit: a wheel on soil carries at most ``c A + F_z tan(phi)`` along the ground
(Mohr-Coulomb over its contact area A; every preset has c = 0). The soil's normal forces are
vertical in the wheel's frame (as in Chrono's SCM), so the motion resistance of the ruts
loads the wheel's torque, not its pull: at full slip the pull is ``F_z tan(phi)`` whatever
the sinkage (``ac2mpc wheel-test --slip 0.9``: 3,460 N of 6,000 N on terrain-1, tan(phi) =
0.577). Four wheels at that limit hold the vehicle up to ``tan(theta) = tan(phi)``. They
reach it together only if each gets the torque it can use; the driveline's open
differentials give every wheel the same torque, so the least loaded (the front ones, as load
moves rearwards on the slope) spins out first and caps the others'. The table prints, for the
run just beyond the steepest grade climbed, each axle's mean slip and pull over load over
its last 2 s: a front axle at ``tan(phi)`` with a rear one below says the differentials stop
the climb, both at ``tan(phi)`` that friction does.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ac2mpc.soil.course import Course, Segment  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402
from ac2mpc.vehicle.plant import Plant  # noqa: E402

TAIL_STEPS = 20
"""Control steps (2 s) over which the run just beyond the limit is described."""


def climb(soil, grade: float, seconds: float) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """(climbed, end speed [m/s], each wheel's mean slip and pull over load over the last
    TAIL_STEPS control steps; wheels FL, FR, RL, RR)."""
    plant = Plant(Course((Segment(-20.0, soil, grade),), name=f"{soil.name}@{grade:g}%"))
    slips, ratios = [], []
    m = plant.measurement()
    for _ in range(int(seconds * 10)):
        m = plant.step(1.0)
        it = plant.internals()
        slips.append(np.asarray(it.slip, dtype=float))
        ratios.append(np.asarray(it.traction, dtype=float)
                      / np.maximum(np.asarray(it.normal_force, dtype=float), 1.0))
        if m.speed < -1.0:  # sliding back down: the soil cannot hold the vehicle here
            break
    up = plant.course.arc_length(m.x)
    tail = slice(-TAIL_STEPS, None)
    return (m.speed > 0.5 and up > 5.0, m.speed, np.mean(slips[tail], axis=0),
            np.mean(ratios[tail], axis=0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print("| soil | steepest grade climbed from rest [%] | friction limit tan(phi) [%] | just "
          "beyond: end speed [m/s] | slip front / rear | pull over load front / rear |")
    print("|---|---|---|---|---|---|")
    for name, soil in PRESETS.items():
        lo, hi = 0.0, 100.0
        beyond = None
        while hi - lo > 0.5:
            mid = 0.5 * (lo + hi)
            ok, speed, slip, ratio = climb(soil, mid, args.seconds)
            if ok:
                lo = mid
            else:
                hi, beyond = mid, (speed, slip, ratio)
        if beyond is None:
            print(f"| {name} | {lo:.1f} | {100 * soil.tan_friction:.1f} | — | — | — |")
            continue
        speed, slip, ratio = beyond
        print(f"| {name} | {lo:.1f} | {100 * soil.tan_friction:.1f} | {speed:.2f} | "
              f"{slip[:2].mean():.2f} / {slip[2:].mean():.2f} | "
              f"{ratio[:2].mean():.3f} / {ratio[2:].mean():.3f} |")


if __name__ == "__main__":
    main()
