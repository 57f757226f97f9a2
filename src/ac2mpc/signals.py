"""The signals between the plant and its controllers, below both.

The plant emits a :class:`Measurement` at the end of each control step; a controller
(:class:`Controller`: open loop, MPC, PID, AC, AC2MPC) answers with a :class:`Command`,
which the plant holds for the next control step. Neither side knows the other's internals.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol


class Measurement(NamedTuple):
    """What a controller may use, at the end of a control step."""

    t: float
    """Simulated time [s]."""
    x: float
    """Position of the vehicle reference point (sprung centre of mass) [m]."""
    y: float
    yaw: float
    """Heading [rad]."""
    speed: float
    """Forward speed [m/s]."""
    yaw_rate: float
    """[rad/s]."""
    steer: float
    """Steering angle of the equivalent bicycle [rad]."""
    accel: float
    """Longitudinal acceleration, mean over the last control step [m/s^2]."""


class Command(NamedTuple):
    """What a controller sends to the plant for one control step."""

    pedal: float
    """Normalised longitudinal command in [-1, 1]: throttle when positive, brake when negative."""
    steer_rate: float = 0.0
    """Steering rate [rad/s] (the actuator saturates it)."""


class Controller(Protocol):
    """What every controller is (MPC, offset-free MPC, PID, AC, AC2MPC, a deployed one, the
    open loop): ``reset()`` before a run, then ``act(measurement)`` once per control step,
    so that evaluation loops never branch on the controller's type."""

    name: str
    """Its name in traces and tables (``mpc``, ``pid``, ...)."""

    def reset(self) -> None:
        """Forget everything from the previous run."""

    def act(self, measurement: Measurement) -> Command:
        """The command for the next control step, from what the sensors measured."""
        ...


__all__ = ["Command", "Controller", "Measurement"]
