"""Trained policies under the controller interface: AC (standalone) and AC2MPC.

Both run the training environment's own compensation step
(:class:`~ac2mpc.envs.compensation.CompensationStep`, also used by
:class:`~ac2mpc.envs.speed_tracking.SpeedTrackingEnv`), act deterministically (the mean of
the policy's Gaussian, saturated to [-1, 1]) and send the plant:

* AC: throttle = the agent's action; steering = the proportional path controller;
* AC2MPC: throttle = clip(MPC throttle + agent's correction); steering = the MPC's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ac2mpc.agents.policy import load_policy
from ac2mpc.control.mpc import MPCController
from ac2mpc.control.pid import ProportionalSteering
from ac2mpc.control.reference import PathTracker, ReferencePath, SpeedProfile
from ac2mpc.envs.compensation import CompensationStep
from ac2mpc.signals import Command
from ac2mpc.vehicle.plant import CONTROL_PERIOD


class _PolicyController:
    agent = ""

    def __init__(self, policy: str | Path, path: ReferencePath, profile: SpeedProfile) -> None:
        self.model, self.metadata = load_policy(policy, self.agent)
        self.policy_path = str(policy)
        self.path, self.profile = path, profile
        self.tracker = PathTracker(path, profile)
        self.compensation = CompensationStep(self.agent)

    def reset(self) -> None:
        self.compensation.reset()
        self.tracker.reset()

    def _policy(self, obs: np.ndarray) -> float:
        action, _ = self.model.predict(obs, deterministic=True)
        return float(np.asarray(action).reshape(-1)[0])


class ACController(_PolicyController):
    """The standalone agent: throttle from the policy, proportional steering."""

    name = "ac"
    agent = "ac"

    def __init__(self, policy, path: ReferencePath, profile: SpeedProfile) -> None:
        super().__init__(policy, path, profile)
        self.steering = ProportionalSteering(path)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.steering.reset()

    def act(self, m) -> Command:
        rate = self.steering(m)
        v_ref, _ = self.tracker(m)
        self.compensation.record(m.speed, v_ref)
        obs = self.compensation.observe(m.speed, v_ref)
        _, pedal = self.compensation.compose(self._policy(obs))
        return Command(pedal, rate)


class AC2MPCController(_PolicyController):
    """The MPC with the policy's throttle correction added (the MPC also steers)."""

    name = "ac2mpc"
    agent = "ac2mpc"

    def __init__(self, policy, path: ReferencePath, profile: SpeedProfile, mpc_config=None,
                 control_period: float = CONTROL_PERIOD) -> None:
        super().__init__(policy, path, profile)
        self.mpc = MPCController(path, profile, mpc_config, control_period=control_period)
        self.reset()

    @property
    def stats(self):
        return self.mpc.stats

    def reset(self) -> None:
        super().reset()
        self.mpc.reset()

    def act(self, m) -> Command:
        v_ref, _ = self.tracker(m)
        self.compensation.record(m.speed, v_ref)
        base = self.mpc.act(m)
        obs = self.compensation.observe(m.speed, v_ref, base.pedal)
        _, pedal = self.compensation.compose(self._policy(obs), base.pedal)
        return Command(pedal, base.steer_rate)
