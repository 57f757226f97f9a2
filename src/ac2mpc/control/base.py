"""The controller interface every controller (open loop, MPC, PID, AC, AC2MPC) implements."""

from __future__ import annotations

from typing import NamedTuple, Protocol

from ac2mpc.vehicle.plant import Measurement


class Command(NamedTuple):
    """What a controller sends to the plant for one control step."""

    pedal: float
    """Normalised longitudinal command in [-1, 1]: throttle when positive, brake when negative."""
    steer_rate: float = 0.0
    """Steering rate [rad/s] (the actuator saturates it)."""


class Controller(Protocol):
    name: str

    def reset(self) -> None:
        """Forget everything from the previous run."""

    def act(self, measurement: Measurement) -> Command:
        """The command for the next control step, from what the sensors measured."""
        ...
