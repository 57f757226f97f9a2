"""Choose the lateral reward weights of lateral compensation by experiment, and measure how
often a lateral compensator learns at all.

    python benchmarks/lateral_weights.py [--steps 60000] [--seeds 1] [--first-seed 0]
        [--w24 0.5,1,2] [--w25 0.1] [--compensate both|steering] [--net-arch 64,64]
        [--activation leaky_relu] [--set FIELD=VALUE ...] [--out out/lateral_weights]

Trains AC2MPC compensating ``--compensate`` (default ``both``) with each lateral tracking
weight W24 (and steering smoothness W25), the networks ``--net-arch`` and ``--activation``
(default the lateral modes' own, ``TrainConfig.net_arch``) and any other ``TrainConfig``
field given by ``--set`` (a JSON value: ``--set rollback=false --set action_smoothness=0``),
and judges it on data that is
not an evaluation scenario, terrain-1 at 3.0 m/s for 30 s: the validation path of lateral
training (``ac2mpc.scenarios.validation_path``) and the three S-curves of
``ac2mpc.scenarios.PROBE_CURVES`` (curvature like the evaluation path's). Prints, per run
and path: lateral RMS after 10 s, the steering-rate RMS and the speed RMS error, and the
MPC's on the same runs; and, from the run's training summary, at how many of the
validation's speeds (1.5-4.0 m/s on the validation path) the delivered policy leaves more
lateral error than the MPC alone. Resumable (trainings are).
"""

from __future__ import annotations

import argparse
import json
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from pathlib import Path  # noqa: E402

from ac2mpc.agents.controllers import AC2MPCController  # noqa: E402
from ac2mpc.agents.training import TrainConfig  # noqa: E402
from ac2mpc.control.mpc import MPCController  # noqa: E402
from ac2mpc.control.reference import SpeedProfile  # noqa: E402
from ac2mpc.evaluation.executors import make_executor  # noqa: E402
from ac2mpc.evaluation.runs import lateral_metrics, train_job  # noqa: E402
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking  # noqa: E402
from ac2mpc.scenarios import probe_paths, validation_path  # noqa: E402
from ac2mpc.soil.params import PRESETS  # noqa: E402


def judge_paths() -> list:
    return [validation_path(), *probe_paths()]


def judge(controller_factory, path) -> dict:
    profile = SpeedProfile.constant(3.0)
    setup = SimulationSetup("judge", "vehicle", PRESETS["terrain-1"], profile, path, 30.0)
    plant = make_plant("vehicle", setup.terrain, 0)
    result, metrics = run_tracking(plant, controller_factory(path, profile,
                                                             plant.control_period), setup)
    return {**lateral_metrics(result.trace), "v_rms": metrics["v_rms_error_mps"]}


def cell(r: dict) -> str:
    return (f"{r['lateral_rms_after_m']:.3f} / {r['steer_rate_rms_radps']:.4f} / "
            f"{r['v_rms']:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=60000)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--w24", default="0.5,1,2")
    ap.add_argument("--w25", default="0.1")
    ap.add_argument("--compensate", choices=("both", "steering"), default="both")
    ap.add_argument("--net-arch", default=None,
                    help="hidden layers of both networks, e.g. 8,32,16,8 (default: the "
                         "lateral modes')")
    ap.add_argument("--activation", default=None, choices=("relu", "leaky_relu"))
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a further TrainConfig field, its value in JSON (repeatable)")
    ap.add_argument("--out", default="out/lateral_weights")
    args = ap.parse_args()
    grid = [(float(a), float(b)) for a in args.w24.split(",") for b in args.w25.split(",")]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    extra = {} if args.net_arch is None else \
        {"net_arch": tuple(int(n) for n in args.net_arch.split(","))}
    if args.activation is not None:
        extra["activation"] = args.activation
    for item in args.set:
        name, sep, value = item.partition("=")
        try:
            extra[name] = json.loads(value)
        except json.JSONDecodeError:
            sep = ""
        if not sep or name not in TrainConfig.__dataclass_fields__:
            ap.error(f"--set {item!r}: give FIELD=VALUE with a TrainConfig field and a JSON "
                     "value (true, 0.01, null, ...)")
    run = f"ac2mpc-{args.compensate}"

    def folder(w24: float, w25: float, seed: int) -> Path:
        return Path(args.out) / f"w24={w24:g}_w25={w25:g}" / f"seed{seed}"

    jobs = [(train_job, (run, seed, args.steps, str(folder(w24, w25, seed)), "terrain-1",
                         "robust", {"reward_weights": {"w24": w24, "w25": w25}, **extra}))
            for w24, w25 in grid for seed in seeds]
    ex = make_executor("process", 2)
    try:
        list(ex.run(jobs))
    finally:
        ex.close()
    paths = judge_paths()
    nets = (f"{args.net_arch or 'default'} {args.activation or 'default'}")
    sets = "".join(f", {item}" for item in args.set)
    print(f"{run}, networks {nets}{sets}, {args.steps} steps; terrain-1, "
          "3.0 m/s, 30 s; cells: lateral RMS after 10 s [m] / steering-rate RMS [rad/s] / "
          "dV_rms [m/s]\n")
    print("| W24 | W25 | seed | " + " | ".join(p.name for p in paths)
          + " | validation speeds worse than the MPC |")
    print("|---|---|---|" + "---|" * (len(paths) + 1))
    mpc = [judge(lambda p, s, dt: MPCController(p, s, control_period=dt), p) for p in paths]
    print("| MPC | | | " + " | ".join(cell(r) for r in mpc) + " | |", flush=True)
    learned, safe = {}, {}
    for w24, w25 in grid:
        for seed in seeds:
            policy = folder(w24, w25, seed) / "policy_final.zip"
            rs = [judge(lambda p, s, dt, f=policy: AC2MPCController(f, p, s, control_period=dt),
                        path) for path in paths]
            worse = _worse_speeds(folder(w24, w25, seed))
            shown = "—" if worse is None else f"{worse[0]} of {worse[1]}"
            print(f"| {w24:g} | {w25:g} | {seed} | " + " | ".join(cell(r) for r in rs)
                  + f" | {shown} |", flush=True)
            learned[w24, w25] = learned.get((w24, w25), 0) + all(
                r["lateral_rms_after_m"] <= 0.5 * m["lateral_rms_after_m"]
                for r, m in zip(rs, mpc, strict=True))
            safe[w24, w25] = safe.get((w24, w25), 0) + (worse is not None and worse[0] == 0)
    print()
    for (w24, w25), k in learned.items():
        print(f"W24 {w24:g}, W25 {w25:g}: {k} of {len(seeds)} runs at most half the MPC's "
              f"lateral RMS on every path; {safe[w24, w25]} of {len(seeds)} no worse than the "
              "MPC at any validation speed")


def _worse_speeds(run: Path) -> tuple[int, int] | None:
    """(k, n): at k of the validation's n speeds the delivered policy's lateral RMS is above
    the untrained compensator's (the MPC's; the run's ``training_summary.json``); None for a
    run from before that was recorded."""
    summary = json.loads((run / "training_summary.json").read_text())
    if not summary.get("lateral_speeds"):
        return None
    return summary["lateral_worse_speeds"], summary["lateral_speeds"]


if __name__ == "__main__":
    main()
