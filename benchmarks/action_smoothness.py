"""The weight of the temporal action-smoothness loss (``TrainConfig.action_smoothness``),
judged on a training reference: does the trained policy hold the throttle in a limit cycle,
and what does the weight cost the tracking?

    python benchmarks/action_smoothness.py [--weights 0,0.01,0.1] [--seeds 4] [--ac-seeds 2]

Trains AC2MPC (seeds 0..seeds-1) and AC (seeds 0..ac-seeds-1) with the default recipe and
each weight, 20,000 steps, then runs each delivered policy once on terrain-1 at a constant
3.0 m/s on the straight path for 30 s (a training condition: terrain-1, a constant speed
inside the training range; not an evaluation scenario) and prints the speed RMS error, the
RMS jerk and the RMS change of the command per step after 5 s (the limit cycle; the MPC
alone: 0.001), with the run's final 5-episode mean training reward. Outputs go to
``--out`` (re-used: finished runs are not trained again).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from ac2mpc.evaluation.executors import make_executor  # noqa: E402
from ac2mpc.evaluation.metrics import command_change_rms  # noqa: E402
from ac2mpc.evaluation.runs import eval_job, train_job  # noqa: E402
from ac2mpc.evaluation.trace import read_trace_csv  # noqa: E402


def one(agent: str, seed: int, weight: float, out: str) -> dict:
    folder = Path(out) / f"{agent}_w{weight:g}_seed{seed}"
    r = train_job(agent, seed, 20000, str(folder), overrides={"action_smoothness": weight})
    rec = eval_job("train-ref", agent, seed, "terrain-1", "constant:3", "straight", 30.0,
                   str(folder / "policy_final.zip"), str(folder / "train_ref.json"))
    trace = read_trace_csv(folder / "train_ref.csv")
    ripple = command_change_rms(trace["t_s"], trace["command"], after=5.0)
    return {"agent": agent, "seed": seed, "weight": weight, "final": r["final_reward"],
            "dv": rec["v_rms_error_mps"], "jerk": rec["jerk_rms_mps3"], "ripple": ripple}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default="0,0.01,0.1")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--ac-seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/action_smoothness")
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    jobs = [(one, (agent, s, w, args.out)) for w in weights
            for agent, n in (("ac2mpc", args.seeds), ("ac", args.ac_seeds)) for s in range(n)]
    ex = make_executor("process", args.workers)
    try:
        rows = sorted(ex.run(jobs), key=lambda r: (r["agent"], r["weight"], r["seed"]))
    finally:
        ex.close()
    print("| agent | weight | seed | final reward | dV_rms [m/s] | jerk [m/s^3] | "
          "command change per step after 5 s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agent']} | {r['weight']:g} | {r['seed']} | {r['final']:.1f} | "
              f"{r['dv']:.3f} | {r['jerk']:.2f} | {r['ripple']:.4f} |")


if __name__ == "__main__":
    main()
