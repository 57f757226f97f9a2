"""Soil storage on a long drive: tiles, forgotten tiles, storage and the process's peak RSS.

    python benchmarks/soil_memory.py [--km 50] [--terrain terrain-1] [--max-mib 512]

Full throttle straight ahead from rest on fresh soil; a line every 5 km. The storage is
bounded by the grid's ``max_bytes`` (``SoilGrid``): past it the tiles farthest behind are
forgotten.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from ac2mpc.soil.params import resolve_terrain  # noqa: E402
from ac2mpc.vehicle.plant import Plant  # noqa: E402


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--km", type=float, default=50.0)
    ap.add_argument("--terrain", default="terrain-1")
    ap.add_argument("--max-mib", type=float, default=512.0)
    args = ap.parse_args()
    plant = Plant(resolve_terrain(args.terrain), max_soil_bytes=int(args.max_mib * 2**20))
    m = plant.reset()
    start_rss = peak_rss_mib()
    t0 = time.perf_counter()
    mark = 5000.0
    while m.x < args.km * 1000.0:
        m = plant.step(1.0, 0.0)
        if m.x >= mark or m.x >= args.km * 1000.0:
            g = plant.grid
            print(f"{m.x / 1000:6.1f} km, {m.t:7.0f} s simulated, {time.perf_counter() - t0:5.1f}"
                  f" s wall: {g.tiles} tiles, {g.evicted_tiles} forgotten, storage "
                  f"{g.nbytes / 2**20:.0f} MiB (bound {args.max_mib:g}), peak RSS "
                  f"{peak_rss_mib():.0f} MiB (at start {start_rss:.0f})", flush=True)
            mark += 5000.0


if __name__ == "__main__":
    main()
