"""Reward weights by experiment: train one seed per candidate on terrain-1 (the training
soil) and score the final policy on terrain-1 at the A scenarios' constant 3 m/s.

    python benchmarks/reward_weights.py [--steps 15000] [--workers 2] [--out DIR]

Prints, per candidate, the final training reward, the speed RMS error and the RMS jerk of
a 30 s evaluation run from rest (straight path), so that tracking and smoothness can be
weighed against each other.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

CANDIDATES = [
    ("ac", dict(w12=0.5)),
    ("ac", dict(w12=0.1)),
    ("ac", dict(w12=1.0)),
    ("ac2mpc", dict(w22=0.1, w23=0.5)),
    ("ac2mpc", dict(w22=0.5, w23=0.5)),
    ("ac2mpc", dict(w22=0.1, w23=0.0)),
]


def run(job):
    mode, weights, steps, out = job
    from ac2mpc.agents.training import TrainConfig, steps_to_fraction, train
    from ac2mpc.control.reference import ReferencePath
    from ac2mpc.envs.rewards import RewardWeights
    from ac2mpc.evaluation.simulation import (
        SimulationSetup,
        make_controller,
        make_plant,
        run_tracking,
    )
    from ac2mpc.scenarios import constant_profile
    from ac2mpc.soil.params import PRESETS

    tag = "_".join(f"{k}{v}" for k, v in weights.items())
    folder = Path(out) / f"{mode}_{tag}"
    r = train(TrainConfig(mode, steps, seed=0, reward_weights=RewardWeights(**weights)), folder)
    s90, final = steps_to_fraction(r.curve)
    setup = SimulationSetup(mode, "vehicle", PRESETS["terrain-1"], constant_profile(),
                            ReferencePath.straight(), 30.0, policy=str(folder / "policy_final.zip"))
    plant = make_plant("vehicle", setup.terrain, 0)
    _, m = run_tracking(plant, make_controller(setup, plant.control_period), setup)
    return mode, weights, final, s90, m["v_rms_error_mps"], m["jerk_rms_mps3"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=15000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/reward_weights")
    a = ap.parse_args()
    jobs = [(m, w, a.steps, a.out) for m, w in CANDIDATES]
    print("| agent | weights | final train reward | steps to 90% | dV_rms on 1A [m/s] | "
          "jerk RMS [m/s^3] |")
    print("|---|---|---|---|---|---|")
    with ProcessPoolExecutor(a.workers) as pool:
        for mode, w, final, s90, dv, jerk in pool.map(run, jobs):
            print(f"| {mode} | {w} | {final:.1f} | {s90:.0f} | {dv:.3f} | {jerk:.3f} |",
                  flush=True)


if __name__ == "__main__":
    main()
