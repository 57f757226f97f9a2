"""Reward weights by experiment, judged on training conditions only (terrain-1, constant
references inside the training range, the straight path; never the evaluation scenarios).

    python benchmarks/reward_weights.py [--agent ac2mpc|ac] [--field w22] [--values
        0.1,0.5,1.0] [--seeds 10] [--first-seed 0] [--speeds 2.0,3.0,4.0] [--steps 20000]
        [--workers 2] [--out out/reward_weights]

Trains the agent with the default recipe and each value of one weight of
:class:`ac2mpc.envs.rewards.RewardWeights` (seeds ``first-seed`` ..), runs every delivered
policy (``policy_final.zip``) and the MPC alone for 30 s from rest at each constant speed,
and prints per value, over seeds and speeds: the IQM of the speed RMS error
and of the RMS jerk (both as in the reproduction; the jerk's with its 95% bootstrap CI,
stratified by speed), the jerk of the first 5 s (the launch)
and after, how many runs brake in the launch (a command below 0 in the first 5 s while the
reference is positive) and the largest step of the command there, with the training's
final reward (median; comparable only within one value: the reward changes with it) and the
median steps until the training episodes' speed error falls below the MPC's own on the
training references (the data-efficiency yardstick). Per speed, the jerk IQM against the
MPC's. Resumable: finished trainings and runs are reused (the folders name the agent, the
weight, its value, the steps and the seed). A weight the agent's reward does not contain
is refused.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.agents.training import _read_curve, steps_below  # noqa: E402
from ac2mpc.evaluation.executors import make_executor  # noqa: E402
from ac2mpc.evaluation.metrics import jerk_rms_split  # noqa: E402
from ac2mpc.evaluation.runs import eval_job, train_job, yardstick_job  # noqa: E402
from ac2mpc.evaluation.statistics import iqm, iqm_ci  # noqa: E402
from ac2mpc.evaluation.trace import read_trace_csv  # noqa: E402

LAUNCH_S = 5.0  # [s] the start-up: settling, launch from rest, the overshoot
FIELDS = {"ac": ("w11", "w12", "w13"), "ac2mpc": ("w21", "w22", "w23", "w26")}
"""The weights of each agent's reward with throttle compensation (r1, r2)."""


