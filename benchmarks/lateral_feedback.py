"""What a lateral compensator could do with what it observes: a fixed feedback correction.

    python benchmarks/lateral_feedback.py [--gains 1:0,2:0,5:5,2:5] [--scenarios 1A,3A]
        [--seconds 30]

The lateral compensator (``--compensate steering|both``) adds ``s * 0.05 rad/s`` to the MPC's
steering rate, ``s`` its action in [-1, 1]; its observation carries the newest lateral and
heading errors to the path (scaled, ``ac2mpc.envs.observations``). This runs,
through the compensation step the trained policies use (``CompensatedController``, mode
``steering``, so the speed is the MPC's own and the lateral errors compare with the MPC's at
the same speed), the correction

    s = -(k_e [1/m] * lateral error [m] + k_h [1/rad] * heading error [rad])

a linear function of two observation entries that the policy's network can represent
exactly, for each ``k_e:k_h`` of ``--gains`` (physical units, so the figures do not depend on
the observation's scales). Printed: the lateral RMS error after the
turn-in (from 10 s on) and the steering-rate RMS, on three S-curves of the training family
(``ac2mpc.scenarios.PROBE_CURVES``, not the evaluation path) at 3.0 m/s on terrain-1, and on
the evaluation scenarios ``--scenarios`` (the S-curve). It measures the
authority the action and observation give, not a controller to use: if a fixed correction
halves the MPC's error, a compensator that does not has a learning problem, not a design one.
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.control.reference import SpeedProfile  # noqa: E402
from ac2mpc.envs.compensation import CompensatedController  # noqa: E402
from ac2mpc.envs.observations import HEADING_SCALE, HISTORY, LATERAL_SCALE  # noqa: E402
from ac2mpc.evaluation.runs import TURN_IN_S, lateral_metrics, resolve_terrain  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import (  # noqa: E402
    PAPER_SCENARIOS,
    probe_paths,
    resolve_path,
    resolve_profile,
)

LATERAL_INDEX = 2 + 2 * HISTORY
"""The newest lateral error in the ``steering`` observation (its table)."""
HEADING_INDEX = 2 + 3 * HISTORY
"""The newest heading error in the same observation."""


def feedback(k_e: float, k_h: float):
    """The policy stand-in: the correction from the observation's newest path errors."""
    def act(obs: np.ndarray) -> np.ndarray:
        s = -(k_e * float(obs[LATERAL_INDEX]) * LATERAL_SCALE
              + k_h * float(obs[HEADING_INDEX]) * HEADING_SCALE)
        return np.array([min(1.0, max(-1.0, s))])
    return act


def run(controller, terrain: str, profile: SpeedProfile, path,
        seconds: float) -> tuple[float, float]:
    """(lateral RMS after the turn-in [m], steering-rate RMS [rad/s])."""
    setup = SimulationSetup("lateral", "vehicle", resolve_terrain(terrain), profile, path,
                            seconds)
    result, _ = run_tracking(make_plant("vehicle", setup.terrain, 0), controller, setup)
    m = lateral_metrics(result.trace)
    return m["lateral_rms_after_m"], m["steer_rate_rms_radps"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gains", default="1:0,2:0,5:5,2:5",
                    help="k_e:k_h pairs: gains on the lateral error [1/m] and the heading "
                         "error [1/rad]")
    ap.add_argument("--scenarios", default="1A,3A")
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    if args.seconds <= TURN_IN_S:  # the lateral metrics start there
        ap.error(f"--seconds = {args.seconds:g} must exceed the {TURN_IN_S:g} s after which "
                 "the lateral error is measured")
    gains = [tuple(float(x) for x in g.split(":")) for g in args.gains.split(",")]
    cases = [(p.name, "terrain-1", SpeedProfile.constant(3.0), p) for p in probe_paths()]
    for name in args.scenarios.split(","):
        sc = PAPER_SCENARIOS[name]
        cases.append((f"scenario {name}", sc.terrain, resolve_profile(sc.reference),
                      resolve_path(sc.path)))
    print(f"Lateral RMS after {TURN_IN_S:g} s [m] / steering-rate RMS [rad/s]; correction "
          "s = -(k_e e + k_h psi), e [m], psi [rad], "
          "the MPC's throttle\n")
    print("| path | MPC | " + " | ".join(f"k_e {k:g}/m, k_h {h:g}/rad" for k, h in gains)
          + " |")
    print("|---" * (len(gains) + 2) + "|")
    for label, terrain, profile, path in cases:
        base = run(MPCController(path, profile), terrain, profile, path, args.seconds)
        cells = [run(CompensatedController("ac2mpc", feedback(k, h), path, profile,
                                           compensate="steering"),
                     terrain, profile, path, args.seconds) for k, h in gains]
        print(f"| {label} | {base[0]:.3f} / {base[1]:.4f} | "
              + " | ".join(f"{r:.3f} / {s:.4f}" for r, s in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
