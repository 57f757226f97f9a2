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

AC2MPC with lateral compensation (``compensate``: ``steering`` or ``both``; the paper's
is ``throttle``, the tables above) observes the path as well. ``steering`` (42 values):

========  ====================================================  ==============================
index     AC2MPC, compensate = steering                         normalisation
========  ====================================================  ==============================
0         speed [m/s]                                           / 5 m/s
1         target speed [m/s]                                    / 5 m/s
2..11     own steering-rate corrections, newest first [-]       none (in [-1, 1] of the limit)
12..21    the MPC's steering-rate commands, newest first        / 0.05 rad/s (the rate limit)
          [rad/s] (index 12: the one the correction is added to)
22..31    lateral errors to the path, newest first [m]          / 0.1 m (left of the path +)
32..41    heading errors to the path, newest first [rad]        / 0.05 rad
========  ====================================================  ==============================

``both`` (72 values): the 32 of ``throttle`` followed by the 40 of ``steering`` from its
index 2 on (own steering corrections at 32..41, MPC steering rates 42..51, lateral errors
52..61, heading errors 62..71).

The path errors are scaled so that what the MPC leaves on a curve (0.1-0.2 m, a few
hundredths of a radian) reads about 1, as the other inputs do; they saturate beyond 0.5 m
and 0.25 rad. At 1 m and 0.2 rad 1 of 6 ``steering`` compensators learned to correct
(seeds 0-5, 20,000 steps), at these 3 of 8 (a throw-away patch; the figures are in
docs/lateral.md).

Every value is clipped to [-5, 5]. Histories start filled with zeros. The scales are fixed
constants (no running statistics), so a saved policy needs nothing else to be used again;
they are stored with it all the same and checked on loading.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

import numpy as np

from ac2mpc.errors import ParameterError

AGENTS = ("ac", "ac2mpc")
COMPENSATE = ("throttle", "steering", "both")
"""What the AC2MPC agent corrects: the throttle (the paper), the steering rate, or both."""
HISTORY = 10
SPEED_SCALE = 5.0  # [m/s]
ERROR_SCALE = 2.0  # [m/s]
LATERAL_SCALE = 0.1  # [m]
HEADING_SCALE = 0.05  # [rad]
STEER_RATE_SCALE = 0.05  # [rad/s], the steering-rate limit
STEER_FADE = (1.0, 2.0)
"""[m] Lateral errors to the path between which the steering correction's authority falls
linearly from full to none (:func:`ac2mpc.envs.compensation.steer_authority`): far off the
path, beyond where the policy's view of the lateral error saturates (0.5 m), the base steers
alone."""
CLIP = 5.0
OBS_SIZE = {"ac": 2 + HISTORY, "ac2mpc": 2 + 3 * HISTORY}
"""Observation sizes of the paper's agents (``compensate = throttle``)."""
ACTION_SIZE = {"throttle": 1, "steering": 1, "both": 2}


def check_agent(agent: str) -> str:
    if agent not in AGENTS:
        raise ParameterError(f"agent = {agent!r}; choose one of {', '.join(AGENTS)}")
    return agent


def check_compensate(agent: str, compensate: str) -> str:
    if compensate not in COMPENSATE:
        raise ParameterError(f"compensate = {compensate!r}; choose one of "
                             f"{', '.join(COMPENSATE)}")
    if agent == "ac" and compensate != "throttle":
        raise ParameterError(f"compensate = {compensate!r}: the standalone agent (ac) drives "
                             "the throttle only; lateral compensation is for ac2mpc")
    return compensate


def obs_size(agent: str, compensate: str = "throttle") -> int:
    """The observation's length for an agent and what it compensates."""
    if agent == "ac" or compensate == "throttle":
        return OBS_SIZE[agent]
    lateral = 4 * HISTORY
    return 2 + lateral if compensate == "steering" else OBS_SIZE["ac2mpc"] + lateral


