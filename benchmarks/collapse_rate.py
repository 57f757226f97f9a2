"""How often training collapses: K seeds of both agents with one recipe, 20,000 steps on
terrain-1, two trainings at a time (one core each). Resumable: re-run with the same --out.

    python benchmarks/collapse_rate.py --recipe paper|robust --seeds 20 [--first-seed 0]
        [--steps 20000] [--workers 2] [--out out/collapse] [--agents ac2mpc,ac]
        [--set FIELD=JSON ...]

``--agents`` takes training-run names (``ac2mpc``, ``ac``, ``ac2mpc-both``, ... of
``ac2mpc.evaluation.runs.RUNS``). ``--set`` changes a field of the recipe's TrainConfig
(an experiment, e.g. ``--set target_kl=0.05`` or ``--set keep_best=false``); its runs go
to a folder named after it.

Prints, per agent: collapsed (final 5-episode mean training reward < 80% of the best
5-episode mean), degraded (< 90%), both judged on the stored curves by this revision's
detector (``ac2mpc.agents.training.curve_health``), median and minimum final reward; from
the deterministic validations (every 2,500 steps, four constant speeds on the straight
path): runs whose last policy scores < 90% of their best validation ("last < 90%"), and the
speed error of the policy each run delivers as policy_final.zip (the best-validated one for
a recipe that keeps it, else the last), median and worst; median steps until the 5-episode
mean training speed error falls below the MPC's own on the training references (the data-
efficiency yardstick; runs that never get there are counted apart); the median over the runs
of the exploration noise's standard deviation at the end (the last policy's, averaged over
its action dimensions: the reward's smoothness terms price it in every training episode);
median wall time per run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from ac2mpc.agents.recipes import RECIPES  # noqa: E402
from ac2mpc.agents.training import (  # noqa: E402
    DEGRADED_FRACTION,
    FINAL_POLICY,
    LAST_POLICY,
    _read_curve,
    curve_health,
    steps_below,
)
from ac2mpc.evaluation.executors import make_executor  # noqa: E402
from ac2mpc.evaluation.runs import train_job, yardstick_job  # noqa: E402

AGENTS = ("ac2mpc", "ac")


def final_std(run: Path) -> float:
    """The exploration noise's standard deviation of the run's last policy (the mean over
    the action dimensions), read from the saved weights."""
    from stable_baselines3.common.save_util import load_from_zip_file

    last = run / LAST_POLICY if (run / LAST_POLICY).exists() else run / FINAL_POLICY
    _, params, _ = load_from_zip_file(last, load_data=False, device="cpu")
    return float(params["policy"]["log_std"].exp().mean())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recipe", choices=list(RECIPES), required=True)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/collapse")
    ap.add_argument("--agents", default=",".join(AGENTS))
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=JSON")
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    agents = args.agents.split(",")
    name = args.recipe + "".join(f"_{k}={v}" for k, v in sorted(overrides.items()))
    root = Path(args.out) / name
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(train_job, (a, s, args.steps, str(root / f"{a}_seed{s}"), "terrain-1",
                         args.recipe, overrides)) for s in seeds for a in agents]
    yardstick = root / "mpc_training_error.json"
    jobs.append((yardstick_job, (str(yardstick),)))
    executor = make_executor("process", args.workers)
    try:
        for r in executor.run(jobs):
            if "agent" in r:
                print(f"  {r['agent']} seed {r['seed']}: final {_num(r['final_reward'])}, best "
                      f"{_num(r['best_reward'])}, {r['wall_seconds']:.1f} s", file=sys.stderr,
                      flush=True)
    finally:
        executor.close()
    mpc_error = json.loads(yardstick.read_text())["mpc_training_error_mps"]
    print(f"recipe {name}, seeds {seeds.start}-{seeds.stop - 1}, {args.steps} steps; "
          f"MPC alone on the training references: {mpc_error:.3f} m/s")
    print("| agent | collapsed (<80%) | degraded (<90%) | final reward median / min | "
          "validation: last < 90% of best | delivered policy's validation error [m/s] "
          "median / worst | steps to MPC's error, median (reached) | wall per run [s], "
          "median | runs rolled back (rollbacks) | exploration std at the end, median |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for a in agents:
        # the flags judged again on each stored curve, by this revision's detector (as the
        # reproduction's report does), not as stored when the run was trained
        runs = [{**json.loads((root / f"{a}_seed{s}" / "training_summary.json").read_text()),
                 **curve_health(_read_curve(root / f"{a}_seed{s}" / "training_curve.csv"))}
                for s in seeds]
        collapsed = [r["seed"] for r in runs if r["collapsed"]]
        degraded = [r["seed"] for r in runs if r["degraded"]]
        # a run of too few episodes has no final reward (not judged)
        finals = [r["final_reward"] for r in runs if r["final_reward"] is not None]
        if not finals:
            print(f"| {a} | runs too short to judge (fewer than 5 episodes each): more --steps "
                  "|" + " |" * 8)
            continue
        reach = [steps_below(_read_curve(root / f"{a}_seed{s}" / "training_curve.csv"),
                             mpc_error) for s in seeds]
        hit = [x for x in reach if not math.isnan(x)]
        walls = [r["wall_seconds"] for r in runs if not r["resumed_from"]]
        last_bad = [r["seed"] for r in runs
                    if r["validation_last"] < DEGRADED_FRACTION * r["validation_best"]]
        delivered = [next(v[2] for v in r["validation"] if v[0] == r["final_policy_steps"])
                     for r in runs]
        print(f"| {a} | {len(collapsed)} {collapsed or ''} | {len(degraded)} {degraded or ''} | "
              f"{statistics.median(finals):.1f} / {min(finals):.1f} | "
              f"{len(last_bad)} {last_bad or ''} | "
              f"{statistics.median(delivered):.3f} / {max(delivered):.3f} | "
              f"{statistics.median(hit) if hit else math.nan:.0f} ({len(hit)}/{len(reach)}) | "
              f"{statistics.median(walls) if walls else math.nan:.1f} | "
              f"{sum(1 for r in runs if r.get('rollbacks'))} "
              f"({sum(len(r.get('rollbacks', [])) for r in runs)}) | "
              f"{statistics.median(final_std(root / f'{a}_seed{s}') for s in seeds):.3f} |")


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}"


if __name__ == "__main__":
    main()
