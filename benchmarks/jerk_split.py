"""Where the jerk of a reproduction's runs comes from: the start-up (first 5 s: settling,
launch from rest, the overshoot) against the rest of the run, and the command's
step-to-step change after the start-up (the ripple a compensator can add).

    python benchmarks/jerk_split.py OUT [--split 5.0]

OUT is an ``ac2mpc reproduce`` output; prints, per scenario and controller, the IQM over
seeds of the RMS jerk before and after ``--split`` seconds (jerk computed as the
reproduction does: first difference of the per-control-step mean acceleration) and the
RMS step-to-step command change after it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ac2mpc.evaluation.metrics import command_change_rms, jerk_rms_split
from ac2mpc.evaluation.statistics import iqm
from ac2mpc.evaluation.trace import read_trace_csv

CONTROLLERS = ("mpc", "pid", "ac", "ac2mpc")


def split(trace: dict[str, np.ndarray], at: float) -> tuple[float, float, float]:
    return (*jerk_rms_split(trace["t_s"], trace["accel_mps2"], at),
            command_change_rms(trace["t_s"], trace["command"], at))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", type=float, default=5.0)
    args = ap.parse_args()
    print(f"| scenario | controller | jerk, first {args.split:g} s [m/s³] | jerk after | "
          "command change per step after [-] |")
    print("|---|---|---|---|---|")
    for sc in sorted(p.name for p in (args.out / "runs").iterdir() if p.name != "motivating"):
        for c in CONTROLLERS:
            rows = np.array([split(read_trace_csv(f), args.split)
                             for f in sorted((args.out / "runs" / sc).glob(f"{c}_seed*.csv"))])
            if len(rows):
                e, late, du = (iqm(rows[:, k]) for k in range(3))
                print(f"| {sc} | {c} | {e:.2f} | {late:.2f} | {du:.4f} |")


if __name__ == "__main__":
    main()
