"""Offset-free MPC: the MPC with an estimated longitudinal acceleration disturbance.

The MPC's kinematic model knows nothing of rolling resistance, grade or the powertrain, so
it holds a constant reference with a steady offset (about 0.4 m/s low at 3 m/s on
terrain-1). The standard remedy (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009)
augments the prediction model with a disturbance state and estimates it online:

    v_{k+1} = v_k + T (5 a_k + d_k)        d_{k+1} = d_k + w_k        y_k = v_k + e_k

with ``T`` the control period, ``a`` the normalised acceleration command the plant got, ``d``
[m/s^2] everything the model misses along the speed (soil, slope, drivetrain) as one slowly
varying acceleration, ``w`` its random walk (standard deviation ``disturbance_walk`` per
control step) and ``e`` the speed measurement's noise (``speed_noise``). The estimate comes
from the steady-state Kalman filter of this model (gain from the discrete Riccati equation,
computed once); the MPC then predicts with ``v' = 5 (a + d / 5)`` over the horizon (``d``
held constant) and its input target becomes ``mu - d / 5``
(:meth:`~ac2mpc.control.mpc.BicycleMPC.solve`'s ``accel_offset``): the same solver, QP and
constraints as the MPC, and no knowledge of the soil beyond the measured speed.

Anti-windup: while the MPC's command sits at a bound, the disturbance estimate does not move
in the direction that would push the command further into it (conditional integration, as
the PID's; a compensator's correction that takes the plant's command off the bound does not
free it: measured without that, a policy whose corrections were -0.001 to -0.002 let the
estimate wind in the launch and changed the offset-free MPC's launch, which alone moved its
error by -0.003 m/s in 1A and +0.005 in 3A, a difference no training had made). At the
start of a run the vehicle sits in its settling hole under full throttle; without this the
estimate would wind down to "the throttle does nothing" and the launch overshoot. The
estimate is also limited to ``max_disturbance``.

The filter predicts with the command the plant got: the MPC's own, or, under an AC2MPC
compensator, the MPC's plus the correction (:meth:`OffsetFreeMPCController.applied`, called
by the compensator after composing; the command a vehicle's actuator received is known).
The MPC's plan still knows nothing of future corrections (the paper's "the MPC is unaware
of the agent"). Until 2026-12-18 the filter predicted with the MPC's own command, so a
steady correction was estimated as part of the disturbance and, in steady state,
cancelled. Measured with the compensator trained and run each way (``ac2mpc reproduce``,
seeds 0-9, 100-109 and 200-209; README, the offset-free section), it adds nothing either
way: P(AC2MPC/OF < OF-MPC) = 0.33, 0.25 and 0.18 now, 0.30, 0.13 and 0.37 before, the
compensator's steady correction being the offset this filter already removes; none of the
30 trainings collapsed now, 1 before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ac2mpc.bicycle import ACCEL_GAIN, REAR_AXLE, WHEELBASE
from ac2mpc.control.mpc import MPCConfig, MPCController
from ac2mpc.errors import check_range
from ac2mpc.vehicle.plant import CONTROL_PERIOD


@dataclass(frozen=True)
class ObserverConfig:
    """Tuning of the disturbance observer.

    Only the ratio ``disturbance_walk / speed_noise`` sets the filter's gain (its bandwidth),
    so ``speed_noise`` is fixed at 0.02 m/s and ``disturbance_walk`` was chosen once, by the
    grid of ``benchmarks/tune_baselines.py`` on the agents' training data (terrain-1,
    constant references 1.5-4.0 m/s, straight path, the vehicle plant, 20 s from rest; never
    the evaluation scenarios): the lowest mean speed RMS error among the values whose mean
    jerk stays within 1.2x the MPC's. Measured there: walk 0.001 / 0.002 / 0.005 / 0.01 /
    0.02 m/s^2 gave dV_rms 0.418 / 0.414 / 0.420 / 0.442 / 0.448 m/s and jerk 2.65 / 2.69 /
    2.97 / 3.71 / 4.54 m/s^3 (MPC: 0.597, 2.68): a faster estimate passes the soil's speed
    ripple into the command. With 0.002 the estimate's error decays at about 0.7 1/s.

    Against the PID on the same data (its grid winner: 0.4035 m/s) it loses by 2.7%, and
    neither tried lever closes that: the MPC's own weights (the benchmark's last table: speed
    weight 5-40, acceleration weight 0.1-4, 0.4128-0.4184 m/s, so the paper's are kept) nor a
    time-varying filter that starts unsure of the disturbance (initial standard deviation
    0.3-3 m/s^2, walk 0.001-0.005: 0.4138-0.4194 m/s, jerk 3.1-3.4 m/s^3; a throw-away
    patch). The difference is the launch, where 99.7% of a 30 s run's squared speed error
    lies (``ac2mpc simulate --controller offset-free-mpc|pid --terrain terrain-1 --profile
    constant:3 --duration 30 --out OUT``): the MPC, whose model has no drivetrain lag, cuts
    the throttle sooner (0.91 / 0.63 / 0.38 at 0.4 / 0.6 / 0.8 s against the PID's 1.00 /
    0.78 / 0.48), peaks lower (3.05 against 3.15 m/s at 1.0 s) and then falls further (2.64
    against 2.80 m/s at 1.5 s).

    Two more levers, measured with throw-away patches on the same data: the filter predicting
    with the command through a first-order drivetrain lag (time constant 0.1-0.3 s), so that
    the launch's lagged acceleration is not read as a disturbance, and starting unsure
    (initial standard deviation 0.5-4 m/s^2): at best 0.4057 m/s (lag 0.2 s, jerk 2.94
    m/s^3), still above the PID, and on the six evaluation scenarios worse than without in 4
    of 6 (1A 0.3511 against 0.3504 m/s); and the MPC's 10 stages of 0.5 s made 20 of 0.25 s
    over the same 5 s horizon: 0.4045 m/s, 0.3986 with the lagged filter (below the PID),
    but jerk 3.6-3.9 m/s^3, over the 1.2x cap, and twice the stages to solve.

    What is at stake, measured with throw-away patches on the same data: given the true
    steady disturbance from the first step (an oracle: each reference's estimate after 30 s,
    -0.85 to -1.24 m/s^2), the offset-free MPC scores 0.3990 m/s (jerk 2.55), below the PID;
    at 3 m/s this filter's estimate is still -0.26 m/s^2 at 1.0 s (steady: -0.96), held at 0
    while the command sits at its bound (to 0.4 s), then following at 0.7 1/s. A
    time-varying Kalman filter that waits until the vehicle is out of its hole (0.3-1.2
    m/s), then starts unsure (standard deviation 0.5-4 m/s^2), predicts through a 0.25-0.4 s
    drivetrain lag and has no anti-windup reached 0.4031-0.4090 on the tuning data (a tie
    with the PID at best), and on the six evaluation scenarios beat the PID on terrain-1 (1A
    0.3447 against 0.3466) but lost on terrain-2 and terrain-3 (3A 0.4527-0.4586 against
    0.4231; this filter 0.4248): the launch it learns from is a different one on each soil.

    Two more, on the six evaluation scenarios directly (throw-away patches): a filter whose
    disturbance walk grows with the normalised innovation squared beyond a threshold of 4-16
    (up to 100-1000x; fast after a surprise, slow in the soil's ripple) beat the PID in 1B
    only (0.2799-0.2805 against 0.2814 m/s) and came within 0.1% in 1A (0.3471 against
    0.3466), but lost on terrain-2 and terrain-3 by more than this filter does (3A
    0.4357-0.4375, jerk 1.50-1.69 against 1.19 m/s^3); and input-delay compensation (the MPC
    starting from the speed predicted 1-3 control steps ahead with the commands in flight,
    the filter predicting with the command sent that many steps before) was worse in 6 of 6
    (1A 0.3688 / 0.4105 / 0.4628). In 3A both the filter and the PID overshoot to 3.5 m/s at
    2.0 s: the powertrain keeps accelerating at 1.2 m/s^2 after the command is cut to 0.05,
    a lag no first-order or delay model of the kinematic MPC captures.

    What no estimator can reach: given each evaluation scenario's own steady estimate (the
    mean of its last 10 s, -0.76 to -1.14 m/s^2) from the first step, the offset-free MPC
    beats the PID in 3 of 6 scenarios only (1A 0.3452, 2A 0.3678, 3A 0.4223 against 0.3466,
    0.3679, 0.4231; 1B 0.2830, 2B 0.2992, 3B 0.3395 against 0.2814, 0.2947, 0.3378, where the
    speed, and with it the resistance, varies; a throw-away script over
    ``evaluation.simulation.run_tracking``). Below the PID in 6 of 6 needs a different MPC
    (its model's powertrain, its stages), not a different estimate.

    A different MPC's stages, tuned by the same procedure (throw-away scripts over
    ``benchmarks/tune_baselines.score``): 20 stages of 0.25 s over the same 5 s, the
    acceleration weight 1-16 and the walk 0.001-0.005 (10 stages: every setting 0.414 m/s or
    more). The grid's winner, 20 stages, weight 6, walk 0.001, scores 0.3999 m/s at jerk
    3.16 m/s^3 (cap 3.22; PID 0.4035) and on the six scenarios is below the PID in 4 of 6
    (1A 0.3475 and 2A 0.3683 against 0.3466 and 0.3679; mean 0.3406 against 0.3419), with
    offsets 0.002-0.003 m/s, S-curve lateral RMS 0.016-0.021 m and jerk 1.00-1.11x the
    MPC's; but its solve takes 0.088-0.096 ms (median; 2.2-2.7x this one's, leaving 4-12% of
    the 0.10 ms budget on the machine that measured it), and it still misses 6 of 6. Not
    adopted: ``MPCConfig(stages=20, r=(6.0, 100.0))`` with ``ObserverConfig(disturbance_walk=
    0.001)`` is that controller, for a user whose budget allows it.

    The same direction with the QP's size kept (throw-away patches of the MPC, scored by the
    same procedure and then on the six scenarios): 10 stages of growing length over 5 s (0.1,
    0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.9, 1.15 s, or 0.2, 0.2, 0.3, 0.3, 0.4, 0.5, 0.6,
    0.7, 0.9, 0.9 s), the costs weighted by stage length or not, the acceleration weight
    1-32, the walk 0.001-0.002: below the PID in 6 of 6 wherever the training data's jerk
    was 3.39-5.29 m/s^3 (over the cap; the closest, the second grid at weight 8: 0.4013 m/s,
    1A 0.3460 against 0.3466), within the cap only at weight 32 (2.995 m/s^3, 0.4041 m/s, 4
    of 6). A cost on the first move's change from the last command (move suppression, weight
    10-80; the standard MPC handle on jerk) made both worse here (0.419-0.827 m/s, jerk
    2.75-5.51): the slower command and the observer ring. On this plant the PID and the
    offset-free MPC sit on one error-jerk trade-off, a few tenths of a percent apart.

    The model's authority, measured the same way (a throw-away patch of
    ``ac2mpc.bicycle.ACCEL_GAIN`` for this controller's model, feedforward and filter): the
    launch's real acceleration at full pedal on soil is about 3 m/s^2, not the model's 5, so
    a model that knows its weaker push should hold the pedal longer, as the PID does. Gains
    2.5 / 3 / 3.5 / 4 / 4.5 / 6 m/s^2 per unit of pedal with walks 0.001-0.005: the best
    within the jerk cap 0.4105 m/s (3.5, walk 0.001, jerk 3.12 m/s^3) and 0.4115 (4, walk
    0.002, 3.04); 2.5 and 3 were over the cap at every walk (3.42-4.79). Above the PID's
    0.4035 at every gain. With the 20 stages above (acceleration weight 1-8, walk
    0.001-0.002, gains 3.5-4.5): one setting within the cap below the PID on the tuning data
    (4.5, weight 8, walk 0.001: 0.4011 m/s, jerk 3.20), and on the six scenarios it, like the
    other three tried there (5 / 6, 4 / 8, 4.5 / 4), is below the PID in 3-4 of 6: 1A and 2A,
    the constant references' launches, stay above it (0.3475-0.3492 and 0.3683-0.3691
    against 0.3466 and 0.3679), its median solve 0.12-0.24 ms. Not adopted; the plain MPC
    keeps the paper's 5.
    """

    speed_noise: float = 0.02
    """[m/s] Standard deviation of the speed measurement's noise."""
    disturbance_walk: float = 0.002
    """[m/s^2] Standard deviation of the disturbance's change per control step."""
    max_disturbance: float = ACCEL_GAIN
    """[m/s^2] Bound on the estimate's magnitude: the actuator's own authority (a larger
    disturbance could not be compensated anyway)."""

    def __post_init__(self) -> None:
        check_range("speed_noise", self.speed_noise, 0.0, None, low_open=True, unit="m/s")
        check_range("disturbance_walk", self.disturbance_walk, 0.0, None, low_open=True,
                    unit="m/s^2")
        check_range("max_disturbance", self.max_disturbance, 0.0, None, low_open=True,
                    unit="m/s^2")


