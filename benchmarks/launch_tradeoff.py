"""Jerk against tracking at the launch: what a gentler start costs the speed tracking.

    python benchmarks/launch_tradeoff.py [--seconds 30] [--rates 0.2,0.1,0.05,0.03]

Every scenario starts from rest, and the start-up dominates both metrics: the MPC (and the
PID, and AC2MPC, which adds to the MPC's command) launches at full throttle, reaches the
reference in about 1 s and cuts the throttle, so the acceleration swings from about +3 to
-1.3 m/s^2 within 0.3 s (``benchmarks/jerk_split.py``: the first 5 s carry most of the RMS
jerk). This benchmark asks whether that launch jerk can be removed without giving up
tracking: it runs the MPC with its throttle command slew-limited (at most ``rate`` change
per 0.1 s control step, an actuator limit the MPC does not know of) on the paper's six
scenarios (deterministic: one run each) and prints dV_rms and RMS jerk (computed as the
reproduction does) per scenario and rate. Compare with the reproduction's AC and AC2MPC
rows (``summary.md``).
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.evaluation.runs import resolve_terrain  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import PAPER_SCENARIOS, resolve_path, resolve_profile  # noqa: E402
from ac2mpc.signals import Command  # noqa: E402


class SlewLimitedMPC(MPCController):
    """The MPC whose throttle command may change by at most ``rate`` per control step."""

    def __init__(self, path, profile, rate: float | None) -> None:
        self.rate = rate
        super().__init__(path, profile)

    def reset(self) -> None:
        super().reset()
        self._pedal = 0.0

    def act(self, measurement) -> Command:
        c = super().act(measurement)
        if self.rate is None:
            return c
        self._pedal = min(self._pedal + self.rate, max(self._pedal - self.rate, c.pedal))
        return Command(self._pedal, c.steer_rate)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", default="0.2,0.1,0.05,0.03")
    args = ap.parse_args()
    rates: list[float | None] = [None] + [float(r) for r in args.rates.split(",")]
    heads = ["MPC"] + [f"slew {r:g}/step" for r in rates[1:]]
    print("dV_rms [m/s] / RMS jerk [m/s^3] of the MPC, its throttle slew-limited\n")
    print("| scenario | " + " | ".join(heads) + " |")
    print("|---" * (len(heads) + 1) + "|")
    for name, sc in PAPER_SCENARIOS.items():
        profile = resolve_profile(sc.reference)
        cells = []
        for rate in rates:
            setup = SimulationSetup("mpc", "vehicle", resolve_terrain(sc.terrain), profile,
                                    resolve_path(sc.path), args.seconds)
            _, m = run_tracking(make_plant("vehicle", setup.terrain, 0),
                                SlewLimitedMPC(setup.path, profile, rate), setup)
            cells.append(f"{m['v_rms_error_mps']:.3f} / {m['jerk_rms_mps3']:.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
