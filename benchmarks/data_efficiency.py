"""Data efficiency of AC2MPC against AC: training curves over several seeds.

    python benchmarks/data_efficiency.py [--seeds 3] [--steps 30000] [--workers 2] [--out DIR]

Trains both agents (paper settings, terrain-1, constant references) for every seed, in
parallel processes, and prints per seed the steps at which the 5-episode moving average of
the episode reward first reaches 90% of that run's final reward (mean of its last 20% of
episodes), the final reward, and the ratio AC / AC2MPC. Runs are resumable (same --out).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def run(args: tuple[str, int, int, str]) -> tuple[str, int, float, float, float, int]:
    mode, seed, steps, out = args
    from ac2mpc.agents.training import TrainConfig, steps_to_fraction, train

    t0 = time.perf_counter()
    r = train(TrainConfig(mode, steps, seed=seed), Path(out) / f"{mode}_seed{seed}")
    s90, final = steps_to_fraction(r.curve)
    return mode, seed, s90, final, time.perf_counter() - t0, r.episodes


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=30000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/data_efficiency")
    a = ap.parse_args()
    jobs = [(m, s, a.steps, a.out) for s in range(a.seeds) for m in ("ac2mpc", "ac")]
    with ProcessPoolExecutor(a.workers) as pool:
        results = list(pool.map(run, jobs))
    by = {(m, s): (s90, final, wall, eps) for m, s, s90, final, wall, eps in results}
    print(f"{a.steps} steps per run; steps to 90% of the run's final reward\n")
    print("| seed | AC2MPC steps to 90% | AC2MPC final | AC steps to 90% | AC final | ratio |")
    print("|---|---|---|---|---|---|")
    for s in range(a.seeds):
        c, f = by[("ac2mpc", s)][:2]
        ac, fa = by[("ac", s)][:2]
        print(f"| {s} | {c:.0f} | {f:.1f} | {ac:.0f} | {fa:.1f} | {ac / c:.2f} |")
    walls = [w for *_, w, _ in by.values()]
    print(f"\nwall time per run: {min(walls):.0f} to {max(walls):.0f} s")


if __name__ == "__main__":
    main()
