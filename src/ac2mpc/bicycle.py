"""The MPC's model: the kinematic bicycle (docs/method.md, The MPC), for CasADi and numpy.

State ``[s_x, s_y, phi, theta, v]`` (position [m], heading [rad], steering angle [rad],
speed [m/s]); control ``[a, omega]`` (normalised acceleration in [-1, 1], steering rate
[rad/s])::

    s_x' = v cos(phi + beta)     s_y' = v sin(phi + beta)
    phi' = v sin(beta) / L_r     theta' = omega      v' = ACCEL_GAIN * a
    beta = atan((L_r / L) tan theta)
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

NX = 5
NU = 2
STATE_NAMES = ("x", "y", "yaw", "steer", "speed")
CONTROL_NAMES = ("accel", "steer_rate")
ACCEL_GAIN = 5.0  # [m/s^2] per unit of normalised acceleration
WHEELBASE = 2.75  # [m]
REAR_AXLE = 1.75  # [m] from the rear axle to the reference point


def rhs_casadi(x, u, wheelbase: float = WHEELBASE, rear: float = REAR_AXLE):
    beta = ca.atan(rear / wheelbase * ca.tan(x[3]))
    return ca.vertcat(x[4] * ca.cos(x[2] + beta), x[4] * ca.sin(x[2] + beta),
                      x[4] * ca.sin(beta) / rear, u[1], ACCEL_GAIN * u[0])


def rk4_casadi(x, u, h: float, wheelbase: float = WHEELBASE, rear: float = REAR_AXLE):
    f = lambda xx: rhs_casadi(xx, u, wheelbase, rear)  # noqa: E731
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rhs_numpy(x: np.ndarray, u: np.ndarray, wheelbase: float = WHEELBASE,
              rear: float = REAR_AXLE) -> np.ndarray:
    beta = math.atan(rear / wheelbase * math.tan(x[3]))
    return np.array([x[4] * math.cos(x[2] + beta), x[4] * math.sin(x[2] + beta),
                     x[4] * math.sin(beta) / rear, u[1], ACCEL_GAIN * u[0]])


def lateral_accel(v, theta, wheelbase: float = WHEELBASE):
    """a_l = v^2 tan(theta) / L (works on numbers and CasADi expressions)."""
    tan = ca.tan if isinstance(theta, (ca.SX, ca.MX)) else math.tan
    return v**2 * tan(theta) / wheelbase
