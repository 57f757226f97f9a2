"""Single-wheel test rig: a rigid wheel under a dead load, driven at a fixed slip.

The standard terramechanics validation (Chrono's tyre test rig): the wheel's spin and the
carriage's speed are imposed so that the slip is fixed, the wheel is free to sink under its
vertical load, and once the run is steady the rig reports sinkage, drawbar pull, driving
torque and compaction resistance.

Slip: for ``slip >= 0`` (driving) ``slip = 1 - v / (omega r)``, the wheel's peripheral speed
``omega r`` is ``speed`` and the carriage moves at ``speed (1 - slip)``; for ``slip < 0``
(braking, skid) ``slip = omega r / v - 1``, the carriage moves at ``speed`` and the wheel turns
at ``speed (1 + slip) / r``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ac2mpc.errors import ParameterError, check_range
from ac2mpc.jit import kernel
from ac2mpc.soil.bekker import compaction_resistance, rolling_sinkage
from ac2mpc.soil.contact import (
    C,
    contact_buffers,
    pack_soil,
    scm_wheel_contact,
    tiles_per_wheel,
)
from ac2mpc.soil.grid import STATUS_GRID_FULL, SoilGrid
from ac2mpc.soil.params import SoilParams

G = 9.81
# Rig outputs recorded each step: sinkage, drawbar pull, driving torque, soil work, x.
R_SINK, R_PULL, R_TORQUE, R_WORK, R_X, R_FZ = range(6)
RIG_FIELDS = 6
MAX_RIG_SECONDS = 1000.0
"""[s] The longest run (distance / speed): the longest distance at the default 1 m/s, about
100 s of wall time."""


@dataclass(frozen=True)
class WheelTestResult:
    """Steady-state averages over the last part of the run."""

    terrain: str
    load_n: float
    slip: float
    carriage_speed_mps: float
    wheel_speed_radps: float
    sinkage_m: float
    """Depth of the wheel's lowest point below the initial surface."""
    drawbar_pull_n: float
    """Net horizontal soil force on the wheel, positive forward (pull available)."""
    driving_torque_nm: float
    """Torque the drive must apply to hold the wheel speed."""
    compaction_resistance_n: float | None
    """Work of the soil's normal forces per metre of travel (None when the carriage is at
    rest: slip 1)."""
    normal_force_n: float
    """Vertical soil force, to check equilibrium with the load."""
    bekker_rolling_sinkage_m: float
    """Bekker's closed form for this load (a slowly rolling wheel)."""
    bekker_compaction_resistance_n: float
    """Bekker's R_c at the measured sinkage."""
    distance_m: float
    sim_seconds: float

    def to_dict(self) -> dict[str, float | str | None]:
        return asdict(self)


