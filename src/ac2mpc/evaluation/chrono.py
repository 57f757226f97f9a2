"""Comparison of the plant with Project Chrono's HMMWV runs (the reference data).

Each reference run is repeated on the plant in its default configuration: at rest, wheels
2 cm above the surface, throttle stepped at 0.5 s, 20 s. The figures compared are the
forward speed at 5, 10 and 20 s, the final gear, and the front and rear rolling sinkage at
the end (``sink_geom``: depth of the wheel's lowest point below the initial surface).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ac2mpc.control.open_loop import OpenLoop
from ac2mpc.evaluation.rollout import rollout
from ac2mpc.soil.params import PRESETS, RigidGround, Terrain
from ac2mpc.vehicle.plant import Plant

#: Throttle runs the plant is validated on (the rigid ones at Chrono's 1 ms step).
THROTTLE_RUNS: dict[str, tuple[str, float]] = {
    f"{prefix}_throttle{th}{suffix}.csv": (terrain, float(th))
    for prefix, terrain, suffix in (("scm_T1", "terrain-1", ""), ("scm_T2", "terrain-2", ""),
                                    ("rigid", "rigid", "_dt1e-3"))
    for th in ("0.3", "0.6", "1.0")
}
TIMES = (5.0, 10.0, 20.0)


@dataclass(frozen=True)
class Comparison:
    run: str
    terrain: str
    throttle: float
    speed: tuple[float, float, float]
    speed_ref: tuple[float, float, float]
    gear: int
    gear_ref: int
    sinkage_front: float
    sinkage_front_ref: float
    sinkage_rear: float
    sinkage_rear_ref: float
    move_time: float
    """Seconds from the throttle step until the speed first exceeds 0.1 m/s."""
    move_time_ref: float

    def speed_errors(self) -> list[float]:
        return [abs(a / b - 1.0) for a, b in zip(self.speed, self.speed_ref, strict=True)]


def terrain_of(name: str) -> Terrain:
    return RigidGround() if name == "rigid" else PRESETS[name]


def move_time(t: np.ndarray, speed: np.ndarray, start: float, threshold: float = 0.1) -> float:
    moving = np.nonzero((t > start) & (speed > threshold))[0]
    return float(t[moving[0]] - start) if len(moving) else float("nan")


def read_reference(folder: Path, run: str) -> dict[str, np.ndarray]:
    with (folder / run).open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def compare_run(folder: str | Path, run: str, throttle_at: float = 0.5) -> Comparison:
    """Repeat Chrono's run ``run`` (a file of ``folder``, one of :data:`THROTTLE_RUNS`) on the
    plant: the open-loop throttle stepped at ``throttle_at`` [s] for 20 s, from the default
    start (module docstring); ours against Chrono's figures from ``runs_summary.csv`` and
    the run's own trace (the start lag)."""
    folder = Path(folder)
    terrain_name, throttle = THROTTLE_RUNS[run]
    with (folder / "runs_summary.csv").open() as fh:
        summary = {r["file"]: r for r in csv.DictReader(fh)}[run]
    ref = read_reference(folder, run)
    plant = Plant(terrain_of(terrain_name))
    result = rollout(plant, OpenLoop(throttle=throttle, start_s=throttle_at), TIMES[-1])
    t = result.trace.column("t_s")
    v = result.trace.column("speed_mps")
    speeds = tuple(float(np.interp(T, t, v)) for T in TIMES)
    sink = result.internals.sinkage
    return Comparison(
        run=run, terrain=terrain_name, throttle=throttle,
        speed=speeds,  # type: ignore[arg-type]
        speed_ref=tuple(float(summary[f"v_{int(T)}s"]) for T in TIMES),  # type: ignore[arg-type]
        gear=result.internals.gear, gear_ref=int(summary["gear_end"]),
        sinkage_front=float(np.mean(sink[:2])),
        sinkage_front_ref=float(summary["sink_geom_front_end"]),
        sinkage_rear=float(np.mean(sink[2:])),
        sinkage_rear_ref=float(summary["sink_geom_rear_end"]),
        move_time=move_time(t, v, throttle_at),
        move_time_ref=move_time(ref["t"], ref["speed_fwd"], throttle_at),
    )
