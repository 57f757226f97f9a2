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
