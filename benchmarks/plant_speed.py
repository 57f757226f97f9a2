"""Plant speed: real-time factor, cost per control step, batch throughput, 1 km memory.

    python benchmarks/plant_speed.py [--quick]

Prints medians over repeated runs (these machines are noisy). The real-time factor is
measured on the full vehicle on terrain-1, grid spacing 0.05 m, 3 ms step, one thread,
throttle 0.6 from rest for 20 s (Chrono's reference case: 0.91 ms per 3 ms step, 3.3x), and
on the other soils, rigid ground and the mixed course of scenarios 4A/4B (25 s: its length).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from ac2mpc.soil.course import MIXED_COURSE  # noqa: E402
from ac2mpc.soil.params import PRESETS, RigidGround  # noqa: E402
from ac2mpc.vehicle.batch import PlantBatch  # noqa: E402
from ac2mpc.vehicle.plant import Plant  # noqa: E402

CHRONO_MS_PER_STEP = 0.91  # runs_summary.csv / timing_T1_throttle0.6.csv, one thread


def run_once(terrain, seconds: float, throttle: float = 0.6) -> tuple[float, int]:
    plant = Plant(terrain)
    n = int(round(seconds / plant.control_period))
    t0 = time.perf_counter()
    for _ in range(n):
        plant.step(throttle)
    return time.perf_counter() - t0, n


def real_time_factor(terrain, seconds: float, repeats: int) -> None:
    run_once(terrain, 1.0)  # compile / load the kernels
    walls = []
    n = 0
    for _ in range(repeats):
        wall, n = run_once(terrain, seconds)
        walls.append(wall)
    med = statistics.median(walls)
    steps = n * 33
    sim = n * 0.099
    print(f"{terrain.name:>10}: {sim:.1f} s simulated in {med * 1e3:.1f} ms (median of "
          f"{repeats}; min {min(walls) * 1e3:.1f}) -> real-time factor {sim / med:.0f}x, "
          f"{med / steps * 1e6:.2f} us per 3 ms step, {med / n * 1e6:.0f} us per control step")
    if terrain.name == "terrain-1":
        print(f"{'':>10}  Chrono: {CHRONO_MS_PER_STEP} ms per step -> this plant is "
              f"{CHRONO_MS_PER_STEP * 1e3 / (med / steps * 1e6):.0f}x faster")


def memory_1km() -> None:
    code = (
        "import resource, time\n"
        "from ac2mpc.soil.params import PRESETS\n"
        "from ac2mpc.vehicle.plant import Plant\n"
        "p = Plant(PRESETS['terrain-1']); p.step(0.6)\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "t0 = time.perf_counter()\n"
        "while p.state[0] < 1000.0:\n"
        "    p.step(1.0)\n"
        "wall = time.perf_counter() - t0\n"
        "peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "print(f'{p.state[0]:.0f} m in {p.time:.0f} s simulated ({wall:.1f} s wall): '\n"
        "      f'{p.grid.tiles} tiles, {p.grid.nodes_touched} nodes touched, soil storage '\n"
        "      f'{p.grid.nbytes / 2**20:.1f} MiB; process peak RSS {peak / 1024:.0f} MiB '\n"
        "      f'({(peak - base) / 1024:.1f} MiB above the start of the run)')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    print("1 km on terrain-1 at full throttle:", out.stdout.strip())


def batch_throughput(sizes: list[int], seconds: float) -> None:
    for threads in (1, os.cpu_count() or 1):
        for size in sizes:
            batch = PlantBatch([Plant(PRESETS["terrain-1"], seed=k) for k in range(size)],
                               threads=threads)
            batch.step([0.6] * size)
            n = int(round(seconds / 0.099))
            t0 = time.perf_counter()
            for _ in range(n):
                batch.step([0.6] * size)
            wall = time.perf_counter() - t0
            print(f"batch {size:>3} plants, {threads} thread(s): "
                  f"{n * size / wall:8.0f} control steps/s")
            batch.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    repeats = 3 if args.quick else 7
    print(f"machine: {os.cpu_count()} cores; numba threads {os.environ['NUMBA_NUM_THREADS']}")
    real_time_factor(PRESETS["terrain-1"], 20.0, repeats)
    # the other soils have K_c > 0: every ray hit counts for the patch size b
    real_time_factor(PRESETS["terrain-2"], 20.0, repeats)
    real_time_factor(PRESETS["terrain-3"], 20.0, repeats)
    real_time_factor(RigidGround(), 20.0, repeats)
    # scenario 4A's course: three soils, a climb and a descent (soil boundaries under wheels)
    real_time_factor(MIXED_COURSE, 25.0, repeats)
    batch_throughput([1, 2, 4, 8, 16], 2.0 if args.quick else 5.0)
    memory_1km()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(f"benchmark process peak RSS {usage.ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
