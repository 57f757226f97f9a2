"""How much of an added steering rate reaches the path: the MPC steers it back out.

    python benchmarks/steer_authority.py [--gains 0.3,0.6,1.0,2.0] [--scenarios 1A,3A]

The lateral compensator (``--compensate steering|both``) adds a steering-rate correction to
the MPC's. The steering angle is a state of the MPC's model, measured every step, so an
angle added by someone else comes back to the MPC as "the wheels are turned further than
planned" and is steered back out at its next solve, unless the correction keeps adding it
(a learned one, acting on the lateral error, can); the throttle has no such state (the MPC
measures speed, not pedal).

This runs a fixed, hand-made correction that a policy could represent (it observes the MPC's
steering rate): the MPC's own steering rate scaled by ``1 + gain`` (saturated at the
0.05 rad/s limit), on the S-curve at the scenario's speed, one run each, and prints the
lateral RMS error after the turn-in (from 10 s on) with

* ``aware``: the MPC measures the steering angle as it is (today's lateral compensator);
* ``unaware``: the MPC is given the measured angle less the correction's integral (the
  angle the correction added), as it is unaware of the throttle correction.
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.evaluation.runs import TURN_IN_S, resolve_terrain  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import PAPER_SCENARIOS, resolve_path, resolve_profile  # noqa: E402
from ac2mpc.signals import Command  # noqa: E402
from ac2mpc.vehicle.params import STEERING  # noqa: E402
from ac2mpc.vehicle.plant import CONTROL_PERIOD  # noqa: E402


class ScaledSteering(MPCController):
    """The MPC with its steering rate scaled by ``1 + gain``; ``unaware``: the MPC is given
    the measured steering angle less the angle the scaling added."""

    def __init__(self, path, profile, gain: float, unaware: bool) -> None:
        self.gain, self.unaware = gain, unaware
        super().__init__(path, profile)

    def reset(self) -> None:
        super().reset()
        self.added = 0.0

    def act(self, measurement) -> Command:
        m = measurement._replace(steer=measurement.steer - self.added) if self.unaware \
            else measurement
        c = super().act(m)
        limit = STEERING.max_rate
        rate = min(limit, max(-limit, c.steer_rate * (1.0 + self.gain)))
        self.added += (rate - c.steer_rate) * CONTROL_PERIOD
        return Command(c.pedal, rate)


def lateral_rms(scenario: str, gain: float, unaware: bool, seconds: float) -> float:
    sc = PAPER_SCENARIOS[scenario]
    profile = resolve_profile(sc.reference)
    setup = SimulationSetup("mpc", "vehicle", resolve_terrain(sc.terrain), profile,
                            resolve_path(sc.path), seconds)
    result, _ = run_tracking(make_plant("vehicle", setup.terrain, 0),
                             ScaledSteering(setup.path, profile, gain, unaware), setup)
    t = result.trace.column("t_s")
    e = result.trace.column("lateral_error_m")[t >= TURN_IN_S]
    return float(np.sqrt(np.mean(e ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gains", default="0.3,0.6,1.0,2.0")
    ap.add_argument("--scenarios", default="1A,3A")
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    if args.seconds <= TURN_IN_S:  # the lateral metrics start there
        ap.error(f"--seconds = {args.seconds:g} must exceed the {TURN_IN_S:g} s after which "
                 "the lateral error is measured")
    gains = [0.0] + [float(g) for g in args.gains.split(",")]
    print("Lateral RMS error after the turn-in [m], the MPC's steering rate scaled by 1 + gain\n")
    print("| scenario | MPC | " + " | ".join(f"gain {g:g}: aware / unaware" for g in gains[1:])
          + " |")
    print("|---" * (len(gains) + 1) + "|")
    for sc in args.scenarios.split(","):
        base = lateral_rms(sc, 0.0, False, args.seconds)
        cells = [f"{lateral_rms(sc, g, False, args.seconds):.3f} / "
                 f"{lateral_rms(sc, g, True, args.seconds):.3f}" for g in gains[1:]]
        print(f"| {sc} | {base:.3f} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
