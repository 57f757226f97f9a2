"""How much of a training run is compiled work, per run of the reproduction, and what that
bounds: the wall time a reproduction could reach if everything around the compiled parts
cost nothing.

    python benchmarks/compiled_share.py [--steps 6000] [--reproduction OUT]

Trains one run of each kind the default reproduction trains (``ac``, ``ac2mpc``,
``ac2mpc-of``, ``ac2mpc-both``; seed 0, the default recipe, ``--steps`` steps each, one
core) and times, inside it, the compiled parts: the plant's kernel
(``ac2mpc.vehicle.dynamics.advance``), the MPC's generated C and QP solver (every CasADi
function the MPC calls through ``Function.buffer``: condensing, QP, expansion) and the PPO
update (``LeanPPO.train``, the numba kernel). The rest is Python around them: the
environments' step outside those calls, the torch policy's calls in the rollouts and
validations, SB3's rollout bookkeeping, the callbacks, files. Numba helpers that take
microseconds (the path projection, the reference layout, the QP's bounds) count as the rest:
their call overhead is most of their cost.

With ``--reproduction OUT`` (a finished ``ac2mpc reproduce`` folder) it also reads the
single-core wall time of every training and evaluation run recorded there and prints the
reproduction's CPU time by kind, and the wall time on two workers that the compiled share
alone would take (each kind's CPU time times its measured compiled share; the evaluation
runs' share measured on one run of each learned controller's environment, here the
training's, as an approximation).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from ac2mpc.control import mpc as mpc_module  # noqa: E402
from ac2mpc.evaluation.runs import RUNS, train_job  # noqa: E402
from ac2mpc.vehicle import plant as plant_module  # noqa: E402

KINDS = ("ac", "ac2mpc", "ac2mpc-of", "ac2mpc-both")


class CompiledTimers:
    """Wraps the compiled calls (module docstring) for the rest of the process."""

    def __init__(self) -> None:
        from ac2mpc.agents.ppo import LeanPPO

        self.seconds: dict[str, float] = defaultdict(float)
        advance = plant_module.advance

        def timed_advance(*args):
            t0 = time.perf_counter()
            try:
                return advance(*args)
            finally:
                self.seconds["plant kernel"] += time.perf_counter() - t0

        plant_module.advance = timed_advance
        bind = mpc_module._bind

        def timed_bind(fn, args, results):
            buf, call = bind(fn, args, results)

            def timed_call():
                t0 = time.perf_counter()
                try:
                    return call()
                finally:
                    self.seconds["MPC's C and QP"] += time.perf_counter() - t0

            return buf, timed_call

        mpc_module._bind = timed_bind
        train = LeanPPO.train

        def timed_train(model):
            t0 = time.perf_counter()
            try:
                return train(model)
            finally:
                self.seconds["PPO update"] += time.perf_counter() - t0

        LeanPPO.train = timed_train


def measure(kind: str, steps: int, timers: CompiledTimers) -> dict[str, float]:
    """Seconds of a ``steps``-step training of ``kind``: the compiled parts and the wall."""
    timers.seconds.clear()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train_job(kind, 0, steps, str(Path(tmp) / kind))
        wall = time.perf_counter() - t0
    return {"wall": wall, **timers.seconds}


def reproduction_cpu(out: Path) -> tuple[dict[str, float], float, float]:
    """(single-core seconds of the training runs by kind and of all evaluation runs, the
    evaluation total, the reproduction's recorded wall time) from a finished reproduction."""
    train: dict[str, float] = defaultdict(float)
    for f in (out / "train").glob("*_seed*/training_summary.json"):
        kind = f.parent.name.rsplit("_seed", 1)[0]
        train[kind] += json.loads(f.read_text())["wall_seconds"]
    evaluation = sum(json.loads(f.read_text()).get("wall_seconds") or 0.0
                     for f in (out / "runs").glob("*/*.json"))
    wall = json.loads((out / "reproduce.json").read_text())["wall_seconds"]
    return dict(train), evaluation, wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--reproduction", default=None)
    args = ap.parse_args()
    timers = CompiledTimers()
    for kind in KINDS:  # compile and import everything once
        measure(kind, 600, timers)
    shares = {}
    print(f"training runs of {args.steps} steps (seed 0, default recipe, one core); seconds:")
    for kind in KINDS:
        m = measure(kind, args.steps, timers)
        compiled = sum(v for k, v in m.items() if k != "wall")
        shares[kind] = compiled / m["wall"]
        parts = ", ".join(f"{k} {v:.2f}" for k, v in m.items() if k != "wall")
        print(f"  {kind:12s} wall {m['wall']:6.2f}; {parts}; compiled {compiled:.2f} "
              f"({100 * shares[kind]:.0f}%), the rest {m['wall'] - compiled:.2f}")
    if args.reproduction is None:
        return
    train, evaluation, wall = reproduction_cpu(Path(args.reproduction))
    total = sum(train.values()) + evaluation
    floor = sum(train[k] * shares[k] for k in train if k in shares)
    # the evaluation runs: the learned controllers' environments, the training's share
    floor += evaluation * statistics.median(shares.values())
    print(f"reproduction {args.reproduction}: wall {wall / 60:.1f} min; single-core run time "
          f"{total:.0f} s (" + ", ".join(f"training {k} {v:.0f}" for k, v in train.items())
          + f", evaluation runs {evaluation:.0f}; imports, policy loading and files between "
          "runs not included)")
    print(f"  its compiled share: {floor:.0f} s, {floor / 2 / 60:.1f} min on two workers "
          "(the wall time if nothing but the compiled work cost anything)")


if __name__ == "__main__":
    if not set(KINDS) <= set(RUNS):
        raise SystemExit(f"run kinds {KINDS} are not all in ac2mpc.evaluation.runs.RUNS")
    main()
