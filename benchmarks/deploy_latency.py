"""Latency of the deployed controller (ONNX, no torch) against the torch one, one core.

    python benchmarks/deploy_latency.py [--policy P] [--steps 300] [--repeats 5]

Without ``--policy`` an AC2MPC policy is trained for 3,000 steps first (a policy's size, not
its quality, sets the latency). Per control step: the controller's ``act`` (MPC solve,
observation, policy), closed loop on terrain-1 with the varying profile on the S-curve,
median and 99th percentile over ``repeats`` runs. Cold start: a fresh interpreter, from the
first import of ac2mpc to the first command (median of 3).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

COLD = """
import time
t0 = time.perf_counter()
{imports}
from ac2mpc.scenarios import s_curve_path, varying_profile
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import Plant
ctl = {make}
m = Plant(PRESETS["terrain-1"]).reset()
ctl.act(m)
print(time.perf_counter() - t0)
"""


def step_times(make, steps: int, repeats: int) -> np.ndarray:
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    times = []
    for _ in range(repeats):
        ctl = make()
        plant = Plant(PRESETS["terrain-1"])
        m = plant.reset()
        ctl.reset()
        for _ in range(steps):
            t0 = time.perf_counter()
            c = ctl.act(m)
            times.append(time.perf_counter() - t0)
            m = plant.step(c.pedal, c.steer_rate)
    return np.array(times) * 1e3


def cold_start(imports: str, make: str) -> float:
    code = COLD.format(imports=imports, make=make)
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True).stdout.split()[-1]) for _ in range(3)]
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from ac2mpc.agents.controllers import AC2MPCController
    from ac2mpc.agents.export import export_policy
    from ac2mpc.agents.training import TrainConfig, train
    from ac2mpc.deploy import DeployedController
    from ac2mpc.scenarios import s_curve_path, varying_profile

    with tempfile.TemporaryDirectory() as tmp:
        policy = args.policy
        if policy is None:
            train(TrainConfig("ac2mpc", 3000, seed=0), Path(tmp) / "train")
            policy = str(Path(tmp) / "train" / "policy_final.zip")
        model = Path(tmp) / "model"
        export_policy(policy, model)
        path, profile = s_curve_path(), varying_profile()
        rows = []
        for name, make, imports, cold_make in (
                ("deployed (onnxruntime)", lambda: DeployedController(model, path, profile),
                 "from ac2mpc.deploy import DeployedController",
                 f"DeployedController({str(model)!r}, s_curve_path(), varying_profile())"),
                ("torch (stable-baselines3)",
                 lambda: AC2MPCController(policy, path, profile),
                 "from ac2mpc.agents.controllers import AC2MPCController",
                 f"AC2MPCController({policy!r}, s_curve_path(), varying_profile())")):
            t = step_times(make, args.steps, args.repeats)
            rows.append((name, np.median(t), np.percentile(t, 99), cold_start(imports, cold_make)))
    print(f"per control step over {args.repeats} x {args.steps} steps (MPC + observation + "
          "policy), and cold start (first import to first command), one core:")
    print("| controller | step median [ms] | step p99 [ms] | cold start [s] |")
    print("|---|---|---|---|")
    for name, med, p99, cold in rows:
        print(f"| {name} | {med:.3f} | {p99:.3f} | {cold:.2f} |")


if __name__ == "__main__":
    main()