def launch_figures(csv: Path) -> tuple[float, float, float, float]:
    """(jerk RMS before LAUNCH_S, after it, lowest command before it, largest command step
    before it) of one run's trace."""
    tr = read_trace_csv(csv)
    t, u = tr["t_s"], tr["command"]
    return (*jerk_rms_split(t, tr["accel_mps2"], LAUNCH_S), float(u[t < LAUNCH_S].min()),
            float(np.abs(np.diff(u)[t[1:] < LAUNCH_S]).max()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agent", choices=("ac2mpc", "ac"), default="ac2mpc")
    ap.add_argument("--field", default="w22")
    ap.add_argument("--values", default="0.1,0.5,1.0")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--speeds", default="2.0,3.0,4.0")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/reward_weights")
    args = ap.parse_args()
    weights = [float(w) for w in args.values.split(",")]
    agent, field = args.agent, args.field
    if field not in FIELDS[agent]:
        ap.error(f"--field {field}: {agent}'s reward has {', '.join(FIELDS[agent])}")
    speeds = [float(v) for v in args.speeds.split(",")]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    root = Path(args.out)

    def folder(w: float, s: int) -> Path:
        return root / f"{agent}_{field}={w:g}_steps{args.steps}_seed{s}"

    def run_json(name: str, v: float) -> Path:
        return root / "runs" / f"{name}_v{v:g}.json"

    executor = make_executor("process", args.workers)
    try:
        train = [(train_job, (agent, s, args.steps, str(folder(w, s)), "terrain-1",
                              "robust", {"reward_weights": {field: w}}))
                 for w in weights for s in seeds]
        train.append((yardstick_job, (str(root / "mpc_training_error.json"),)))
        list(executor.run(train))
        runs = [(eval_job, ("train-ref", "mpc", 0, "terrain-1", f"constant:{v}", "straight",
                            30.0, None, str(run_json("mpc", v)))) for v in speeds]
        runs += [(eval_job, ("train-ref", agent, s, "terrain-1", f"constant:{v}",
                             "straight", 30.0, str(folder(w, s) / "policy_final.zip"),
                             str(run_json(folder(w, s).name, v))))
                 for w in weights for s in seeds for v in speeds]
        list(executor.run(runs))
    finally:
        executor.close()

    mpc_error = json.loads((root / "mpc_training_error.json").read_text())[
        "mpc_training_error_mps"]
    mpc = {v: json.loads(run_json("mpc", v).read_text()) for v in speeds}
    print(f"{agent.upper()}, {field}, seeds {seeds.start}-{seeds.stop - 1}, {args.steps} "
          "steps, default recipe; "
          f"runs: terrain-1, straight path, constant {args.speeds} m/s, 30 s from rest")
    mpc_launch = [launch_figures(run_json("mpc", v).with_suffix(".csv")) for v in speeds]
    print(f"MPC alone: dV_rms {statistics.mean(mpc[v]['v_rms_error_mps'] for v in speeds):.4f}"
          f" m/s, jerk {statistics.mean(mpc[v]['jerk_rms_mps3'] for v in speeds):.3f} m/s^3 "
          f"(mean over speeds), launch / after {statistics.mean(x[0] for x in mpc_launch):.2f}"
          f" / {statistics.mean(x[1] for x in mpc_launch):.2f}, braking in the launch at "
          f"{sum(1 for x in mpc_launch if x[2] < 0.0)} of {len(speeds)} speeds")
    print(f"| {field} | dV_rms IQM [m/s] | jerk IQM [95% CI] [m/s^3] | jerk IQM per speed "
          "(MPC) | launch jerk / after, IQM | runs braking in the launch | largest launch "
          "step, median | final reward median / min | steps to MPC's training error, "
          "median (reached) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for w in weights:
        recs = {(s, v): json.loads(run_json(folder(w, s).name, v).read_text())
                for s in seeds for v in speeds}
        launch = {k: launch_figures(run_json(folder(w, k[0]).name, k[1]).with_suffix(".csv"))
                  for k in recs}
        dv = np.array([r["v_rms_error_mps"] for r in recs.values()])
        jerk_iqm, jerk_lo, jerk_hi = iqm_ci(
            [[recs[s, v]["jerk_rms_mps3"] for s in seeds] for v in speeds])
        per_speed = ", ".join(
            f"{v:g}: {iqm(np.array([recs[s, v]['jerk_rms_mps3'] for s in seeds])):.3f} "
            f"({mpc[v]['jerk_rms_mps3']:.3f})" for v in speeds)
        summaries = [json.loads((folder(w, s) / "training_summary.json").read_text())
                     for s in seeds]
        finals = [r["final_reward"] for r in summaries]
        reach = [steps_below(_read_curve(folder(w, s) / "training_curve.csv"), mpc_error)
                 for s in seeds]
        hit = [x for x in reach if not math.isnan(x)]
        braking = sum(1 for x in launch.values() if x[2] < 0.0)
        print(f"| {w:g} | {iqm(dv):.4f} | {jerk_iqm:.3f} [{jerk_lo:.3f}, {jerk_hi:.3f}] | "
              f"{per_speed} | "
              f"{iqm(np.array([x[0] for x in launch.values()])):.2f} / "
              f"{iqm(np.array([x[1] for x in launch.values()])):.2f} | "
              f"{braking} of {len(launch)} | "
              f"{statistics.median(x[3] for x in launch.values()):.3f} | "
              f"{statistics.median(finals):.1f} / {min(finals):.1f} | "
              f"{statistics.median(hit) if hit else math.nan:.0f} ({len(hit)}/{len(reach)}) |")


if __name__ == "__main__":
    main()
