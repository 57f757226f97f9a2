"""The MPC's own model as a plant (the paper's case C1): the kinematic bicycle integrated
with RK4 at the plant step, behind the same interface as :class:`~ac2mpc.vehicle.plant.Plant`.

The normalised command is the bicycle's acceleration input (1.0 = 5 m/s^2, braking included);
the speed cannot become negative; steering rate and angle saturate at the MPC's limits.
``accel_bias`` adds a constant acceleration [m/s^2] the model does not have (a negative one
is a known constant resistance), and ``steer_gain`` k makes the vehicle turn as the model
would with ``atan(k tan(theta))`` (k < 1: understeer): the tests of the offset-free MPC.
"""

from __future__ import annotations

import math

import numpy as np

from ac2mpc.bicycle import ACCEL_GAIN, REAR_AXLE, WHEELBASE, rhs_numpy
from ac2mpc.errors import DivergenceError, check_range, check_seed
from ac2mpc.signals import Measurement
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import PLANT_DT, SUBSTEPS, Internals, check_pedals


class KinematicPlant:
    """Kinematic bicycle plant (no soil, no powertrain)."""

    rigid = True

    def __init__(self, seed: int = 0, *, dt: float = PLANT_DT, substeps: int = SUBSTEPS,
                 wheelbase: float = WHEELBASE, rear: float = REAR_AXLE,
                 max_steer: float = STEERING.max_angle,
                 max_steer_rate: float = STEERING.max_rate, accel_bias: float = 0.0,
                 steer_gain: float = 1.0) -> None:
        self.seed = check_seed("seed", seed)
        self.accel_bias = check_range("accel_bias", accel_bias, -ACCEL_GAIN, ACCEL_GAIN,
                                      unit="m/s^2")
        self.steer_gain = check_range("steer_gain", steer_gain, 0.0, 10.0, low_open=True)
        self.dt, self.substeps = dt, substeps
        self.wheelbase, self.rear = wheelbase, rear
        self.max_steer, self.max_steer_rate = max_steer, max_steer_rate
        self.name = "kinematic"
        self.reset()

    @property
    def control_period(self) -> float:
        return self.dt * self.substeps

    @property
    def time(self) -> float:
        return self.t

    def reset(self) -> Measurement:
        self.x = np.zeros(5)
        self.t = 0.0
        self._accel = 0.0
        return self.measurement()

    def step(self, command: float, steer_rate: float = 0.0) -> Measurement:
        command = float(command)
        steer_rate = float(steer_rate)
        if not (-1.0 <= command <= 1.0 and math.isfinite(steer_rate)):
            check_pedals(command, steer_rate)
        u = np.array([command, max(-self.max_steer_rate, min(self.max_steer_rate, steer_rate))])
        v0 = self.x[4]
        h = self.dt
        for _ in range(self.substeps):
            x = self.x
            k1 = self._rhs(x, u)
            k2 = self._rhs(x + h / 2 * k1, u)
            k3 = self._rhs(x + h / 2 * k2, u)
            k4 = self._rhs(x + h * k3, u)
            self.x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            self.x[3] = max(-self.max_steer, min(self.max_steer, self.x[3]))
            self.x[4] = max(self.x[4], 0.0)
            self.t += h
        if not np.all(np.isfinite(self.x)):
            raise DivergenceError(f"kinematic plant state non-finite at t = {self.t:.3f} s",
                                  self.t)
        self._accel = (self.x[4] - v0) / self.control_period
        return self.measurement()

    def _effective(self, x: np.ndarray) -> np.ndarray:
        if self.steer_gain == 1.0:
            return x
        e = x.copy()
        e[3] = math.atan(self.steer_gain * math.tan(x[3]))
        return e

    def _rhs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        dx = rhs_numpy(self._effective(x), u, self.wheelbase, self.rear)
        dx[4] += self.accel_bias
        return dx

    def measurement(self) -> Measurement:
        x = self.x
        beta = math.atan(self.rear / self.wheelbase * math.tan(self._effective(x)[3]))
        return Measurement(self.t, float(x[0]), float(x[1]), float(x[2]), float(x[4]),
                           float(x[4] * math.sin(beta) / self.rear), float(x[3]), self._accel)

    def internals(self) -> Internals:
        z4 = (0.0, 0.0, 0.0, 0.0)
        return Internals(sinkage=z4, node_sinkage=z4, slip=z4, normal_force=z4, traction=z4,
                         wheel_torque=z4, wheel_speed=z4, engine_rpm=0.0, engine_torque=0.0,
                         tc_out_rpm=0.0, turbine_torque=0.0, gear=0, chassis_z=0.0,
                         pitch_noseup_deg=0.0, roll_deg=0.0, lateral_speed=0.0, nodes_touched=0,
                         soil_front="none", soil_rear="none")


__all__ = ["ACCEL_GAIN", "KinematicPlant"]
