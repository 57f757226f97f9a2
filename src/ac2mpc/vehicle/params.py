"""Parameters of the HMMWV-class 4WD vehicle (values from Chrono's HMMWV model).

Every record is frozen, carries SI units in its field docstrings and is validated at
construction. :meth:`VehicleParams.pack` turns the whole vehicle into the flat arrays the
numba kernel reads (layout ``P`` in :mod:`ac2mpc.vehicle.dynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ac2mpc.errors import ParameterError, check_range

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


@dataclass(frozen=True)
class ChassisParams:
    """The sprung mass and where the wheels sit (Chrono HMMWV_Chassis, HMMWV_VehicleFull)."""

    mass: float = 2086.52 + 4 * (5.813 + 23.965) / 2
    """Sprung mass [kg]: chassis plus the half of each wishbone that moves with it
    (total vehicle 2568 kg)."""
    roll_inertia: float = 1078.52
    """I_xx about the sprung centre of mass [kg m^2]."""
    pitch_inertia: float = 2955.66
    """I_yy [kg m^2]."""
    yaw_inertia: float = 3570.20
    """I_zz [kg m^2]; the wheels' share is added by the model."""
    front_axle: float = 1.5926
    """Front axle ahead of the sprung centre of mass [m] (52% of the sprung weight in front)."""
    rear_axle: float = 1.7094
    """Rear axle behind the sprung centre of mass [m]; wheelbase 3.302 m (spindles)."""
    track: float = 1.8194
    """Distance between left and right wheel centres [m]."""
    cg_above_axles: float = 0.348
    """Height of the sprung centre of mass above the wheel centres at static equilibrium [m]
    (Chrono's settled HMMWV: chassis COM 0.80 m above rigid ground)."""

    def __post_init__(self) -> None:
        for name in ("mass", "roll_inertia", "pitch_inertia", "yaw_inertia", "front_axle",
                     "rear_axle", "track", "cg_above_axles"):
            check_range(f"chassis.{name}", getattr(self, name), 0.0, None, low_open=True)

    @property
    def wheelbase(self) -> float:
        return self.front_axle + self.rear_axle


@dataclass(frozen=True)
class WheelParams:
    """A rigid wheel (Chrono HMMWV_RigidTire on HMMWV_Wheel) and its unsprung corner."""

    radius: float = 0.467
    """Radius of the rigid cylinder used on soil [m]."""
    width: float = 0.254
    """Width of the cylinder [m]."""
    spin_inertia: float = 6.69 + 0.6243 + 0.0735 + 0.4
    """Tyre, rim, spindle and axle shaft about the spin axis [kg m^2]."""
    unsprung_mass: float = 14.705 + 19.45 + 18.8 + 37.6 + (5.813 + 23.965) / 2
    """Mass moving vertically with the wheel centre [kg]: spindle, upright, rim, tyre, half arms."""

    def __post_init__(self) -> None:
        for name in ("radius", "width", "spin_inertia", "unsprung_mass"):
            check_range(f"wheel.{name}", getattr(self, name), 0.0, None, low_open=True)


@dataclass(frozen=True)
class SuspensionParams:
    """Per-corner spring-damper, as wheel-centre equivalents (docs/plant.md)."""

    front_stiffness: float = 180e3
    """Front wheel rate [N/m]."""
    rear_stiffness: float = 400e3
    """Rear wheel rate [N/m]."""
    front_damping_bump: float = 12522.0
    """Front damper in compression [N s/m] (Chrono midstroke)."""
    front_damping_rebound: float = 22460.0
    """Front damper in rebound [N s/m]."""
    rear_damping_bump: float = 14536.0
    """Rear damper in compression [N s/m]."""
    rear_damping_rebound: float = 35025.0
    """Rear damper in rebound [N s/m]."""
    travel: float = 0.15
    """Travel from static equilibrium to the bump stop, either way [m]."""
    stop_stiffness: float = 2e6
    """Bump-stop rate beyond the travel [N/m]."""

    def __post_init__(self) -> None:
        for name in ("front_stiffness", "rear_stiffness", "front_damping_bump",
                     "front_damping_rebound", "rear_damping_bump", "rear_damping_rebound",
                     "travel", "stop_stiffness"):
            check_range(f"suspension.{name}", getattr(self, name), 0.0, None, low_open=True)


