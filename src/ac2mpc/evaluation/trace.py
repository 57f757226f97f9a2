"""A run's trace: one row per control step, and the summary figures of the run."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ac2mpc.errors import ParameterError
from ac2mpc.files import write_atomic
from ac2mpc.signals import Command, Measurement
from ac2mpc.vehicle.plant import WHEELS, Internals

BASE_COLUMNS = ["t_s", "x_m", "y_m", "yaw_rad", "speed_mps", "accel_mps2", "command",
                "steer_rad", "steer_rate_radps"]
WHEEL_COLUMNS = [f"{q}_{w}{u}" for q, u in (("sinkage", "_m"), ("node_sinkage", "_m"),
                                            ("slip", ""), ("normal_force", "_n"))
                 for w in WHEELS]
POWERTRAIN_COLUMNS = ["engine_rpm", "engine_torque_nm", "tc_out_rpm", "gear", "pitch_deg",
                      "roll_deg", "chassis_z_m"]
GROUND_COLUMNS = ["ground_height_m", "grade_percent"]
TEXT_COLUMNS = ["soil_front", "soil_rear"]
"""Names of the ground under each axle: text, the last columns of a trace file."""


@dataclass
class Trace:
    """Rows of floats with named columns; extra columns (e.g. references) may be added."""

    extra_columns: list[str] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)
    texts: list[tuple[str, str]] = field(default_factory=list)
    """Per row: the soil names under the front and rear axles."""

    @property
    def columns(self) -> list[str]:
        """The numeric columns (:data:`TEXT_COLUMNS` follow them in the file)."""
        return (BASE_COLUMNS + self.extra_columns + WHEEL_COLUMNS + POWERTRAIN_COLUMNS
                + GROUND_COLUMNS)

    def record(self, m: Measurement, command: Command, internals: Internals,
               extra: list[float] | None = None) -> None:
        it = internals
        row = [m.t, m.x, m.y, m.yaw, m.speed, m.accel, command.pedal, m.steer,
               command.steer_rate]
        row += list(extra or [])
        row += [*it.sinkage, *it.node_sinkage, *it.slip, *it.normal_force]
        row += [it.engine_rpm, it.engine_torque, it.tc_out_rpm, float(it.gear),
                it.pitch_noseup_deg, it.roll_deg, it.chassis_z, it.ground_height,
                it.grade_percent]
        self.rows.append(row)
        self.texts.append((it.soil_front, it.soil_rear))

    def soils_crossed(self) -> list[str]:
        """The grounds under the front axle, in the order the run met them."""
        out: list[str] = []
        for front, _ in self.texts:
            if not out or out[-1] != front:
                out.append(front)
        return out

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=float).reshape(-1, len(self.columns))

    def column(self, name: str) -> np.ndarray:
        return self.array()[:, self.columns.index(name)]

    def write_csv(self, path: str | Path) -> Path:
        def write(fh) -> None:
            w = csv.writer(fh)
            w.writerow(self.columns + TEXT_COLUMNS)
            for r, t in zip(self.rows, self.texts, strict=True):
                w.writerow([int(x) if c == "gear" else f"{x:.6g}"
                            for c, x in zip(self.columns, r, strict=True)] + list(t))

        return write_atomic(path, write)


def read_trace_csv(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a trace file: numbers as float arrays, the soil names as str arrays."""
    with Path(path).open() as fh:
        rows = list(csv.reader(fh))
    try:
        if len(rows) < 2 or any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("no data rows" if len(rows) < 2 else "rows of unequal length")
        header = rows[0]
        body = np.array(rows[1:], dtype=object)
        return {c: body[:, i].astype(str if c in TEXT_COLUMNS else float)
                for i, c in enumerate(header)}
    except ValueError as exc:  # damaged outside ac2mpc: its writes are atomic
        raise ParameterError(f"trace {str(path)!r} is corrupt ({exc}); remove it and its "
                             ".json to run it again") from None


def path_length(x: np.ndarray, y: np.ndarray) -> float:
    """[m] Length of the (x, y) track: an odometer of the travel in the plane, back and
    forth both counted (a vehicle rocking at a slope's foot adds up), the surface's rise on
    a course's grades not (x is horizontal there)."""
    return float(np.sum(np.hypot(np.diff(x), np.diff(y)))) if len(x) > 1 else 0.0


def plant_summary(trace: Trace, internals: Internals, sim_seconds: float,
                  wall_seconds: float) -> dict[str, object]:
    """The figures the plant issue asks of every simulation."""
    a = trace.array()
    speed = a[:, trace.columns.index("speed_mps")]
    x = a[:, trace.columns.index("x_m")]
    y = a[:, trace.columns.index("y_m")]
    return {
        "final_speed_mps": float(speed[-1]) if len(speed) else 0.0,
        "mean_speed_mps": float(speed.mean()) if len(speed) else 0.0,
        "distance_m": path_length(x, y),
        "wheel_sinkage_m": [float(s) for s in internals.sinkage],
        "wheel_normal_force_n": [float(f) for f in internals.normal_force],
        "final_gear": int(internals.gear),
        "soils_crossed": trace.soils_crossed(),
        "sim_seconds": float(sim_seconds),
        "wall_seconds": float(wall_seconds),
        "real_time_factor": float(sim_seconds / wall_seconds) if wall_seconds > 0 else math.inf,
    }
