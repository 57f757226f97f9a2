"""The plant against Chrono's HMMWV: every throttle run of the reference data.

    python benchmarks/chrono_comparison.py [REFERENCE_FOLDER]

Prints a markdown table (ours / Chrono) and the largest relative deviations. The default
folder is the copy of the reference data under tests/data/chrono.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ac2mpc.evaluation.chrono import THROTTLE_RUNS, compare_run

DEFAULT = Path(__file__).resolve().parents[1] / "tests" / "data" / "chrono"


def main() -> None:
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    print("| run | v 5 s | v 10 s | v 20 s | gear | sink front | sink rear | start lag |")
    print("|---|---|---|---|---|---|---|---|")
    worst_v = worst_s = 0.0
    for run in THROTTLE_RUNS:
        c = compare_run(folder, run)
        v = " | ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(c.speed, c.speed_ref, strict=True))
        soil = c.terrain != "rigid"
        sf = f"{c.sinkage_front:.4f} / {c.sinkage_front_ref:.4f}"
        sr = f"{c.sinkage_rear:.4f} / {c.sinkage_rear_ref:.4f}"
        print(f"| {run} | {v} | {c.gear} / {c.gear_ref} | {sf} | {sr} | "
              f"{c.move_time:.2f} / {c.move_time_ref:.2f} s |")
        worst_v = max(worst_v, *c.speed_errors())
        if soil:
            worst_s = max(worst_s, abs(c.sinkage_front / c.sinkage_front_ref - 1),
                          abs(c.sinkage_rear / c.sinkage_rear_ref - 1))
    print(f"\nlargest speed deviation {100 * worst_v:.1f}% (limit 15%), largest soil sinkage "
          f"deviation {100 * worst_s:.1f}% (limit 20%); cells are ours / Chrono")


if __name__ == "__main__":
    main()
