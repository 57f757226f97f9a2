"""Agent speed: environment steps per second in both modes, and the wall time of 20,000
steps of AC2MPC training with the default recipe, on one core.

    python benchmarks/agent_speed.py [--train-steps 20000] [--repeats 3]
        [--action-smoothness W] [--compensate throttle|steering|both]

``--action-smoothness`` overrides the recipe's weight of the smoothness loss (0: without it,
to time what the loss costs). ``--compensate`` times the lateral modes' training instead
(their own networks, curved paths and 20 s validations).

The one-time imports of a fresh process (torch, stable-baselines3, and torch's compiler
stack that its optimisers import) are timed apart from the training, which includes
creating the environments, the validations and writing every output file.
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
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--action-smoothness", type=float, default=None)
    ap.add_argument("--compensate", choices=("throttle", "steering", "both"),
                    default="throttle")
    args = ap.parse_args()
    for mode in ("ac", "ac2mpc"):
        print(f"{mode:>7} environment: {env_rate(mode):.0f} steps/s (median of 3 x 2000, "
              "random actions, 20 s episodes)")
    t0 = time.perf_counter()
    import torch
    import torch.optim  # noqa: F401
    from stable_baselines3 import PPO  # noqa: F401

    from ac2mpc.agents.networks import BoundedMeanPolicy  # noqa: F401

    torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)  # its lazy imports
    print(f"one-time imports of a fresh process: {time.perf_counter() - t0:.1f} s")
    walls = []
    for k in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = train(TrainConfig("ac2mpc", args.train_steps, seed=k,
                                  compensate=args.compensate,
                                  action_smoothness=args.action_smoothness), tmp)
            walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    cfg = TrainConfig("ac2mpc", 1, compensate=args.compensate,
                      action_smoothness=args.action_smoothness)
    print(f"AC2MPC training ({cfg.compensate}, recipe {cfg.recipe}, action smoothness "
          f"{cfg.action_smoothness:g}), {r.steps} steps on one "
          f"core: {wall:.1f} s wall, median of {args.repeats} seeds "
          f"({', '.join(f'{w:.1f}' for w in walls)}); {r.steps / wall:.0f} steps/s, "
          "environments, validations and files included")


if __name__ == "__main__":
    main()