def _pairwise_sum(values: list[float]) -> float:
    """numpy's summation of a float64 array, operation for operation (a sequential sum below
    8 values; else eight partial sums combined as a tree, then the remainder): so that
    :func:`population_std` gives the very bits ``np.std`` would."""
    n = len(values)
    if n < 8:
        total = 0.0
        for x in values:
            total += x
        return total
    r = values[:8]
    whole = n - n % 8
    for i in range(8, whole, 8):
        for j in range(8):
            r[j] += values[i + j]
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for i in range(whole, n):
        total += values[i]
    return total


def population_std(values: Iterable[float]) -> float:
    """``float(np.std(values))`` for a short history, bit for bit, without building an
    array (the reward's sigma is taken every control step; np.std's call overhead was 4% of
    a training run)."""
    x = [float(v) for v in values]
    n = len(x)
    if n == 0:
        return math.nan
    mean = _pairwise_sum(x) / n
    return math.sqrt(_pairwise_sum([(v - mean) * (v - mean) for v in x]) / n)


class ObservationBuilder:
    """Keeps the histories and writes the observation vector."""

    def __init__(self, agent: str, compensate: str = "throttle") -> None:
        self.agent = check_agent(agent)
        self.compensate = check_compensate(agent, compensate)
        self.size = obs_size(agent, compensate)
        self.reset()

    def reset(self) -> None:
        self.actions: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.mpc: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.errors: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.steer_actions: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.mpc_steer: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.lateral: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)
        self.heading: deque[float] = deque([0.0] * HISTORY, maxlen=HISTORY)

    def push_steer_action(self, action: float) -> None:
        self.steer_actions.appendleft(float(action))

    def push_mpc_steer(self, rate: float) -> None:
        self.mpc_steer.appendleft(float(rate))

    def push_path_errors(self, lateral: float, heading: float) -> None:
        self.lateral.appendleft(float(lateral))
        self.heading.appendleft(float(heading))

    def steer_std(self) -> float:
        """Standard deviation of the last 10 own steering corrections."""
        return population_std(self.steer_actions)

    def push_action(self, action: float) -> None:
        self.actions.appendleft(float(action))

    def push_mpc(self, throttle: float) -> None:
        self.mpc.appendleft(float(throttle))

    def push_error(self, error: float) -> None:
        self.errors.appendleft(float(error))

    def action_std(self) -> float:
        """Standard deviation of the last 10 own actions (the smoothness penalty's sigma)."""
        return population_std(self.actions)

    def observe(self, speed: float, v_ref: float) -> np.ndarray:
        obs = np.empty(self.size, dtype=np.float32)
        obs[0] = speed / SPEED_SCALE
        obs[1] = v_ref / SPEED_SCALE
        k = 2
        if self.compensate != "steering":
            obs[2:2 + HISTORY] = self.actions
            k = 2 + HISTORY
            if self.agent == "ac2mpc":
                obs[k:k + HISTORY] = self.mpc
                obs[k + HISTORY:k + 2 * HISTORY] = np.asarray(self.errors) / ERROR_SCALE
                k += 2 * HISTORY
        if self.compensate != "throttle":
            h = HISTORY
            obs[k:k + h] = self.steer_actions
            obs[k + h:k + 2 * h] = np.asarray(self.mpc_steer) / STEER_RATE_SCALE
            obs[k + 2 * h:k + 3 * h] = np.asarray(self.lateral) / LATERAL_SCALE
            obs[k + 3 * h:k + 4 * h] = np.asarray(self.heading) / HEADING_SCALE
        np.clip(obs, -CLIP, CLIP, out=obs)
        return obs

    def metadata(self) -> dict[str, object]:
        meta: dict[str, object] = {"agent": self.agent, "obs_size": self.size,
                                   "history": HISTORY, "speed_scale": SPEED_SCALE,
                                   "error_scale": ERROR_SCALE, "clip": CLIP}
        if self.compensate != "throttle":  # throttle: as before lateral modes existed
            meta.update({"compensate": self.compensate, "lateral_scale": LATERAL_SCALE,
                         "heading_scale": HEADING_SCALE,
                         "steer_rate_scale": STEER_RATE_SCALE,
                         "steer_fade_m": list(STEER_FADE)})
        return meta
