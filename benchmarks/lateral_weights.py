"""Choose the lateral reward weights of lateral compensation by experiment.

    python benchmarks/lateral_weights.py [--steps 20000] [--seeds 1] [--w24 0.5,1,2]
        [--w25 0.1] [--out out/lateral_weights]

Trains AC2MPC compensating ``both`` with each lateral tracking weight W24 (and steering
smoothness W25) and judges it on data that is not an evaluation scenario: the validation
path of lateral training (``training_path`` with ``VALIDATION_PATH_SEED``) on terrain-1 at
3.0 m/s for 30 s. Prints, per weight: lateral RMS and peak after 10 s, the steering-rate
RMS, the speed RMS error, and the MPC's on the same run. Resumable (trainings are).
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ac2mpc.agents.controllers import AC2MPCController  # noqa: E402
from ac2mpc.agents.training import VALIDATION_PATH_SEED  # noqa: E402
from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.control.reference import SpeedProfile  # noqa: E402
from ac2mpc.evaluation.executors import make_executor  # noqa: E402
from ac2mpc.evaluation.runs import train_job  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import training_path  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402


def judge(controller_factory) -> dict:
    path = training_path(np.random.default_rng(VALIDATION_PATH_SEED))
    profile = SpeedProfile.constant(3.0)
    setup = SimulationSetup("judge", "vehicle", PRESETS["terrain-1"], profile, path, 30.0)
    plant = make_plant("vehicle", setup.terrain, 0)
    result, metrics = run_tracking(plant, controller_factory(path, profile,
                                                             plant.control_period), setup)
    tr = result.trace
    late = tr.column("t_s") >= 10.0
    lat = tr.column("lateral_error_m")[late]
    return {"lat_rms": float(np.sqrt(np.mean(lat ** 2))), "lat_max": float(np.abs(lat).max()),
            "steer": float(np.sqrt(np.mean(tr.column("steer_rate_radps") ** 2))),
            "v_rms": metrics["v_rms_error_mps"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--w24", default="0.5,1,2")
    ap.add_argument("--w25", default="0.1")
    ap.add_argument("--out", default="out/lateral_weights")
    args = ap.parse_args()
    grid = [(float(a), float(b)) for a in args.w24.split(",") for b in args.w25.split(",")]
    jobs = []
    for w24, w25 in grid:
        for seed in range(args.seeds):
            out = Path(args.out) / f"w24={w24:g}_w25={w25:g}" / f"seed{seed}"
            jobs.append((train_job, ("ac2mpc-both", seed, args.steps, str(out), "terrain-1",
                                     "robust", {"reward_weights": {"w24": w24, "w25": w25}})))
    ex = make_executor("process", 2)
    try:
        list(ex.run(jobs))
    finally:
        ex.close()
    mpc = judge(lambda p, s, dt: MPCController(p, s, control_period=dt))
    print(f"validation path, terrain-1, 3.0 m/s: MPC lateral RMS {mpc['lat_rms']:.3f} m, peak "
          f"{mpc['lat_max']:.3f} m, steering-rate RMS {mpc['steer']:.4f} rad/s, dV_rms "
          f"{mpc['v_rms']:.3f} m/s")
    print("| W24 | W25 | seed | lateral RMS [m] | peak [m] | steering-rate RMS [rad/s] | "
          "dV_rms [m/s] |")
    print("|---|---|---|---|---|---|---|")
    for w24, w25 in grid:
        for seed in range(args.seeds):
            policy = Path(args.out) / f"w24={w24:g}_w25={w25:g}" / f"seed{seed}" / \
                "policy_final.zip"
            r = judge(lambda p, s, dt, f=policy: AC2MPCController(f, p, s, control_period=dt))
            print(f"| {w24:g} | {w25:g} | {seed} | {r['lat_rms']:.3f} | {r['lat_max']:.3f} | "
                  f"{r['steer']:.4f} | {r['v_rms']:.3f} |")


if __name__ == "__main__":
    main()
