"""The compensation step: one control step of AC or AC2MPC around the policy, shared by the
training environment and the deployed controller, so that a policy sees the same
observations in use as in training.

Per control step, after the plant has moved:

1. :meth:`CompensationStep.record`: push the correction (AC: the throttle) applied in the
   step that just ended and the speed error the vehicle now has into the histories;
2. AC2MPC: the base controller (the MPC) solves from the new measurement;
   :meth:`CompensationStep.observe` pushes its throttle and writes the observation;
3. the policy acts; :meth:`CompensationStep.compose` saturates its action to [-1, 1] and
   composes the pedal command: ``clip(u_mpc + u_rl, -1, 1)`` (AC2MPC) or ``u_rl`` (AC).

The observation layout is :mod:`ac2mpc.envs.observations`.
"""

from __future__ import annotations

import numpy as np

from ac2mpc.envs.observations import ObservationBuilder, check_agent


def saturate(u: float) -> float:
    """The actuator range of a normalised command: [-1, 1]."""
    return min(1.0, max(-1.0, u))


class CompensationStep:
    """Histories, observation and command composition of one agent (``agent``)."""

    def __init__(self, agent: str) -> None:
        self.agent = check_agent(agent)
        self.observations = ObservationBuilder(agent)
        self.reset()

    def reset(self) -> None:
        """A new run: empty histories, no correction applied yet."""
        self.observations.reset()
        self.last_correction: float | None = None
        self.last_observation: np.ndarray | None = None

    def record(self, speed: float, v_ref: float) -> None:
        """After a control step: its correction and the speed error at its end (no-op before
        the first command)."""
        if self.last_correction is not None:
            self.observations.push_action(self.last_correction)
            self.observations.push_error(v_ref - speed)

    def observe(self, speed: float, v_ref: float, base_throttle: float | None = None):
        """The observation for the coming step. AC2MPC pushes the MPC's new throttle first
        (None only where the MPC does not act again: at the end of a training episode)."""
        if self.agent == "ac2mpc" and base_throttle is not None:
            self.observations.push_mpc(base_throttle)
        self.last_observation = self.observations.observe(speed, v_ref)
        return self.last_observation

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


__all__ = ["CompensationStep", "saturate"]
