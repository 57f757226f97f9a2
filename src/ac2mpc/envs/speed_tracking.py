"""Gymnasium environment: speed tracking on deformable soil by a throttle agent.

``agent='ac'``: the agent's action is the throttle/brake command; steering is the
proportional controller on the path error. ``agent='ac2mpc'``: the base controller (``base``:
the MPC by default, as in the paper, or one of :data:`~ac2mpc.control.bases.BASES`) runs inside
``step``, the agent's action is a correction added to its throttle,
``u = clip(u_base + u_rl)``; the base also steers.

Observation space
    ``Box(-5, 5, (12,))`` for AC, ``Box(-5, 5, (32,))`` for AC2MPC (``compensate``
    ``steering``: 42, ``both``: 72); the layout, units and normalisation are the tables of
    :mod:`ac2mpc.envs.observations`.

Action space
    ``Box(-1, 1, (1,))``: throttle (AC) or throttle correction (AC2MPC), saturated;
    ``steering``: the steering-rate correction in units of the 0.05 rad/s limit; ``both``:
    ``Box(-1, 1, (2,))``, [throttle correction, steering correction]; the steering
    correction's authority fades from full at 1 m of lateral error to none at 2 m
    (:data:`~ac2mpc.envs.observations.STEER_FADE`). Compensating the steering,
    ``path="curved"`` draws a training path per episode.

Reward
    r1 (AC) or r2 (AC2MPC) of :mod:`ac2mpc.envs.rewards`, per control step;
    ``info["rewards"]`` holds the named terms, whose sum is the reward.

Episode end
    Every episode starts from rest on fresh soil (the vehicle is dropped 2 cm, as in Chrono,
    and settles). *Truncated* after ``episode_seconds`` of simulated time. *Terminated* if the
    vehicle strays more than ``max_lateral_error`` from the path or the plant diverges
    (neither happens on the standard scenarios); the last reward then includes a penalty of
    -(remaining steps) * max tracking reward, so that ending early never pays.

Reference
    A given ``profile``, or (the default, as in the paper's training) a constant speed drawn
    per episode uniformly from ``speed_range`` with ``self.np_random``.

Version history
    v0: first version. (The ``base`` argument, default the MPC, changes nothing for v0's
    users; nor does the steering correction's fade, which acts only with ``compensate``
    ``steering`` or ``both``, not in the registered ids' throttle mode.)
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ac2mpc.control.bases import DEFAULT_BASE, check_base, make_base
from ac2mpc.control.pid import ProportionalSteering
from ac2mpc.control.reference import PathTracker, ReferencePath, SpeedProfile
from ac2mpc.envs.compensation import CompensationStep
from ac2mpc.envs.observations import ACTION_SIZE, CLIP, check_agent, check_compensate, obs_size
from ac2mpc.envs.rewards import RewardWeights, reward_terms
from ac2mpc.errors import DivergenceError, ParameterError, check_range
from ac2mpc.scenarios import resolve_path, resolve_profile, training_path
from ac2mpc.soil.params import Terrain, resolve_terrain
from ac2mpc.vehicle.plant import Plant

DEFAULT_SPEED_RANGE = (1.5, 4.0)  # [m/s], reachable on terrain-1 with throttle to spare
DEFAULT_MAX_LATERAL_ERROR = 10.0  # [m], the path departure that ends an episode


class StepInfo(dict):
    """A step's ``info``: numbers and the dict of reward terms, all made fresh each step.
    SB3's in-process vector environment deep-copies every info of every step; a copy of the
    two levels is all a deep copy of this needs, at a tenth of the cost."""

    def __deepcopy__(self, memo):
        return StepInfo({k: dict(v) if isinstance(v, dict) else v for k, v in self.items()})


class SpeedTrackingEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(
        self,
        agent: str = "ac2mpc",
        terrain: str | Terrain = "terrain-1",
        profile: SpeedProfile | str | None = None,
        speed_range: tuple[float, float] = DEFAULT_SPEED_RANGE,
        path: ReferencePath | str = "straight",
        episode_seconds: float = 20.0,
        reward_weights: RewardWeights | None = None,
        max_lateral_error: float = DEFAULT_MAX_LATERAL_ERROR,
        mpc_config=None,
        render_mode: str | None = None,
        base: str = DEFAULT_BASE,
        compensate: str = "throttle",
    ) -> None:
        if render_mode is not None:
            raise ParameterError(f"render_mode = {render_mode!r}: this environment draws "
                                 "nothing (allowed: None); plot its trace instead")
        self.render_mode = None
        self.agent = check_agent(agent)
        self.base_name = check_base(base)
        self.compensate = check_compensate(self.agent, compensate)
        self.lateral = compensate != "throttle"
        self.terrain = resolve_terrain(terrain) if isinstance(terrain, str) else terrain
        self.fixed_profile = resolve_profile(profile) if isinstance(profile, str) else profile
        lo, hi = speed_range
        check_range("speed_range[0]", lo, 0.0, 40.0, unit="m/s")
        check_range("speed_range[1]", hi, lo, 40.0, unit="m/s")
        self.speed_range = (float(lo), float(hi))
        # "curved": a training path drawn per episode (scenarios.training_path)
        self.curved = path == "curved"
        self.path = (training_path(np.random.default_rng(0)) if self.curved
                     else resolve_path(path) if isinstance(path, str) else path)
        self.episode_seconds = check_range("episode_seconds", episode_seconds, 0.0, 3600.0,
                                           low_open=True, unit="s")
        self.weights = reward_weights or RewardWeights()
        self.max_lateral_error = check_range("max_lateral_error", max_lateral_error, 0.0,
                                             None, low_open=True, unit="m")
        self.observation_space = gym.spaces.Box(-CLIP, CLIP,
                                                (obs_size(self.agent, compensate),),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE[compensate],),
                                           dtype=np.float32)
        self.plant = Plant(self.terrain)
        self.compensation = CompensationStep(self.agent, compensate)
        self.profile = self.fixed_profile or SpeedProfile.constant(self.speed_range[0])
        self.tracker = PathTracker(self.path, self.profile)
        if self.agent == "ac2mpc":
            self.base = make_base(self.base_name, self.path, self.profile, mpc_config,
                                  self.plant.control_period)
            self.steering = None
        else:
            self.base = None
            self.steering = ProportionalSteering(self.path)
        self.max_steps = int(round(self.episode_seconds / self.plant.control_period))

    # --- gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self.fixed_profile is None:
            v = float(self.np_random.uniform(*self.speed_range))
            self.profile = SpeedProfile.constant(round(v, 6))
        if self.curved:
            self.path = training_path(self.np_random)
            self.tracker.path = self.path
            self.base.set_path(self.path)
        self.tracker.profile = self.profile
        self.tracker.reset()
        if self.base is not None:
            self.base.set_profile(self.profile)
            self.base.reset()
        if self.steering is not None:
            self.steering.reset()
        self.compensation.reset()
        self._m = self.plant.reset()
        self._accel = self._m.accel
        self._v_ref, _ = self.tracker(self._m)
        self._steps = 0
        self._sq_err = 0.0
        self._u_mpc = (0.0, 0.0)
        if self.base is not None:
            c = self.base.act(self._m)
            self._u_mpc = (c.pedal, c.steer_rate)
            obs = self.compensation.observe(self._m.speed, self._v_ref, c.pedal, c.steer_rate)
        else:
            obs = self.compensation.observe(self._m.speed, self._v_ref)
        return obs, {"v_ref": self._v_ref, "profile": self.profile.name}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        size = self.action_space.shape[0]
        if a.shape != (size,) or not all(math.isfinite(x) for x in a):
            raise ParameterError(f"action = {action!r} must be {size} finite number(s)")
        if self.lateral:
            u_rl, _, pedal, steer_rate = self.compensation.compose_both(a, *self._u_mpc)
        else:
            u_rl, pedal = self.compensation.compose(float(a[0]), self._u_mpc[0])
            if self.base is not None:
                steer_rate = self._u_mpc[1]
            else:
                steer_rate = self.steering(self._m)
        if self.base is not None:
            self.base.applied(pedal)
        terminated = False
        diverged = False
        why = ""
        try:
            self._m = self.plant.step(pedal, steer_rate)
        except DivergenceError as exc:
            terminated = diverged = True
            why = str(exc)
        self._steps += 1
        m = self._m
        self._v_ref, lateral = self.tracker(m)
        v_err = m.speed - self._v_ref
        self._sq_err += v_err * v_err
        jerk = (m.accel - self._accel) / self.plant.control_period
        self._accel = m.accel
        if self.lateral:
            self.compensation.record(m.speed, self._v_ref, lateral,
                                     self.tracker.heading_error(m))
            terms = reward_terms(self.agent, self.weights, v_err,
                                 self.compensation.action_std(), m.speed, u_rl, lateral,
                                 self.compensation.steer_std(), self._v_ref, jerk)
        else:
            self.compensation.record(m.speed, self._v_ref)
            terms = reward_terms(self.agent, self.weights, v_err,
                                 self.compensation.action_std(), m.speed, u_rl, jerk=jerk)
        truncated = self._steps >= self.max_steps
        if abs(lateral) > self.max_lateral_error or not math.isfinite(m.speed):
            terminated = True
        if terminated and not truncated:
            best = self.weights.w11 if self.agent == "ac" else self.weights.w21
            if self.lateral:
                best += self.weights.w24
            terms["early_end"] = -best * (self.max_steps - self._steps)
        reward = float(sum(terms.values()))
        u_mpc_applied = self._u_mpc[0]
        if self.base is not None and not (terminated or truncated):
            c = self.base.act(m)
            self._u_mpc = (c.pedal, c.steer_rate)
            obs = self.compensation.observe(m.speed, self._v_ref, c.pedal, c.steer_rate)
        else:  # AC, or the episode is over: no new MPC command
            obs = self.compensation.observe(m.speed, self._v_ref)
        info = StepInfo({
            "rewards": terms, "v_ref": self._v_ref, "v_err": v_err, "u_rl": u_rl,
            "u_mpc": u_mpc_applied, "command": pedal, "lateral_error": lateral, "t": m.t,
            "diverged": diverged,
        })
        if diverged:
            info["divergence"] = why  # the plant's reason
        if terminated or truncated:
            info["episode_v_rms"] = math.sqrt(self._sq_err / self._steps)
            if self.base is not None and self.base.stats is not None:
                info["mpc_fallbacks"] = self.base.stats.fallbacks
        if not np.isfinite(obs).all():
            obs = np.zeros(self.observation_space.shape, np.float32)
        return obs, reward, terminated, truncated, info