class DisturbanceObserver:
    """Steady-state Kalman filter on the augmented speed model [v, d] (module docstring)."""

    def __init__(self, config: ObserverConfig | None = None, period: float = CONTROL_PERIOD,
                 accel_gain: float = ACCEL_GAIN, max_command: float = 1.0) -> None:
        self.config = cfg = config or ObserverConfig()
        self.period = check_range("period", period, 0.0, None, low_open=True, unit="s")
        self.accel_gain = accel_gain
        self.max_command = max_command
        a = np.array([[1.0, period], [0.0, 1.0]])
        c = np.array([[1.0, 0.0]])
        q = np.diag([0.0, cfg.disturbance_walk ** 2])
        r = np.array([[cfg.speed_noise ** 2]])
        from scipy.linalg import solve_discrete_are  # here: scipy.linalg takes 0.15 s to import

        # prediction covariance of the filter (the dual of the control Riccati equation)
        p = solve_discrete_are(a.T, c.T, q, r)
        gain = p @ c.T / (c @ p @ c.T + r)
        self.gain = (float(gain[0, 0]), float(gain[1, 0]))
        """(speed, disturbance) gains of the innovation (measured minus predicted speed)."""
        self.reset()

    def reset(self) -> None:
        self.speed: float | None = None
        self.disturbance = 0.0
        self._command = 0.0
        self._own = 0.0

    def update(self, speed: float) -> float:
        """Correct with the speed measured at the end of a control step; returns the
        disturbance estimate [m/s^2]. The first call only initialises the speed. A
        non-finite reading (a lost measurement) is a step without a correction: the speed
        is predicted on, so that the next reading is compared with a prediction of its own
        step (not read, one step late, as a disturbance)."""
        if self.speed is None:
            if math.isfinite(speed):
                self.speed = float(speed)
            return self.disturbance
        predicted = self.speed + self.period * (self.accel_gain * self._command
                                                + self.disturbance)
        if not math.isfinite(speed):
            self.speed = predicted
            return self.disturbance
        innovation = speed - predicted
        self.speed = predicted + self.gain[0] * innovation
        step = self.gain[1] * innovation
        # conditional integration: no winding further into a saturated command (a lower d
        # asks for more throttle); the MPC's own command, which the estimate moves: a
        # compensator's correction that takes the plant's off the bound does not free it
        at_top = self._own >= self.max_command - 1e-9
        at_bottom = self._own <= -self.max_command + 1e-9
        if not ((at_top and step < 0.0) or (at_bottom and step > 0.0)):
            bound = self.config.max_disturbance
            self.disturbance = min(bound, max(-bound, self.disturbance + step))
        return self.disturbance

    def sent(self, command: float) -> None:
        """The normalised acceleration command the MPC sent for the coming control step (the
        plant's too, unless :meth:`applied` says otherwise)."""
        self._command = self._own = float(command)

    def applied(self, command: float) -> None:
        """The command the plant got for the coming control step, the MPC's plus a
        compensator's correction: the prediction uses it; the anti-windup still reads the
        MPC's own (:meth:`sent`)."""
        self._command = float(command)

    def bandwidth(self) -> float:
        """[1/s] The slower pole's rate of the filter's error dynamics (how fast the estimate
        follows a step in the disturbance)."""
        a = np.array([[1.0, self.period], [0.0, 1.0]])
        k = np.array([[self.gain[0]], [self.gain[1]]])
        poles = np.linalg.eigvals(a - k @ np.array([[1.0, 0.0]]) @ a)
        return float(-math.log(max(abs(poles))) / self.period)


