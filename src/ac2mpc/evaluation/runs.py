"""The unit jobs of a reproduction or evaluation — each writes its own result files
atomically and is skipped when they exist, so an interrupted run loses nothing finished.

Jobs are top-level functions of plain arguments, so that a process pool or Ray can run them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ac2mpc.agents.training import (
    FINAL_POLICY,
    UNDERTRAINED_POLICY,
    TrainConfig,
    mpc_reference_error,
    train,
)
from ac2mpc.control.mpc import MPCController
from ac2mpc.control.reference import ReferencePath
from ac2mpc.envs.rewards import RewardWeights
from ac2mpc.errors import DivergenceError, ParameterError
from ac2mpc.evaluation.simulation import (
    SimulationSetup,
    ends_passed,
    make_controller,
    make_plant,
    run_tracking,
    shortfall_summary,
)
from ac2mpc.files import write_json
from ac2mpc.scenarios import constant_profile, resolve_path, resolve_profile
from ac2mpc.soil.params import PRESETS, RigidGround, resolve_terrain

BASE_SUFFIX = {"mpc": "", "offset-free-mpc": "-of", "pid": "-pid"}
COMPENSATE_SUFFIX = {"throttle": "", "both": "-both", "steering": "-steering"}
RUNS = {"ac": ("ac", "mpc", "throttle"),
        **{f"ac2mpc{BASE_SUFFIX[base]}{COMPENSATE_SUFFIX[what]}": ("ac2mpc", base, what)
           for what in COMPENSATE_SUFFIX for base in BASE_SUFFIX}}
"""Training runs by name: (agent, base controller, what it compensates), one for every
base and mode ``train`` accepts (``ac2mpc-of``: on the offset-free MPC, ``-pid``: on the
PID, ``-both`` / ``-steering``: compensating the steering too / only). A reproduction
trains :data:`REPRODUCED_RUNS`; ``evaluate`` finds any of them."""
REPRODUCED_RUNS = ("ac2mpc", "ac", "ac2mpc-of", "ac2mpc-both")
CONTROLLER_POLICY = {"ac": ("ac", FINAL_POLICY), "ac2mpc": ("ac2mpc", FINAL_POLICY),
                     "u-ac": ("ac", UNDERTRAINED_POLICY),
                     "u-ac2mpc": ("ac2mpc", UNDERTRAINED_POLICY),
                     **{run: (run, FINAL_POLICY) for run in RUNS if run not in ("ac", "ac2mpc")}}
"""Which training run and which of its files each learned row runs (u-: the policy at 2,000
steps)."""
LEARNED = tuple(CONTROLLER_POLICY)
BASELINES = ("mpc", "offset-free-mpc", "pid")
EVALUATED = (*BASELINES, *LEARNED)
"""The rows of a reproduction or evaluation."""
REPRODUCED = (*BASELINES, *(c for c in LEARNED if CONTROLLER_POLICY[c][0] in REPRODUCED_RUNS))


def run_name(agent: str, base: str | None, compensate: str = "throttle") -> str:
    """The training run's name of a policy trained for ``agent`` on ``base``."""
    for name, (a, b, c) in RUNS.items():
        if a == agent and (agent == "ac" or (b == base and c == compensate)):
            return name
    raise ParameterError(f"a policy of agent {agent!r} on base {base!r} compensating "
                         f"{compensate!r}: no run of this version has these")


def base_controller(name: str) -> str:
    """The simulation controller that runs a row (a learned row: its agent)."""
    if name in CONTROLLER_POLICY:
        return RUNS[CONTROLLER_POLICY[name][0]][0]
    return name


TURN_IN_S = 10.0
"""[s] The lateral metrics start here: the S-curves' first turn-in and the start-up are
behind (the vehicle is at speed and on the curve)."""


def train_job(run: str, seed: int, steps: int, out: str, terrain: str = "terrain-1",
              recipe: str = "robust", overrides: dict | None = None) -> dict:
    """Train one run of :data:`RUNS` (or an agent, on the MPC); ``overrides`` are further
    :class:`TrainConfig` fields (experiments)."""
    agent, base, compensate = RUNS[run]
    overrides = dict(overrides or {})
    if isinstance(overrides.get("reward_weights"), dict):
        overrides["reward_weights"] = RewardWeights(**overrides["reward_weights"])
    r = train(TrainConfig(agent, steps, seed=seed, terrain=terrain, recipe=recipe, base=base,
                          compensate=compensate, **overrides), out)
    return {"agent": run, "seed": seed, "recipe": recipe, "steps": r.steps,
            "episodes": r.episodes, "wall_seconds": r.wall_seconds, **r.health}


