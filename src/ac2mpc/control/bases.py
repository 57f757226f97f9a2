"""The base controllers a compensator can run on (``--base``): the controller whose throttle
the AC2MPC agent corrects and which also steers.

* ``mpc``: the paper's MPC (:class:`~ac2mpc.control.mpc.MPCController`);
* ``offset-free-mpc``: the MPC with a disturbance estimate
  (:class:`~ac2mpc.control.offset_free.OffsetFreeMPCController`);
* ``pid``: the PID speed controller with proportional steering
  (:class:`~ac2mpc.control.pid.PIDController`).

Each is a :class:`~ac2mpc.signals.Controller` with ``set_profile`` (the training environments
draw a reference per episode), ``stats`` (the MPC's statistics, None for the PID) and
``applied(pedal)``, told the throttle the plant got after a compensator's correction (the
offset-free MPC's observer predicts with it).
"""

from __future__ import annotations

from ac2mpc.control.mpc import MPCConfig, MPCController
from ac2mpc.control.offset_free import OffsetFreeMPCController
from ac2mpc.control.pid import PIDController, PIDSpeed
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.errors import ParameterError
from ac2mpc.vehicle.plant import CONTROL_PERIOD

BASES = ("mpc", "offset-free-mpc", "pid")
DEFAULT_BASE = "mpc"
"""The paper's."""


def check_base(base: str) -> str:
    if base not in BASES:
        raise ParameterError(f"base = {base!r}; choose one of {', '.join(BASES)}")
    return base


def make_base(base: str, path: ReferencePath, profile: SpeedProfile,
              mpc_config: MPCConfig | None = None, control_period: float = CONTROL_PERIOD):
    """A fresh base controller ``base`` following ``profile`` along ``path``."""
    if check_base(base) == "mpc":
        return MPCController(path, profile, mpc_config, control_period=control_period)
    if base == "offset-free-mpc":
        return OffsetFreeMPCController(path, profile, mpc_config, control_period=control_period)
    return PIDController(path, profile, PIDSpeed(dt=control_period))


__all__ = ["BASES", "DEFAULT_BASE", "check_base", "make_base"]
