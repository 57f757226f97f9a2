"""Trained policies under the controller interface: AC (standalone) and AC2MPC.

Both rebuild the observation exactly as the training environment does
(:class:`~ac2mpc.envs.speed_tracking.SpeedTrackingEnv`), act deterministically (the mean of
the policy's Gaussian, clipped to [-1, 1]) and send the plant:

* AC: throttle = the agent's action; steering = the proportional path controller;
* AC2MPC: throttle = clip(MPC throttle + agent's correction); steering = the MPC's.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from ac2mpc.agents.observations import ObservationBuilder
from ac2mpc.agents.policy import load_policy
from ac2mpc.control.base import Command
from ac2mpc.control.pid import ProportionalSteering
from ac2mpc.control.reference import Path, PathTracker, SpeedProfile


class _PolicyController:
    mode = ""

    def __init__(self, policy: str | FilePath, path: Path, profile: SpeedProfile) -> None:
        self.model, self.metadata = load_policy(policy, self.mode)
        self.policy_path = str(policy)
        self.path, self.profile = path, profile
        self.tracker = PathTracker(path, profile)
        self.obs = ObservationBuilder(self.mode)

    def reset(self) -> None:
        self.obs.reset()
        self.tracker.reset()
        self._last_action: float | None = None

    def _observe(self, m) -> np.ndarray:
        v_ref, _ = self.tracker(m)
        if self._last_action is not None:
            self.obs.push_action(self._last_action)
            self.obs.push_error(v_ref - m.speed)
        self._pre_observe(m)
        return self.obs.observe(m.speed, v_ref)

    def _pre_observe(self, m) -> None:
        pass

    def _action(self, obs: np.ndarray) -> float:
        action, _ = self.model.predict(obs, deterministic=True)
        a = float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        self._last_action = a
        return a


class ACController(_PolicyController):
    """The standalone agent: throttle from the policy, proportional steering."""

    name = "ac"
    mode = "ac"

    def __init__(self, policy, path: Path, profile: SpeedProfile) -> None:
        super().__init__(policy, path, profile)
        self.steering = ProportionalSteering(path)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.steering.reset()

    def act(self, m) -> Command:
        rate = self.steering(m)
        return Command(self._action(self._observe(m)), rate)


class AC2MPCController(_PolicyController):
    """The MPC with the policy's throttle correction added (the MPC also steers)."""

    name = "ac2mpc"
    mode = "ac2mpc"

    def __init__(self, policy, path: Path, profile: SpeedProfile, mpc_config=None,
                 control_period: float = 0.099) -> None:
        from ac2mpc.control.mpc import MPCController

        super().__init__(policy, path, profile)
        self.mpc = MPCController(path, profile, mpc_config, control_period=control_period)
        self.reset()

    @property
    def stats(self):
        return self.mpc.stats

    def reset(self) -> None:
        super().reset()
        self.mpc.reset()
        self._u_mpc = Command(0.0, 0.0)

    def _pre_observe(self, m) -> None:
        self._u_mpc = self.mpc.act(m)
        self.obs.push_mpc(self._u_mpc.pedal)

    def act(self, m) -> Command:
        correction = self._action(self._observe(m))
        pedal = float(np.clip(self._u_mpc.pedal + correction, -1.0, 1.0))
        return Command(pedal, self._u_mpc.steer_rate)