def _chrono_engine_map() -> tuple[tuple[float, float], ...]:
    rpm_torque = (
        (-100, 300), (800, 382), (900, 490), (1000, 579), (1100, 650), (1200, 706),
        (1300, 746), (1400, 774), (1500, 789), (1600, 793), (1700, 788), (1800, 774),
        (1900, 754), (2000, 728), (2100, 697), (2200, 664), (2300, 628), (2400, 593),
        (2500, 558), (2700, -400),
    )
    return tuple((r * RPM, float(t)) for r, t in rpm_torque)


def _chrono_loss_map() -> tuple[tuple[float, float], ...]:
    rpm_torque = ((-50, 30), (0, 0), (50, -30), (1000, -50), (2000, -70), (3000, -90))
    return tuple((r * RPM, float(t)) for r, t in rpm_torque)


@dataclass(frozen=True)
class PowertrainParams:
    """Chrono's HMMWV shafts powertrain: engine map, torque converter, 3-speed automatic
    gearbox, 4WD driveline with open differentials, simple brakes."""

    engine_map: tuple[tuple[float, float], ...] = field(default_factory=_chrono_engine_map)
    """Full-throttle torque [N m] against crank speed [rad/s]; scaled by throttle."""
    loss_map: tuple[tuple[float, float], ...] = field(default_factory=_chrono_loss_map)
    """Friction torque [N m] against crank speed [rad/s], added at any throttle."""
    crank_inertia: float = 0.5
    """Inertia of the crank and torque-converter pump [kg m^2] (the shaft Chrono integrates)."""
    tc_capacity: tuple[tuple[float, float], ...] = (
        (0.0, 15.0), (0.25, 15.0), (0.5, 15.0), (0.75, 16.0), (0.9, 18.0), (1.0, 35.0))
    """Capacity factor K [rad/s/sqrt(N m)] against speed ratio; pump torque (w_in/K)^2."""
    tc_torque_ratio: tuple[tuple[float, float], ...] = (
        (0.0, 2.0), (0.25, 1.8), (0.5, 1.5), (0.75, 1.15), (1.0, 1.0))
    """Turbine/pump torque ratio against speed ratio."""
    gear_ratios: tuple[float, ...] = (0.2, 0.4, 0.8)
    """Forward gears, output/input speed."""
    upshift_rpm: float = 2500.0
    """Up-shift when the torque-converter output (gearbox input) exceeds this [rpm]."""
    downshift_rpm: float = 1200.0
    """Down-shift when it falls below this [rpm]."""
    shift_latency: float = 1.0
    """Minimum time between shifts [s]; no shift in the first second (Chrono)."""
    final_ratio: float = 0.2
    """Conical gear ratio front and rear, output/input speed."""
    turbine_inertia: float = 0.3
    """In-gear shaft [kg m^2]."""
    driveshaft_inertia: float = 0.5
    """Driveshaft [kg m^2]."""
    central_box_inertia: float = 0.6
    """Central differential box, turning with the driveshaft [kg m^2]."""
    axle_shaft_inertia: float = 0.5
    """Front and rear propeller shafts, each [kg m^2]."""
    axle_box_inertia: float = 0.6
    """Front and rear differential boxes, each [kg m^2]."""
    brake_torque: float = 4000.0
    """Brake torque per wheel at full pedal [N m]."""
    brake_speed_eps: float = 0.02
    """Wheel speed over which the brake torque builds up to its full value [rad/s]."""

    def __post_init__(self) -> None:
        for name in ("crank_inertia", "final_ratio", "turbine_inertia", "driveshaft_inertia",
                     "central_box_inertia", "axle_shaft_inertia", "axle_box_inertia",
                     "brake_torque", "brake_speed_eps", "upshift_rpm", "downshift_rpm"):
            check_range(f"powertrain.{name}", getattr(self, name), 0.0, None, low_open=True)
        check_range("powertrain.shift_latency", self.shift_latency, 0.0, None)
        if not self.gear_ratios or any(g <= 0 for g in self.gear_ratios):
            raise ParameterError(f"powertrain.gear_ratios = {self.gear_ratios} must be > 0")
        if self.downshift_rpm >= self.upshift_rpm:
            raise ParameterError(
                f"powertrain.downshift_rpm = {self.downshift_rpm:g} must be below "
                f"upshift_rpm = {self.upshift_rpm:g}")
        for name in ("engine_map", "loss_map", "tc_capacity", "tc_torque_ratio"):
            pts = getattr(self, name)
            xs = [p[0] for p in pts]
            if len(pts) < 2 or any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
                raise ParameterError(f"powertrain.{name} needs >= 2 points with increasing x")


