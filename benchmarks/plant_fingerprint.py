"""A fingerprint of the plant: sha256 of every state of 150 control steps on each terrain
(throttle, then brake, steering both ways) and of a wheel-rig run. Two revisions print the
same hash exactly when their plants are bit-identical.

    python benchmarks/plant_fingerprint.py
"""

from __future__ import annotations

import hashlib

import numpy as np

from ac2mpc.soil.params import PRESETS, RigidGround
from ac2mpc.soil.rig import wheel_test
from ac2mpc.vehicle.plant import Plant


def main() -> None:
    h = hashlib.sha256()
    for terrain in (*PRESETS.values(), RigidGround()):
        plant = Plant(terrain, seed=3)
        plant.reset()
        for k in range(150):
            m = plant.step(0.6 if k < 100 else -0.4, 0.05 if 30 < k < 60 else -0.03)
            h.update(np.asarray(m, dtype=float).tobytes())
            h.update(plant.state.tobytes())
    h.update(repr(wheel_test(PRESETS["terrain-2"], 5000.0, 0.2, distance=2.0).to_dict()).encode())
    print(h.hexdigest())


if __name__ == "__main__":
    main()