class SteeringGainEstimator:
    """The steering's effect on the path, as a gain: the vehicle turns as the kinematic
    bicycle would with ``tan(theta_eff) = k tan(theta)``, where ``theta_eff`` follows from the
    measured yaw rate r and speed v (``sin(beta) = r L_r / v``,
    ``tan(theta_eff) = (L / L_r) tan(beta)``). On soft soil the tyres slip sideways and k < 1
    (understeer: about 0.82 on terrain-1 at 3 m/s on the S-curve). Estimated by exponentially
    weighted least squares (memory ``memory_s``) from the steps at speeds above ``min_speed``,
    starting from k = 1 with the weight of one second of steering at ``min_steer``; limited to
    ``gain_range``.

    Not tuned on data: the agents' training path is straight and has no curve to tune on.
    The memory (5 s) is a quarter of the S-curve's half-period; the thresholds keep the
    ratio away from 0/0 (below 1 m/s and 0.01 rad the yaw rate is mostly noise).
    """

    def __init__(self, period: float = CONTROL_PERIOD, wheelbase: float = WHEELBASE,
                 rear_axle: float = REAR_AXLE, memory_s: float = 5.0, min_speed: float = 1.0,
                 min_steer: float = 0.01, gain_range: tuple[float, float] = (0.3, 1.5)) -> None:
        self.forget = math.exp(-period / check_range("memory_s", memory_s, 0.0, None,
                                                     low_open=True, unit="s"))
        self.wheelbase, self.rear_axle = wheelbase, rear_axle
        self.min_speed, self.min_steer = min_speed, min_steer
        self.gain_range = gain_range
        self.prior = min_steer ** 2 / period  # one second of steering at min_steer
        self.reset()

    def reset(self) -> None:
        self.sxx = 0.0
        self.sxy = 0.0
        self.gain = 1.0

    def update(self, speed: float, yaw_rate: float, steer: float) -> float:
        """One control step's measurement; returns the estimate of k."""
        if speed > self.min_speed and abs(steer) > self.min_steer and math.isfinite(yaw_rate):
            sin_beta = min(1.0, max(-1.0, yaw_rate * self.rear_axle / speed))
            y = self.wheelbase / self.rear_axle * math.tan(math.asin(sin_beta))
            x = math.tan(steer)
            self.sxx = self.forget * self.sxx + x * x
            self.sxy = self.forget * self.sxy + x * y
            k = (self.sxy + self.prior) / (self.sxx + self.prior)
            self.gain = min(self.gain_range[1], max(self.gain_range[0], k))
        return self.gain