def yardstick_job(out_json: str, terrain: str = "terrain-1") -> dict:
    """The MPC's speed RMS error on the training references (the data-efficiency yardstick
    of :func:`ac2mpc.agents.training.steps_below`), written to ``out_json``."""
    out = Path(out_json)
    if out.exists():
        return json.loads(out.read_text())

    record = {"mpc_training_error_mps": mpc_reference_error(TrainConfig("ac2mpc", 1,
                                                                        terrain=terrain))}
    write_json(out, record)
    return record


def run_done(out_json: Path) -> bool:
    """Whether an evaluation run (``eval_job``, ``motivating_job``) is done: its metrics
    and its trace are both written (the figures read the trace), the metrics readable (a
    file damaged outside ac2mpc, whose writes are atomic, is run again)."""
    if not (out_json.exists() and out_json.with_suffix(".csv").exists()):
        return False
    try:
        return isinstance(json.loads(out_json.read_text()), dict)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return False


def lateral_metrics(trace) -> dict[str, float]:
    """A run's lateral tracking: RMS and peak lateral error after the turn-in (from
    ``TURN_IN_S`` on; NaN for a shorter run) and the steering-rate command's RMS over the
    run."""
    lateral = trace.column("lateral_error_m")[trace.column("t_s") >= TURN_IN_S]
    return {"lateral_rms_after_m": float(np.sqrt(np.mean(lateral ** 2))) if len(lateral)
            else math.nan,
            "lateral_max_after_m": float(np.max(np.abs(lateral))) if len(lateral)
            else math.nan,
            "steer_rate_rms_radps": float(np.sqrt(np.mean(
                trace.column("steer_rate_radps") ** 2)))}


def eval_job(scenario: str, controller: str, seed: int, terrain: str, profile: str,
             path: str, seconds: float, policy: str | None, out_json: str) -> dict[str, Any]:
    """Run one controller on one scenario; write ``out_json`` (metrics) and a trace CSV.
    A run with both files is not run again (the figures read the trace)."""
    out = Path(out_json)
    if run_done(out):
        return json.loads(out.read_text())

    setup = SimulationSetup(base_controller(controller), "vehicle", resolve_terrain(terrain),
                            resolve_profile(profile), resolve_path(path), seconds, seed=seed,
                            policy=policy)
    plant = make_plant("vehicle", setup.terrain, seed)
    try:
        result, metrics = run_tracking(plant, make_controller(setup, plant.control_period),
                                       setup)
    except DivergenceError as exc:  # which run, for a job among many
        raise DivergenceError(f"{controller} (seed {seed}) on scenario {scenario}: {exc}",
                              exc.time_s) from None
    result.trace.write_csv(out.with_suffix(".csv"))
    record = {"scenario": scenario, "controller": controller, "seed": seed,
              "v_rms_error_mps": metrics["v_rms_error_mps"],
              "jerk_rms_mps3": metrics["jerk_rms_mps3"],
              "max_lateral_error_m": metrics["max_lateral_error_m"],
              **lateral_metrics(result.trace),
              "mpc_fallbacks": int(metrics.get("mpc_fallbacks") or 0),
              "full_throttle_short_s":
                  shortfall_summary(result.trace)["full_throttle_short_s"],
              **ends_passed(setup.path, setup.profile, result.trace),
              "wall_seconds": result.wall_seconds}
    record = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
              for k, v in record.items()}
    write_json(out, record)
    return record


def motivating_job(case: str, seconds: float, out_json: str) -> dict[str, Any]:
    """C1 (MPC on its own model), C2 (vehicle, rigid ground), C3 (vehicle, terrain-1), all at
    the A scenarios' constant speed on the straight path (done: both files written)."""
    out = Path(out_json)
    if run_done(out):
        return json.loads(out.read_text())

    plant_kind, terrain = {"C1": ("kinematic", RigidGround()), "C2": ("vehicle", RigidGround()),
                           "C3": ("vehicle", PRESETS["terrain-1"])}[case]
    setup = SimulationSetup("mpc", plant_kind, terrain, constant_profile(),
                            ReferencePath.straight(), seconds)
    plant = make_plant(plant_kind, terrain, 0)
    ctl = MPCController(setup.path, setup.profile, control_period=plant.control_period)
    result, metrics = run_tracking(plant, ctl, setup)
    result.trace.write_csv(out.with_suffix(".csv"))
    record = {"case": case, "plant": plant_kind, "terrain": terrain.name,
              "v_rms_error_mps": metrics["v_rms_error_mps"],
              "jerk_rms_mps3": metrics["jerk_rms_mps3"],
              "mpc_fallbacks": int(metrics["mpc_fallbacks"])}
    write_json(out, record)
    return record
