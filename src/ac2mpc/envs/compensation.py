"""The compensation step: one control step of AC or AC2MPC around the policy, shared by the
training environment and the deployed controller, so that a policy sees the same
observations in use as in training.

Per control step, after the plant has moved:

1. :meth:`CompensationStep.record`: push the correction (AC: the throttle) applied in the
   step that just ended and the speed error the vehicle now has into the histories;
2. AC2MPC: the base controller (the MPC, or another of :data:`~ac2mpc.control.bases.BASES`)
   acts on the new measurement; :meth:`CompensationStep.observe` pushes its throttle and
   writes the observation;
3. the policy acts; :meth:`CompensationStep.compose` saturates its action to [-1, 1] and
   composes the pedal command: ``clip(u_base + u_rl, -1, 1)`` (AC2MPC) or ``u_rl`` (AC).

The observation layout is :mod:`ac2mpc.envs.observations`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ac2mpc.control.bases import DEFAULT_BASE, check_base, make_base
from ac2mpc.control.mpc import MPCConfig
from ac2mpc.control.pid import ProportionalSteering
from ac2mpc.control.reference import PathTracker, ReferencePath, SpeedProfile
from ac2mpc.envs.observations import (
    STEER_FADE,
    ObservationBuilder,
    check_agent,
    check_compensate,
)
from ac2mpc.signals import Command
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import CONTROL_PERIOD


def saturate(u: float) -> float:
    """The actuator range of a normalised command: [-1, 1]."""
    return min(1.0, max(-1.0, u))


def steer_authority(lateral_error: float) -> float:
    """The share of the steering correction applied at a lateral error to the path [m]: 1
    within ``STEER_FADE[0]``, 0 beyond ``STEER_FADE[1]``, linear between."""
    start, end = STEER_FADE
    return min(1.0, max(0.0, (end - abs(lateral_error)) / (end - start)))


class CompensationStep:
    """Histories, observation and command composition of one agent (``agent``) and what it
    compensates (``compensate``: throttle, steering or both; AC: throttle)."""

    def __init__(self, agent: str, compensate: str = "throttle",
                 max_steer_rate: float = STEERING.max_rate) -> None:
        self.agent = check_agent(agent)
        self.compensate = check_compensate(agent, compensate)
        self.lateral = compensate != "throttle"
        self.max_steer_rate = max_steer_rate
        self.observations = ObservationBuilder(agent, compensate)
        self.reset()

    def reset(self) -> None:
        """A new run: empty histories, no correction applied yet."""
        self.observations.reset()
        self.last_correction: float | None = None
        self.last_steer_correction = 0.0
        self.last_observation: np.ndarray | None = None

    def record(self, speed: float, v_ref: float, lateral: float = 0.0,
               heading: float = 0.0) -> None:
        """After a control step: its correction(s) and the speed error (and, compensating
        the steering, the lateral and heading errors to the path) at its end (no-op before
        the first command)."""
        if self.last_correction is not None:
            self.observations.push_action(self.last_correction)
            self.observations.push_error(v_ref - speed)
            if self.lateral:
                self.observations.push_steer_action(self.last_steer_correction)
                self.observations.push_path_errors(lateral, heading)

    def observe(self, speed: float, v_ref: float, base_throttle: float | None = None,
                base_steer_rate: float | None = None):
        """The observation for the coming step. AC2MPC pushes the MPC's new throttle (and
        steering rate) first (None only where the MPC does not act again: at the end of a
        training episode)."""
        if self.agent == "ac2mpc" and base_throttle is not None:
            self.observations.push_mpc(base_throttle)
            if self.lateral and base_steer_rate is not None:
                self.observations.push_mpc_steer(base_steer_rate)
        self.last_observation = self.observations.observe(speed, v_ref)
        return self.last_observation

    def compose_both(self, action, base_throttle: float,
                     base_steer_rate: float) -> tuple[float, float, float, float]:
        """Compensating the steering (``steering`` or ``both``): (throttle correction, steering
        correction in [-1, 1] of the rate limit, pedal, steering rate). The action is
        [steering] or [throttle, steering], each saturated to [-1, 1]; the steering
        correction is scaled by :func:`steer_authority` of the latest lateral error; the
        steering rate is the base's plus the correction times the limit, saturated to the
        limit."""
        a = np.asarray(action, dtype=float).reshape(-1)
        u_rl = saturate(float(a[0])) if self.compensate == "both" else 0.0
        s_rl = saturate(float(a[-1])) * steer_authority(self.observations.lateral[0])
        self.last_correction = u_rl
        self.last_steer_correction = s_rl
        pedal = saturate(base_throttle + u_rl)
        limit = self.max_steer_rate
        rate = min(limit, max(-limit, base_steer_rate + s_rl * limit))
        return u_rl, s_rl, pedal, rate

    def steer_std(self) -> float:
        """Standard deviation of the recorded steering corrections."""
        return self.observations.steer_std()

    def compose(self, action: float, base_throttle: float = 0.0) -> tuple[float, float]:
        """(correction u_rl, pedal command) for a policy action: the action saturated to the
        action bounds, added to the MPC's throttle and saturated again (AC2MPC), or used as
        the throttle itself (AC)."""
        u_rl = saturate(float(action))
        self.last_correction = u_rl
        pedal = saturate(base_throttle + u_rl) if self.agent == "ac2mpc" else u_rl
        return u_rl, pedal

    def action_std(self) -> float:
        """Standard deviation of the recorded corrections (the smoothness term's sigma)."""
        return self.observations.action_std()


class CompensatedController:
    """A policy under the controller interface, run as the training environment runs it:
    AC (the policy's action is the throttle; proportional steering) or AC2MPC (the base
    controller's throttle plus the policy's correction; the base steers). ``policy`` maps an
    observation
    to an action; the torch controllers (:mod:`ac2mpc.agents.controllers`) and the exported
    one (:mod:`ac2mpc.deploy`) differ only in it."""

    def __init__(self, agent: str, policy: Callable[[np.ndarray], float], path: ReferencePath,
                 profile: SpeedProfile, mpc_config: MPCConfig | None = None,
                 control_period: float = CONTROL_PERIOD, base: str = DEFAULT_BASE,
                 compensate: str = "throttle") -> None:
        self.agent = self.name = check_agent(agent)
        self.base_name = check_base(base)
        self._policy = policy
        self.path, self.profile = path, profile
        self.tracker = PathTracker(path, profile)
        self.compensation = CompensationStep(agent, compensate)
        self.base = (make_base(base, path, profile, mpc_config, control_period)
                     if agent == "ac2mpc" else None)
        self.steering = ProportionalSteering(path) if agent == "ac" else None
        self.reset()

    @property
    def stats(self):
        """The base MPC's statistics (AC2MPC on an MPC), else None."""
        return self.base.stats if self.base is not None else None

    def reset(self) -> None:
        self.compensation.reset()
        self.tracker.reset()
        if self.base is not None:
            self.base.reset()
        if self.steering is not None:
            self.steering.reset()

    def act(self, m) -> Command:
        if self.base is None:
            rate = self.steering(m)
            v_ref, _ = self.tracker(m)
            self.compensation.record(m.speed, v_ref)
            obs = self.compensation.observe(m.speed, v_ref)
            _, pedal = self.compensation.compose(self._policy(obs))
            return Command(pedal, rate)
        if self.compensation.lateral:
            v_ref, lateral = self.tracker(m)
            self.compensation.record(m.speed, v_ref, lateral, self.tracker.heading_error(m))
            base = self.base.act(m)
            obs = self.compensation.observe(m.speed, v_ref, base.pedal, base.steer_rate)
            _, _, pedal, rate = self.compensation.compose_both(self._policy(obs), base.pedal,
                                                               base.steer_rate)
            self.base.applied(pedal)
            return Command(pedal, rate)
        v_ref, _ = self.tracker(m)
        self.compensation.record(m.speed, v_ref)
        base = self.base.act(m)
        obs = self.compensation.observe(m.speed, v_ref, base.pedal)
        _, pedal = self.compensation.compose(self._policy(obs), base.pedal)
        self.base.applied(pedal)
        return Command(pedal, base.steer_rate)


__all__ = ["CompensatedController", "CompensationStep", "saturate", "steer_authority"]
