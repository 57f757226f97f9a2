"""MPC speed: closed-loop solve time per control step, one core, and agreement with a
converged IPOPT solve.

    python benchmarks/mpc_speed.py [--steps 300] [--solvers daqp,qpoases,osqp,proxqp,qrqp]

Two cases on the kinematic plant (the MPC's own model): *easy* (straight path, 8 m/s) and
*saturated* (a 14 m radius 90-degree turn at 4.5 m/s, where the steering rate sits at its
0.05 rad/s limit for many steps). For each QP solver: median / p99 / max of the MPC solve
(start, condensing, QP, expansion), median of the whole control step (references
included), fallbacks, and the largest deviation of the RTI command from IPOPT's converged
solution of the same problem from the same state (after 5 warm-up steps).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.control.mpc import ConvergedReference, MPCConfig, MPCController  # noqa: E402
from ac2mpc.control.reference import ReferencePath, SpeedProfile  # noqa: E402
from ac2mpc.vehicle.kinematic import KinematicPlant  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "control"))
from conftest import turn_path  # noqa: E402

CASES = {"easy": (lambda: ReferencePath.straight(), 8.0), "saturated": (lambda: turn_path(), 4.5)}


def run_case(name: str, solver: str, steps: int) -> dict:
    make_path, speed = CASES[name]
    cfg = MPCConfig(qp_solver=solver)
    ctl = MPCController(make_path(), SpeedProfile.constant(speed), cfg)
    plant = KinematicPlant()
    # warm the compiled code and the allocator, then the timed run
    m = plant.reset()
    ctl.reset()
    for _ in range(5):
        c = ctl.act(m)
        m = plant.step(c.pedal, c.steer_rate)
    m = plant.reset()
    ctl.reset()
    records, saturated = [], 0
    for _ in range(steps):
        c = ctl.act(m)
        r = ctl.last_references
        records.append((np.array([m.x, m.y, m.yaw, m.steer, m.speed]), r.states.copy(),
                        r.controls.copy(), np.array([c.pedal, c.steer_rate])))
        saturated += abs(c.steer_rate) >= cfg.max_steer_rate - 1e-9
        m = plant.step(c.pedal, c.steer_rate)
    stats = ctl.stats.summary()
    reference = ConvergedReference(cfg)
    devs, ipopt_ms = [], []
    for x0, ref, mu, u in records[5:]:
        t0 = time.perf_counter()
        conv = reference.solve(x0, ref, mu)
        ipopt_ms.append((time.perf_counter() - t0) * 1e3)
        devs.append(float(np.max(np.abs(conv.u0 - u))) if conv.ok else math.inf)
    return {**stats, "saturated_steps": saturated, "max_dev": max(devs),
            "median_dev": float(np.median(devs)), "ipopt_ms": float(np.median(ipopt_ms))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--solvers", default="daqp,qpoases,osqp,proxqp,qrqp")
    args = ap.parse_args()
    print(f"{args.steps} closed-loop control steps per case, one thread; times in ms\n")
    print("| case | QP solver | solve median | solve p99 | solve max | step median | "
          "fallbacks | saturated steps | max dev from IPOPT | median dev | IPOPT median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case in CASES:
        for solver in args.solvers.split(","):
            r = run_case(case, solver, args.steps)
            print(f"| {case} | {solver} | {r['mpc_solve_ms_median']:.3f} | "
                  f"{r['mpc_solve_ms_p99']:.3f} | {r['mpc_solve_ms_max']:.3f} | "
                  f"{r['mpc_step_ms_median']:.3f} | {r['mpc_fallbacks']} | "
                  f"{r['saturated_steps']} | {r['max_dev']:.1e} | {r['median_dev']:.1e} | "
                  f"{r['ipopt_ms']:.2f} |")


if __name__ == "__main__":
    main()
