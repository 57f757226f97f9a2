"""Closed-loop runs: a controller driving a plant for a given time."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from ac2mpc.control.reference import PathTracker, ReferencePath, SpeedProfile
from ac2mpc.errors import check_range
from ac2mpc.evaluation.trace import Trace
from ac2mpc.signals import Controller, Measurement
from ac2mpc.soil.params import PRESETS, RigidGround
from ac2mpc.vehicle.plant import Internals, Plant


@dataclass
class RolloutResult:
    trace: Trace
    internals: Internals
    sim_seconds: float
    wall_seconds: float
    """Wall time of the control loop alone (no start-up, no compilation)."""


def warm_up() -> None:
    """Load (or compile) the plant kernels and the path tracker's, so that timed loops
    measure only simulation (the tracker runs in every loop; an open-loop run has no
    controller that would have loaded it: on a fresh kernel cache its compilation, seconds,
    was timed as the run's)."""
    for terrain in (RigidGround(), PRESETS["terrain-1"], PRESETS["terrain-2"]):
        plant = Plant(terrain)
        plant.step(0.1)
    PathTracker(ReferencePath.straight(), SpeedProfile.constant(1.0))(plant.measurement())


def rollout(
    plant: Plant,
    controller: Controller,
    duration: float,
    extra: Callable[[Measurement], list[float]] | None = None,
    extra_columns: list[str] | None = None,
) -> RolloutResult:
    """Reset both, then run ``duration`` seconds of control steps, recording every step.

    ``extra(measurement)`` adds columns (``extra_columns``) to each row.
    """
    check_range("duration", duration, 0.0, 86400.0, low_open=True, unit="s")
    steps = max(1, int(round(duration / plant.control_period)))
    trace = Trace(extra_columns=list(extra_columns or []))
    m = plant.reset()
    controller.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        cmd = controller.act(m)
        m = plant.step(cmd.pedal, cmd.steer_rate)
        trace.record(m, cmd, plant.internals(), extra(m) if extra else None)
    wall = time.perf_counter() - t0
    return RolloutResult(trace, plant.internals(), plant.time, wall)
