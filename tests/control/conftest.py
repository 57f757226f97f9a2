import math

import numpy as np
import pytest

from ac2mpc.control.reference import ReferencePath


def turn_path(radius: float = 14.0, lead: float = 30.0) -> ReferencePath:
    """Straight, a 90 degree left turn of ``radius``, straight again."""
    pts = [(x, 0.0) for x in np.arange(0.0, lead, 0.5)]
    for a in np.linspace(0.0, math.pi / 2, 80)[1:]:
        pts.append((lead + radius * math.sin(a), radius - radius * math.cos(a)))
    pts += [(lead + radius, y) for y in np.arange(radius + 0.5, radius + 150.0, 0.5)]
    return ReferencePath(np.array(pts), name="turn")


@pytest.fixture(scope="session")
def sharp_turn() -> ReferencePath:
    return turn_path()


@pytest.fixture(scope="session")
def drive():
    """``drive(controller, plant, steps)``: reset both and run the closed loop; returns the
    (measurement, command) of every control step."""

    def run(controller, plant, steps):
        m = plant.reset()
        controller.reset()
        rows = []
        for _ in range(steps):
            c = controller.act(m)
            m = plant.step(c.pedal, c.steer_rate)
            rows.append((m, c))
        return rows

    return run


@pytest.fixture(scope="session")
def drive_speeds(drive):
    """``drive_speeds(controller, plant, steps)``: the measured speed after every step."""
    return lambda controller, plant, steps: np.array([m.speed for m, _ in
                                                      drive(controller, plant, steps)])
