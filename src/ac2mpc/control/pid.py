"""Baselines under the controller interface: a PID speed controller with anti-windup and
the proportional steering controller (also the standalone agent's steering)."""

from __future__ import annotations

import math

from ac2mpc.bicycle import WHEELBASE
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.errors import check_range
from ac2mpc.signals import Command
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import CONTROL_PERIOD


class ProportionalSteering:
    """Steering angle proportional to the path errors, plus the path's curvature.

    Target ``theta = atan(L kappa) - k_e e - k_psi psi_e`` (lateral error e [m], left
    positive; heading error psi_e [rad]), reached through the rate command
    ``(theta - theta_measured) / tau`` saturated at ``max_rate``. With the bicycle's
    lateral dynamics ``e' = v psi_e``, ``psi_e' = v theta / L - v kappa`` the loop's
    characteristic polynomial is ``s^3 + s^2/tau + (k_psi v / (L tau)) s + k_e v^2 / (L tau)``;
    the defaults (k_e = 0.02 rad/m, k_psi = 0.44, tau = 0.5 s) put its poles near
    -1.2 and -0.4 +/- 0.0j 1/s at 3.5 m/s and keep it stable (k_psi > tau k_e v) up to
    20 m/s — gentle enough for a steering rate limited to 0.05 rad/s.
    """

    def __init__(self, path: ReferencePath, lateral_gain: float = 0.02, heading_gain: float = 0.44,
                 time_constant: float = 0.5, max_angle: float = STEERING.max_angle,
                 max_rate: float = STEERING.max_rate,
                 wheelbase: float = WHEELBASE) -> None:
        self.path = path
        self.lateral_gain = check_range("lateral_gain", lateral_gain, 0.0, None, unit="rad/m")
        self.heading_gain = check_range("heading_gain", heading_gain, 0.0, None)
        self.time_constant = check_range("time_constant", time_constant, 0.0, None,
                                         low_open=True, unit="s")
        self.max_angle, self.max_rate, self.wheelbase = max_angle, max_rate, wheelbase
        self.reset()

    def reset(self) -> None:
        self.s: float | None = None
        self.lateral_error = 0.0

    def __call__(self, m) -> float:
        """Steering-rate command [rad/s] for the measurement ``m``."""
        self.s, self.lateral_error = self.path.project(m.x, m.y, self.s)
        _, _, heading, curv = self.path.point(self.s)
        heading_error = math.remainder(m.yaw - heading, 2 * math.pi)
        target = (math.atan(self.wheelbase * curv) - self.lateral_gain * self.lateral_error
                  - self.heading_gain * heading_error)
        target = max(-self.max_angle, min(self.max_angle, target))
        rate = (target - m.steer) / self.time_constant
        return max(-self.max_rate, min(self.max_rate, rate))


class PIDSpeed:
    """PID on the speed error with conditional-integration anti-windup.

    The integral stops growing while the output is saturated in the direction the error
    pushes it; the derivative acts on the measured speed (no kick when the reference jumps).
    """

    def __init__(self, kp: float = 0.5, ki: float = 0.2, kd: float = 0.0,
                 dt: float = CONTROL_PERIOD) -> None:
        self.kp = check_range("kp", kp, 0.0, None)
        self.ki = check_range("ki", ki, 0.0, None)
        self.kd = check_range("kd", kd, 0.0, None)
        self.dt = check_range("dt", dt, 0.0, None, low_open=True, unit="s")
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self._last_speed: float | None = None

    def __call__(self, v_ref: float, speed: float) -> float:
        error = v_ref - speed
        deriv = 0.0 if self._last_speed is None else -(speed - self._last_speed) / self.dt
        self._last_speed = speed
        unsat = self.kp * error + self.ki * (self.integral + error * self.dt) + self.kd * deriv
        out = max(-1.0, min(1.0, unsat))
        if out == unsat or (unsat > 1.0 and error < 0.0) or (unsat < -1.0 and error > 0.0):
            self.integral += error * self.dt
        return max(-1.0, min(1.0, self.kp * error + self.ki * self.integral + self.kd * deriv))


class PIDController:
    """PID speed tracking of the position-based profile plus proportional steering."""

    name = "pid"

    def __init__(self, path: ReferencePath, profile: SpeedProfile, speed: PIDSpeed | None = None,
                 steering: ProportionalSteering | None = None) -> None:
        self.path, self.profile = path, profile
        self.speed = speed or PIDSpeed()
        self.steering = steering or ProportionalSteering(path)

    stats = None
    """No solver statistics (the MPCs have them)."""

    def reset(self) -> None:
        self.speed.reset()
        self.steering.reset()

    def set_profile(self, profile: SpeedProfile) -> None:
        """Follow another speed profile from the next reset on."""
        self.profile = profile

    def set_path(self, path: ReferencePath) -> None:
        """Follow another path from the next reset on."""
        self.path = self.steering.path = path

    def act(self, m) -> Command:
        rate = self.steering(m)
        v_ref = self.profile(self.steering.s)
        return Command(self.speed(v_ref, m.speed), rate)

    def applied(self, pedal: float) -> None:
        """The throttle the plant got this step (the base's own plus a compensator's): the
        PID's anti-windup acts on its own output, so it does not use it."""
