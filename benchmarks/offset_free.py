"""The offset-free MPC against the MPC on the vehicle plant: steady-state offset, lateral
tracking, jerk and solve time.

    python benchmarks/offset_free.py [--seconds 30] [--repeats 3]

* Offset: constant 3.0 m/s on the straight path on terrain-1, terrain-2 and terrain-3; the
  largest |v - 3.0| from 10 s on (target < 0.05 m/s).
* Lateral: constant 3.0 m/s on the S-curve on the same terrains; RMS and peak lateral error
  after the turn-in (from 10 s on), against the MPC's (target: not worse).
* Jerk: RMS jerk of the same S-curve runs (target: not worse than the MPC's by more than 20%).
* A limit: the same on a 3 m x 50 m S-curve at 4.0 m/s on terrain-3, which needs more than
  the 0.05 rad/s steering rate.
* Solve time: median over the runs' control steps of the MPC solve (the estimators of the
  offset-free MPC included), best of ``--repeats`` runs per case (target <= 0.10 ms).
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.control.offset_free import OffsetFreeMPCController  # noqa: E402
from ac2mpc.control.reference import ReferencePath, SpeedProfile  # noqa: E402
from ac2mpc.evaluation.runs import TURN_IN_S  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import s_curve_path  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402

TERRAINS = ("terrain-1", "terrain-2", "terrain-3")
CONTROLLERS = {"MPC": MPCController, "OF-MPC": OffsetFreeMPCController}


def run(cls, terrain: str, path: ReferencePath, seconds: float, speed: float = 3.0) -> dict:
    profile = SpeedProfile.constant(speed)
    setup = SimulationSetup("bench", "vehicle", PRESETS[terrain], profile, path, seconds)
    plant = make_plant("vehicle", setup.terrain, 0)
    result, metrics = run_tracking(plant, cls(path, profile, control_period=plant.control_period),
                                   setup)
    tr = result.trace
    late = tr.column("t_s") >= TURN_IN_S
    lateral = tr.column("lateral_error_m")[late]
    return {"offset": float(np.max(np.abs(tr.column("speed_mps")[late] - speed))),
            "lat_rms": float(np.sqrt(np.mean(lateral ** 2))),
            "lat_max": float(np.max(np.abs(lateral))), "jerk": metrics["jerk_rms_mps3"],
            "solve_ms": metrics["mpc_solve_ms_median"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.seconds <= TURN_IN_S:  # the lateral metrics start there
        ap.error(f"--seconds = {args.seconds:g} must exceed the {TURN_IN_S:g} s after which "
                 "the lateral error is measured")
    print("| terrain | controller | max abs(v - 3) from 10 s, straight [m/s] | lateral RMS / max "
          "from 10 s, S-curve [m] | jerk, S-curve [m/s³] | solve median [ms] |")
    print("|---|---|---|---|---|---|")
    ratios = {"lat_rms": [], "jerk": []}
    for terrain in TERRAINS:
        res = {}
        for name, cls in CONTROLLERS.items():
            straight = run(cls, terrain, ReferencePath.straight(), args.seconds)
            curves = [run(cls, terrain, s_curve_path(), args.seconds)
                      for _ in range(args.repeats)]
            res[name] = (straight, curves[0], min(c["solve_ms"] for c in curves))
            print(f"| {terrain} | {name} | {straight['offset']:.4f} | "
                  f"{curves[0]['lat_rms']:.3f} / {curves[0]['lat_max']:.3f} | "
                  f"{curves[0]['jerk']:.3f} | {res[name][2]:.4f} |")
        for key in ratios:
            ratios[key].append(res["OF-MPC"][1][key] / res["MPC"][1][key])
    print(f"OF-MPC / MPC on the S-curve: lateral RMS "
          f"{', '.join(f'{r:.2f}' for r in ratios['lat_rms'])}; jerk "
          f"{', '.join(f'{r:.2f}' for r in ratios['jerk'])} (terrain-1, -2, -3)")
    # a limit: a curve that needs more than the steering-rate limit
    x = np.arange(0.0, 2000.25, 0.5)
    tight = ReferencePath(np.column_stack([x, 3.0 * (1.0 - np.cos(2 * np.pi * x / 50.0))]),
                          name="3 m x 50 m S-curve")
    for name, cls in CONTROLLERS.items():
        r = run(cls, "terrain-3", tight, args.seconds, speed=4.0)
        print(f"{tight.name}, 4.0 m/s, terrain-3: {name} lateral RMS / max from 10 s "
              f"{r['lat_rms']:.2f} / {r['lat_max']:.2f} m")


if __name__ == "__main__":
    main()
