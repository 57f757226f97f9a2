"""Tune the classical baselines once, on the agents' training data only.

    python benchmarks/tune_baselines.py [--seconds 20] [--speeds 4]

The data: terrain-1, constant references spread evenly over the training range
[1.5, 4.0] m/s, the straight path, the vehicle plant, runs of ``--seconds`` from rest — the
episodes the agents train on; never the evaluation scenarios (S-curve, 3.0 m/s and the
varying profile, terrains 2 and 3). The procedure, the same for both baselines: a small grid,
each setting scored by its mean speed RMS error over the references; among the settings whose
mean RMS jerk is at most 1.2x the MPC's on the same runs (the smoothness a user would accept
for the offset removed), the lowest error wins.

* PID speed controller: proportional gain kp x integral gain ki;
* offset-free MPC: the observer's disturbance random walk (``ObserverConfig.disturbance_walk``;
  with the speed noise fixed at 0.02 m/s only their ratio matters).

Prints one table per baseline (mean dV_rms, mean jerk, the winner marked) and the chosen
values, then the offset-free MPC's sensitivity to the MPC's own weights (speed and
acceleration; not tuned, the paper's are kept: they move its error by under 1%, see the
table); the defaults in ``ac2mpc.control.pid.PIDSpeed`` and
``ac2mpc.control.offset_free.ObserverConfig`` are these.
"""

from __future__ import annotations

import argparse
import itertools
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.control.mpc import MPCConfig, MPCController  # noqa: E402
from ac2mpc.control.offset_free import ObserverConfig, OffsetFreeMPCController  # noqa: E402
from ac2mpc.control.pid import PIDController, PIDSpeed  # noqa: E402
from ac2mpc.control.reference import ReferencePath, SpeedProfile  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402

JERK_ALLOWANCE = 1.2


def score(make, speeds: np.ndarray, seconds: float) -> tuple[float, float]:
    """(mean dV_rms, mean RMS jerk) of the controller ``make(path, profile, period)`` over the
    constant references ``speeds``."""
    errors, jerks = [], []
    path = ReferencePath.straight()
    for v in speeds:
        profile = SpeedProfile.constant(float(v))
        setup = SimulationSetup("tuning", "vehicle", PRESETS["terrain-1"], profile, path, seconds)
        plant = make_plant("vehicle", setup.terrain, 0)
        _, metrics = run_tracking(plant, make(path, profile, plant.control_period), setup)
        errors.append(metrics["v_rms_error_mps"])
        jerks.append(metrics["jerk_rms_mps3"])
    return float(np.mean(errors)), float(np.mean(jerks))


def pick(results: dict, jerk_cap: float):
    allowed = {k: v for k, v in results.items() if v[1] <= jerk_cap}
    pool = allowed or results
    return min(pool, key=lambda k: pool[k][0])


def table(name: str, keys: tuple[str, ...], results: dict, jerk_cap: float) -> None:
    best = pick(results, jerk_cap)
    print(f"\n{name} (jerk cap {jerk_cap:.3f} m/s³ = {JERK_ALLOWANCE} x the MPC's)")
    print("| " + " | ".join(keys) + " | mean δV_rms [m/s] | mean jerk [m/s³] |")
    print("|" + "---|" * (len(keys) + 2))
    for k, (e, j) in results.items():
        mark = " **chosen**" if k == best else ("" if j <= jerk_cap else " (jerk over cap)")
        print("| " + " | ".join(f"{x:g}" for x in k) + f" | {e:.4f} | {j:.3f}{mark} |")
    print(f"chosen: {dict(zip(keys, best, strict=True))}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--speeds", type=int, default=4)
    args = ap.parse_args()
    speeds = np.linspace(1.5, 4.0, args.speeds)
    mpc_error, mpc_jerk = score(lambda p, s, dt: MPCController(p, s, control_period=dt), speeds,
                                args.seconds)
    print(f"terrain-1, constant references {', '.join(f'{v:.2f}' for v in speeds)} m/s, "
          f"straight path, {args.seconds:g} s from rest")
    print(f"MPC: mean δV_rms {mpc_error:.4f} m/s, mean jerk {mpc_jerk:.3f} m/s³")
    cap = JERK_ALLOWANCE * mpc_jerk

    pid = {}
    for kp, ki in itertools.product((0.25, 0.5, 1.0, 2.0), (0.1, 0.2, 0.4, 0.8)):
        pid[(kp, ki)] = score(lambda p, s, dt, kp=kp, ki=ki: PIDController(
            p, s, PIDSpeed(kp=kp, ki=ki, dt=dt)), speeds, args.seconds)
    table("PID", ("kp", "ki"), pid, cap)

    of = {}
    for walk in (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1):
        of[(walk,)] = score(lambda p, s, dt, w=walk: OffsetFreeMPCController(
            p, s, observer=ObserverConfig(disturbance_walk=w), control_period=dt), speeds,
            args.seconds)
    table("offset-free MPC", ("disturbance_walk",), of, cap)

    # Not tuned, printed to show it is no lever: the MPC's own weights (speed q_v with its
    # terminal 5 q_v, acceleration r_a) at the chosen observer, against the PID's error above.
    walk = pick(of, cap)[0]
    print(f"\noffset-free MPC with disturbance_walk {walk:g}: the MPC's weights (not tuned)")
    print("| q_v | r_a | mean δV_rms [m/s] | mean jerk [m/s³] |")
    print("|---|---|---|---|")
    base = MPCConfig()
    for qv, ra in itertools.product((5.0, 10.0, 40.0), (0.1, 1.0, 4.0)):
        cfg = MPCConfig(q=(*base.q[:4], qv), p=(*base.p[:4], 5 * qv), r=(ra, base.r[1]))
        e, j = score(lambda p, s, dt, c=cfg: OffsetFreeMPCController(
            p, s, config=c, observer=ObserverConfig(disturbance_walk=walk), control_period=dt),
            speeds, args.seconds)
        print(f"| {qv:g} | {ra:g} | {e:.4f} | {j:.3f} |")


if __name__ == "__main__":
    main()
