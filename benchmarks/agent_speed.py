"""Agent speed: environment steps per second in both modes, and the wall time of 20,000
steps of AC2MPC training, on one core.

    python benchmarks/agent_speed.py [--train-steps 20000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.agents.training import TrainConfig, train  # noqa: E402
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv  # noqa: E402


def env_rate(mode: str, steps: int = 2000, repeats: int = 3) -> float:
    env = SpeedTrackingEnv(mode)
    rng = np.random.default_rng(0)
    rates = []
    env.reset(seed=0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 1).astype(np.float32))
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train-steps", type=int, default=20000)
    args = ap.parse_args()
    for mode in ("ac", "ac2mpc"):
        print(f"{mode:>7} environment: {env_rate(mode):.0f} steps/s (median of 3 x 2000, "
              "random actions, 20 s episodes)")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = train(TrainConfig("ac2mpc", args.train_steps, seed=0), tmp)
        wall = time.perf_counter() - t0
    print(f"AC2MPC training, {r.steps} steps on one core: {wall:.1f} s wall "
          f"({r.steps / wall:.0f} steps/s, environment creation and saving included)")


if __name__ == "__main__":
    main()
