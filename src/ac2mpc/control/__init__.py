"""Controllers with one interface: ``reset()`` and ``act(measurement) -> Command``."""

from ac2mpc.control.base import Command, Controller
from ac2mpc.control.open_loop import OpenLoop

__all__ = ["Command", "Controller", "OpenLoop"]
