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

import inspect
import json
from dataclasses import asdict
from typing import Any

from ac2mpc.control.mpc import MPCConfig, MPCController
from ac2mpc.control.offset_free import (
    ObserverConfig,
    OffsetFreeMPCController,
    SteeringGainEstimator,
)
from ac2mpc.control.pid import PIDController, PIDSpeed, ProportionalSteering
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.errors import ParameterError
from ac2mpc.vehicle.plant import CONTROL_PERIOD

BASES = ("mpc", "offset-free-mpc", "pid")
DEFAULT_BASE = "mpc"
"""The paper's."""


BASE_INPUT = "applied"
"""What a compensator's base controller is told of the throttle: the composed one, its own
plus the correction (``applied``; :mod:`ac2mpc.control.offset_free`). Policies and exports
record it; one without it was trained before 2026-12-18, when the offset-free MPC's
observer predicted with its own command: on that base it learned against another
controller."""


def check_base_input(base: str | None, base_input: str | None, what: str) -> None:
    """Refuse ``what`` (a policy, a checkpoint, an export) of a compensator trained on the
    offset-free MPC whose observer was not told the composed throttle (:data:`BASE_INPUT`);
    on the other bases it changes nothing."""
    if base == "offset-free-mpc" and base_input != BASE_INPUT:
        raise ParameterError(
            f"{what} was trained on the offset-free MPC of an earlier version, whose "
            "disturbance observer predicted with the MPC's own command and cancelled the "
            "compensator's correction; this version tells it the composed command, so the "
            "policy would run on another controller than it learned on: train it again "
            "(into a new folder, or remove the old run's)")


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


def _defaults(cls, *names: str) -> dict[str, Any]:
    """The defaults of the named arguments of ``cls``'s constructor, as this version builds
    it."""
    params = inspect.signature(cls.__init__).parameters
    return {name: params[name].default for name in names}


def base_settings(base: str) -> dict[str, Any] | None:
    """What :func:`make_base` builds base ``base`` with beyond the MPC's settings (which an
    export records apart): the MPC's command when it finds no solution, and the offset-free
    MPC's observer tuning and steering-gain estimator besides; the PID's gains. An export
    records them, so that a deployment refuses to run a compensator around a base this
    version would build otherwise (retuned defaults, say)."""
    if check_base(base) == "offset-free-mpc":
        return {"observer": asdict(ObserverConfig()),
                **_defaults(OffsetFreeMPCController, "brake_command"),
                "steering_gain": _defaults(SteeringGainEstimator, "memory_s", "min_speed",
                                           "min_steer", "gain_range")}
    if base == "mpc":
        return _defaults(MPCController, "brake_command")
    if base == "pid":
        speed = PIDSpeed()
        return {"speed": {k: getattr(speed, k) for k in ("kp", "ki", "kd")},
                "steering": steering_settings()}
    return None  # pragma: no cover (check_base refused it)


def steering_settings() -> dict[str, float]:
    """The proportional steering's settings (the PID's, and the standalone agent's, which
    steers with it)."""
    steering = ProportionalSteering(ReferencePath.straight())
    return {k: getattr(steering, k) for k in ("lateral_gain", "heading_gain", "time_constant",
                                              "max_angle", "max_rate", "wheelbase")}


def controller_settings(agent: str, base: str | None) -> dict[str, Any] | None:
    """What a deployed ``agent`` runs with beside its policy and the MPC's settings: its
    base's (:func:`base_settings`) for a compensator, the steering for the standalone
    agent."""
    return base_settings(base or DEFAULT_BASE) if agent == "ac2mpc" else {
        "steering": steering_settings()}


def controller_record(agent: str, base: str | None) -> dict[str, Any]:
    """The controller a policy of ``agent`` on ``base`` runs in, as this version builds it,
    in JSON's types: the MPC's settings (None where no MPC runs: the PID base, the
    standalone agent), the settings beyond them (:func:`controller_settings`) and the
    control period [s]. A training records it in its policies, an export in its record."""
    uses_mpc = agent == "ac2mpc" and (base or DEFAULT_BASE) != "pid"
    return json.loads(json.dumps({
        "mpc": asdict(MPCConfig()) if uses_mpc else None,
        "base_settings": controller_settings(agent, base),
        "control_period_s": CONTROL_PERIOD}))


def settings_differ(recorded: Any, built: Any) -> bool:
    """Whether recorded base settings (:func:`controller_settings`, of a policy or an export)
    differ from those this version builds, compared on what the record holds: records before
    2026-12-18 held neither the MPC's command without a solution (the MPC base: no settings
    at all) nor the offset-free MPC's steering-gain estimator."""
    if recorded is None:
        return built is not None and set(built) != {"brake_command"}
    if isinstance(recorded, dict) and isinstance(built, dict):
        return any(k not in built or recorded[k] != built[k] for k in recorded)
    return recorded != built


__all__ = ["BASES", "BASE_INPUT", "DEFAULT_BASE", "base_settings", "check_base",
           "check_base_input", "controller_record", "controller_settings", "make_base",
           "settings_differ", "steering_settings"]