@dataclass(frozen=True)
class TyreParams:
    """Slip-based tyre for rigid ground (TMeasy-shaped, from Chrono's HMMWV_TMeasyTire).

    Friction coefficients are load-independent and the peak longitudinal one equals the
    ground's friction (0.9 by default); the curve shapes (slips at peak and at sliding,
    sliding/peak ratios, slip stiffness per unit load) are Chrono's at nominal load.
    """

    radius: float = 0.4699
    """Unloaded radius [m]."""
    vertical_stiffness: float = 411121.0
    """[N/m]."""
    vertical_damping: float = 3931.7
    """[N s/m]."""
    rolling_resistance: float = 0.015
    """Rolling-resistance moment per unit load and radius [-]."""
    slip_stiffness_x: float = 152216.0 / 8562.8
    """Longitudinal slip stiffness per unit load [-]."""
    slip_peak_x: float = 0.10811
    """Longitudinal slip at peak force [-]."""
    slip_slide_x: float = 0.66667
    """Longitudinal slip where full sliding starts [-]."""
    slide_ratio_x: float = 3954.6 / 7703.5
    """Sliding/peak longitudinal force [-]."""
    slip_stiffness_y: float = 63376.0 / 8562.8
    """Lateral slip stiffness per unit load [-]."""
    peak_ratio_y: float = (6497.0 / 8562.8) / (7703.5 / 8562.8)
    """Peak lateral/peak longitudinal friction [-]."""
    slip_peak_y: float = 0.33167
    """Lateral slip at peak force [-]."""
    slip_slide_y: float = 1.0296
    """Lateral slip where full sliding starts [-]."""
    slide_ratio_y: float = 5846.0 / 6497.0
    """Sliding/peak lateral force [-]."""

    def __post_init__(self) -> None:
        for name in ("radius", "vertical_stiffness", "vertical_damping", "slip_stiffness_x",
                     "slip_peak_x", "slip_slide_x", "slide_ratio_x", "slip_stiffness_y",
                     "peak_ratio_y", "slip_peak_y", "slip_slide_y", "slide_ratio_y"):
            check_range(f"tyre.{name}", getattr(self, name), 0.0, None, low_open=True)
        check_range("tyre.rolling_resistance", self.rolling_resistance, 0.0, 0.5)
        if self.slip_slide_x <= self.slip_peak_x or self.slip_slide_y <= self.slip_peak_y:
            raise ParameterError("tyre: sliding slip must exceed the slip at peak force")


@dataclass(frozen=True)
class SteeringParams:
    """Steering actuator driven by a rate command (the MPC's limits)."""

    max_angle: float = 0.57
    """Road-wheel angle limit of the equivalent bicycle [rad]."""
    max_rate: float = 0.05
    """Steering rate limit [rad/s]."""

    def __post_init__(self) -> None:
        check_range("steering.max_angle", self.max_angle, 0.0, 1.2, low_open=True)
        check_range("steering.max_rate", self.max_rate, 0.0, None, low_open=True)


STEERING = SteeringParams()
"""The vehicle's steering limits: the home of 0.57 rad and 0.05 rad/s for every controller."""


@dataclass(frozen=True)
class VehicleParams:
    """The whole vehicle."""

    chassis: ChassisParams = field(default_factory=ChassisParams)
    wheel: WheelParams = field(default_factory=WheelParams)
    suspension: SuspensionParams = field(default_factory=SuspensionParams)
    powertrain: PowertrainParams = field(default_factory=PowertrainParams)
    tyre: TyreParams = field(default_factory=TyreParams)
    steering: SteeringParams = field(default_factory=SteeringParams)

    @property
    def total_mass(self) -> float:
        return self.chassis.mass + 4.0 * self.wheel.unsprung_mass

    def corner_positions(self) -> np.ndarray:
        """(x, y) of the wheel centres FL, FR, RL, RR relative to the sprung COM [m]."""
        a, b, t = self.chassis.front_axle, self.chassis.rear_axle, self.chassis.track / 2
        return np.array([[a, t], [a, -t], [-b, t], [-b, -t]])

    def static_corner_loads(self) -> np.ndarray:
        """Sprung weight carried by each suspension at rest on level ground [N]."""
        c = self.chassis
        w = c.mass * 9.81
        front = w * c.rear_axle / c.wheelbase / 2
        rear = w * c.front_axle / c.wheelbase / 2
        return np.array([front, front, rear, rear])
