"""Trained policies under the controller interface: AC (standalone) and AC2MPC.

Both are :class:`~ac2mpc.envs.compensation.CompensatedController` (the training
environment's own compensation step) with the SB3 policy acting deterministically (the mean of
the policy's Gaussian, saturated to [-1, 1]) and send the plant:

* AC: throttle = the agent's action; steering = the proportional path controller;
* AC2MPC: throttle = clip(base throttle + agent's correction); steering = the base's (the
  base: the MPC, or the controller the policy was trained on, ``--base``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ac2mpc.agents.policy import actor_mean, load_policy, policy_base, policy_compensate
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.envs.compensation import CompensatedController
from ac2mpc.vehicle.plant import CONTROL_PERIOD


def _deterministic(model):
    """The SB3 model's deterministic action (its Gaussian mean, clipped to the action space)
    as a function: a number for one action, an array for several (throttle and steering).

    The actor alone (:func:`~ac2mpc.agents.policy.actor_mean`), without ``model.predict``'s
    preprocessing and distribution: the same torch operations on the same input, so the
    same action to the bit (tested), at a third of the cost per step (70 against 190 us),
    which is most of an evaluation run's policy time."""
    import torch

    policy = model.policy
    size = model.action_space.shape[0]
    low, high = model.action_space.low, model.action_space.high

    def act(obs: np.ndarray):
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)
            mean = actor_mean(policy, x)
        a = np.clip(mean.numpy().reshape(-1), low, high)
        return float(a[0]) if size == 1 else a

    return act


class ACController(CompensatedController):
    """The standalone agent: throttle from the policy, proportional steering."""

    def __init__(self, policy: str | Path, path: ReferencePath, profile: SpeedProfile) -> None:
        self.model, self.metadata = load_policy(policy, "ac")
        self.policy_path = str(policy)
        super().__init__("ac", _deterministic(self.model), path, profile)


class AC2MPCController(CompensatedController):
    """The base controller the policy was trained on (the MPC unless its metadata says
    otherwise) with the policy's throttle correction added (the base also steers).
    ``base``, if given, must be the policy's (a policy corrects the controller it learned
    on, no other)."""

    def __init__(self, policy: str | Path, path: ReferencePath, profile: SpeedProfile,
                 mpc_config=None, control_period: float = CONTROL_PERIOD,
                 base: str | None = None, compensate: str | None = None) -> None:
        self.model, self.metadata = load_policy(policy, "ac2mpc", base, compensate)
        self.policy_path = str(policy)
        super().__init__("ac2mpc", _deterministic(self.model), path, profile, mpc_config,
                         control_period, base=policy_base(self.metadata),
                         compensate=policy_compensate(self.metadata))
