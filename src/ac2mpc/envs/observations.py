"""The agents' observations (docs/method.md, The agents), built the same way in training and use.

========  ====================================================  ==============================
index     AC (12 values)                                        normalisation
========  ====================================================  ==============================
0         speed [m/s]                                           / 5 m/s
1         target speed at the vehicle's position [m/s]          / 5 m/s
2..11     own throttle actions, newest first [-]                none (already in [-1, 1])
========  ====================================================  ==============================

========  ====================================================  ==============================
index     AC2MPC (32 values)                                    normalisation
========  ====================================================  ==============================
0         speed [m/s]                                           / 5 m/s
1         target speed [m/s]                                    / 5 m/s
2..11     own corrections u_rl, newest first [-]                none
12..21    MPC throttle commands u_mpc, newest first (index 12   none
          is the command the correction will be added to)
22..31    speed errors v_ref - v, newest first [m/s]            / 2 m/s
========  ====================================================  ==============================

Every value is clipped to [-5, 5]. Histories start filled with zeros. The scales are fixed
constants (no running statistics), so a saved policy needs nothing else to be used again;
they are stored with it all the same and checked on loading.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ac2mpc.errors import ParameterError

AGENTS = ("ac", "ac2mpc")
HISTORY = 10
SPEED_SCALE = 5.0  # [m/s]
ERROR_SCALE = 2.0  # [m/s]
CLIP = 5.0
OBS_SIZE = {"ac": 2 + HISTORY, "ac2mpc": 2 + 3 * HISTORY}


def check_agent(agent: str) -> str:
    if agent not in AGENTS:
        raise ParameterError(f"agent = {agent!r}; choose one of {', '.join(AGENTS)}")
    return agent


class ObservationBuilder:
    """Keeps the histories and writes the observation vector."""

    def __init__(self, agent: str) -> None:
        self.agent = check_agent(agent)
        self.size = OBS_SIZE[agent]
        self.reset()

    def reset(self) -> None:
        self.actions: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.mpc: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.errors: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)

    def push_action(self, action: float) -> None:
        self.actions.appendleft(float(action))

    def push_mpc(self, throttle: float) -> None:
        self.mpc.appendleft(float(throttle))

    def push_error(self, error: float) -> None:
        self.errors.appendleft(float(error))

    def action_std(self) -> float:
        """Standard deviation of the last 10 own actions (the smoothness penalty's sigma)."""
        return float(np.std(self.actions))

    def observe(self, speed: float, v_ref: float) -> np.ndarray:
        obs = np.empty(self.size, dtype=np.float32)
        obs[0] = speed / SPEED_SCALE
        obs[1] = v_ref / SPEED_SCALE
        obs[2:2 + HISTORY] = self.actions
        if self.agent == "ac2mpc":
            obs[2 + HISTORY:2 + 2 * HISTORY] = self.mpc
            obs[2 + 2 * HISTORY:] = np.asarray(self.errors) / ERROR_SCALE
        np.clip(obs, -CLIP, CLIP, out=obs)
        return obs

    def metadata(self) -> dict[str, object]:
        return {"agent": self.agent, "obs_size": self.size, "history": HISTORY,
                "speed_scale": SPEED_SCALE, "error_scale": ERROR_SCALE, "clip": CLIP}