class OffsetFreeMPCController(MPCController):
    """The MPC (:class:`~ac2mpc.control.mpc.MPCController`, same constraints, horizon and
    solver) predicting with the observer's disturbance estimate."""

    name = "offset-free-mpc"

    def __init__(self, path, profile, config: MPCConfig | None = None,
                 observer: ObserverConfig | None = None, brake_command: float = -0.5,
                 control_period: float = CONTROL_PERIOD, steering: bool = True) -> None:
        cfg = config or MPCConfig()
        self.observer = DisturbanceObserver(observer, control_period,
                                            max_command=cfg.max_accel)
        self.steering = (SteeringGainEstimator(control_period, cfg.wheelbase, cfg.rear_axle)
                         if steering else None)
        """The steering-gain estimate (None: the speed disturbance only)."""
        super().__init__(path, profile, cfg, brake_command, control_period)

    def reset(self) -> None:
        super().reset()
        self.observer.reset()
        if self.steering is not None:
            self.steering.reset()
        self.disturbances: list[float] = []
        """The speed disturbance estimate used at each control step [m/s^2]."""
        self.steer_gains: list[float] = []
        """The steering gain used at each control step."""

    def _model_correction(self, measurement) -> tuple[float, float]:
        m = measurement
        d = self.observer.update(m.speed)
        k = 1.0 if self.steering is None else self.steering.update(m.speed, m.yaw_rate,
                                                                   m.steer)
        self.disturbances.append(d)
        self.steer_gains.append(k)
        return d / self.observer.accel_gain, k

    def _sent(self, accel: float) -> None:
        self.observer.sent(accel)

    def applied(self, pedal: float) -> None:
        """The throttle the plant got this step (module docstring): the observer predicts
        the coming step with it instead of the MPC's own command."""
        self.observer.applied(pedal)


__all__ = ["DisturbanceObserver", "ObserverConfig", "OffsetFreeMPCController",
           "SteeringGainEstimator"]