@kernel
def _rig_run(keys, slots, data, meta, soil, spacing, radius, width, mass, load, v_carriage,
             omega, dt, n_steps, ramp_steps, y_c, rows, work, out, rec, state, start,
             step_tiles):
    """Integrate the rig from ``start``; ``state`` = [x, z, w, inv_b]; ``step_tiles``: the
    tiles a step may allocate (:func:`tiles_per_wheel`). Returns (status, k)."""
    for k in range(start, n_steps):
        free = min(data.shape[0] - meta[0], keys.shape[0] // 2 - meta[2])
        if free < step_tiles:
            return STATUS_GRID_FULL, k
        x = state[0]
        z = state[1]
        w = state[2]
        scm_wheel_contact(keys, slots, data, meta, soil, spacing, x, y_c, z, 1.0, 0.0, radius,
                          width, v_carriage, 0.0, w, omega, 0.0, dt, state[3], rows, work,
                          out, 0)
        if out[0, C.INV_B] > 0.0:
            state[3] = out[0, C.INV_B]
        f_load = load * min(1.0, (k + 1) / ramp_steps)
        f_net = out[0, C.FZ] - f_load
        kz = out[0, C.KZ]
        cz = out[0, C.CZ]
        dw = dt * (f_net - dt * kz * w) / (mass + dt * cz + dt * dt * kz)
        state[2] = w + dw
        state[1] = z + dt * state[2]
        state[0] = x + dt * v_carriage
        rec[k, R_SINK] = radius - z
        rec[k, R_PULL] = out[0, C.FL]
        rec[k, R_TORQUE] = -out[0, C.MA]
        rec[k, R_WORK] = out[0, C.WORK]
        rec[k, R_X] = x
        rec[k, R_FZ] = out[0, C.FZ]
    return 0, n_steps


def wheel_test(
    soil: SoilParams,
    load: float,
    slip: float,
    *,
    radius: float = 0.467,
    width: float = 0.254,
    speed: float = 1.0,
    distance: float = 6.0,
    spacing: float = 0.05,
    dt: float = 0.003,
    steady_fraction: float = 0.4,
    grid: SoilGrid | None = None,
) -> WheelTestResult:
    """Run the rig and average the last ``steady_fraction`` of the run.

    The load ramps up over the first 10% of the run so that the wheel is not dropped. With
    slip 1 the carriage stands still and the run lasts ``distance / speed`` seconds. Passing
    the ``grid`` of an earlier run drives over its ruts again (multi-pass).
    """
    if not isinstance(soil, SoilParams):
        raise ParameterError(f"the wheel rig needs a deformable soil, not {soil!r}")
    load = check_range("load", load, 0.0, 1e6, low_open=True, unit="N")
    slip = check_range("slip", slip, -1.0, 1.0)
    speed = check_range("speed", speed, 0.0, 30.0, low_open=True, unit="m/s")
    distance = check_range("distance", distance, 1.0, 1000.0, unit="m")
    check_range("steady_fraction", steady_fraction, 0.05, 0.9)
    if slip >= 0.0:
        v_wheel, v_carriage = speed, speed * (1.0 - slip)
    else:
        v_wheel, v_carriage = speed * (1.0 + slip), speed
    omega = v_wheel / radius
    seconds = distance / speed
    if seconds > MAX_RIG_SECONDS:
        raise ParameterError(f"distance / speed = {distance:g} m / {speed:g} m/s = "
                             f"{seconds:.4g} s of rig time; at most {MAX_RIG_SECONDS:g} s "
                             "(a shorter distance or a higher speed)")
    n_steps = int(math.ceil(seconds / dt))
    if grid is None:
        grid = SoilGrid(spacing)
    elif abs(grid.spacing - spacing) > 1e-12:
        raise ParameterError(f"grid spacing {grid.spacing:g} m differs from spacing {spacing:g} m")
    rows, work = contact_buffers(radius, width, spacing)
    out = np.zeros((1, C.SIZE))
    rec = np.zeros((n_steps, RIG_FIELDS))
    y_c = 0.5 * spacing * 0.37  # off the node lines, as a wheel on a vehicle would be
    state = np.array([0.0, radius, 0.0, 0.0])
    packed = pack_soil(soil)
    done = 0
    while done < n_steps:
        status, done = _rig_run(*grid.state_arrays(), packed, spacing, radius, width,
                                load / G, load, v_carriage, omega, dt, n_steps,
                                max(1, n_steps // 10), y_c, rows, work, out, rec, state, done,
                                tiles_per_wheel(radius, width, spacing))
        if status == STATUS_GRID_FULL:
            grid.grow()
    tail = rec[int(n_steps * (1.0 - steady_fraction)):]
    travelled = tail[-1, R_X] - tail[0, R_X]
    compaction = float(tail[:, R_WORK].sum() / travelled) if travelled > 1e-6 else None
    sinkage = float(tail[:, R_SINK].mean())
    deepest = float(np.max(rec[:, R_SINK]))
    if not deepest < radius:  # NaN too
        raise ParameterError(f"load = {load:g} N buries the wheel in {soil.name}: it sank past "
                             f"its axle (radius {radius:g} m), below which the contact model "
                             "does not hold; a lower load")
    return WheelTestResult(
        terrain=soil.name, load_n=load, slip=slip, carriage_speed_mps=v_carriage,
        wheel_speed_radps=omega, sinkage_m=sinkage,
        drawbar_pull_n=float(tail[:, R_PULL].mean()),
        driving_torque_nm=float(tail[:, R_TORQUE].mean()),
        compaction_resistance_n=compaction, normal_force_n=float(tail[:, R_FZ].mean()),
        bekker_rolling_sinkage_m=rolling_sinkage(soil, radius, width, load),
        bekker_compaction_resistance_n=compaction_resistance(soil, width, sinkage),
        distance_m=float(rec[-1, R_X]), sim_seconds=n_steps * dt)
