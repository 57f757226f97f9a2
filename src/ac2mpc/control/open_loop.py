"""Open loop: a fixed pedal from a start time on, and steering driven to a fixed angle."""

from __future__ import annotations

from ac2mpc.errors import ParameterError, check_range
from ac2mpc.signals import Command, Measurement
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import CONTROL_PERIOD


class OpenLoop:
    """Constant throttle *or* brake pedal (each in [0, 1]) applied from ``start_s`` on;
    the steering angle is driven towards ``steer`` [rad] at the actuator's full rate."""

    name = "open-loop"

    def __init__(self, throttle: float = 0.0, brake: float = 0.0, steer: float = 0.0,
                 start_s: float = 0.0, max_steer_rate: float = STEERING.max_rate,
                 control_period: float = CONTROL_PERIOD) -> None:
        self.throttle = check_range("throttle", throttle, 0.0, 1.0)
        self.brake = check_range("brake", brake, 0.0, 1.0)
        if self.throttle > 0.0 and self.brake > 0.0:
            raise ParameterError(
                f"throttle = {throttle:g} and brake = {brake:g}: the command is one pedal, "
                "give at most one of them > 0")
        self.steer = check_range("steer", steer, -1.2, 1.2, unit="rad")
        self.start_s = check_range("start_s", start_s, 0.0, None, unit="s")
        self.max_steer_rate = max_steer_rate
        self.control_period = control_period

    def reset(self) -> None:
        pass

    def act(self, measurement: Measurement) -> Command:
        pedal = 0.0
        # Control steps fall every control period: start at the one nearest to start_s.
        if measurement.t >= self.start_s - 0.5 * self.control_period:
            pedal = self.throttle - self.brake
        rate = (self.steer - measurement.steer) / self.control_period
        rate = max(-self.max_steer_rate, min(self.max_steer_rate, rate))
        return Command(pedal, rate)
