"""How closely the deployed (ONNX) controller follows the torch one, over 30 s on terrain-3
with the varying profile on the S-curve.

    python benchmarks/deploy_agreement.py --policy P

Shadow: the torch controller drives and the deployed one gets the same measurements (their
commands differ only by the float32 evaluation of the network). Closed loop: each drives its
own plant, where the chaotic soil contact grows that difference (the largest command and
speed differences over the run). A policy of either agent (AC2MPC or AC).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from ac2mpc.agents.controllers import AC2MPCController, ACController
from ac2mpc.agents.export import export_policy
from ac2mpc.agents.policy import read_metadata
from ac2mpc.deploy import DeployedController
from ac2mpc.scenarios import s_curve_path, varying_profile
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import Plant

STEPS = 303  # 30 s of 0.099 s control steps


def drive(controllers, steps: int = STEPS) -> tuple[list[np.ndarray], np.ndarray]:
    """The first controller drives; every controller gets its measurements. Returns each
    controller's commands and the plant's speed at each step."""
    plant = Plant(PRESETS["terrain-3"])
    m = plant.reset()
    for c in controllers:
        c.reset()
    commands = [[] for _ in controllers]
    speeds = []
    for _ in range(steps):
        cmds = [c.act(m) for c in controllers]
        for k, cmd in enumerate(cmds):
            commands[k].append(cmd)
        m = plant.step(cmds[0].pedal, cmds[0].steer_rate)
        speeds.append(m.speed)
    return [np.array(c) for c in commands], np.array(speeds)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", required=True)
    args = ap.parse_args()
    path, profile = s_curve_path(), varying_profile()
    with tempfile.TemporaryDirectory() as tmp:
        export_policy(args.policy, Path(tmp) / "model")

        torch_class = (AC2MPCController if read_metadata(args.policy).get("agent") == "ac2mpc"
                       else ACController)

        def torch_ctl():
            return torch_class(args.policy, path, profile)

        def deployed():
            return DeployedController(Path(tmp) / "model", path, profile)

        (a, b), _ = drive([torch_ctl(), deployed()])
        shadow = np.abs(a - b).max()
        ((alone_torch,), v_torch), ((alone_deployed,), v_deployed) = (drive([torch_ctl()]),
                                                                      drive([deployed()]))
        closed = np.abs(alone_torch - alone_deployed).max()
        speed = np.abs(v_torch - v_deployed).max()
    print(f"30 s, terrain-3, varying profile, S-curve: largest command difference {shadow:.2g} "
          f"on the same measurements (shadow), {closed:.2g} each in its own closed loop "
          f"(speed {speed:.2g} m/s)")


if __name__ == "__main__":
    main()
