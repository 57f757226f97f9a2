"""The offset-free MPC: its disturbance observer, offset removal on a plant with a known
resistance, and its real-time iteration against a converged solve of the augmented problem."""

import math

import numpy as np
import pytest

from ac2mpc.bicycle import ACCEL_GAIN
from ac2mpc.control.bases import BASES, make_base
from ac2mpc.control.mpc import BicycleMPC, ConvergedReference, MPCConfig, MPCController
from ac2mpc.control.offset_free import DisturbanceObserver, ObserverConfig, OffsetFreeMPCController
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.errors import ParameterError
from ac2mpc.scenarios import s_curve_path
from ac2mpc.vehicle.kinematic import KinematicPlant


def test_observer_converges_to_a_constant_injected_acceleration_bias():
    # the augmented model itself, with a constant command and a bias of -0.8 m/s^2: the
    # estimate must settle on the injected value (the filter's error dynamics are stable, so
    # the answer is exact up to the decay of the initial error)
    obs = DisturbanceObserver(ObserverConfig(), period=0.1)
    bias, command, v = -0.8, 0.3, 0.0
    obs.update(v)
    for _ in range(400):  # 40 s, about 28 time constants at the default 0.71 1/s
        obs.sent(command)
        v += 0.1 * (ACCEL_GAIN * command + bias)
        d = obs.update(v)
    assert d == pytest.approx(bias, abs=1e-6)
    assert obs.bandwidth() > 0.0


def test_the_observer_gain_is_the_kalman_filters():
    # the steady-state gain of the filter on [v, d] (speed measured, the disturbance a
    # random walk) is the limit of the time-varying Kalman filter's gain: iterate it
    cfg = ObserverConfig()
    obs = DisturbanceObserver(cfg, period=0.1)
    a = np.array([[1.0, 0.1], [0.0, 1.0]])
    c = np.array([[1.0, 0.0]])
    q = np.diag([0.0, cfg.disturbance_walk ** 2])
    p = np.eye(2)
    for _ in range(5000):
        p = a @ p @ a.T + q  # predict
        gain = p @ c.T / (c @ p @ c.T + cfg.speed_noise ** 2)
        p = (np.eye(2) - gain @ c) @ p  # correct
    assert obs.gain == pytest.approx((gain[0, 0], gain[1, 0]), rel=1e-6)


def test_a_lost_speed_reading_is_predicted_through():
    # the model itself with a bias; one reading lost (NaN) while the vehicle accelerates:
    # the speed is predicted on over that step, so the next reading adds no false
    # disturbance (compared one step late, the step's speed change of 0.17 m/s would be)
    def run(lost: int | None) -> float:
        obs = DisturbanceObserver(ObserverConfig(), period=0.1)
        v, bias = 0.0, -0.8
        obs.update(v)
        for k in range(30):
            obs.sent(0.5)
            v += 0.1 * (ACCEL_GAIN * 0.5 + bias)
            d = obs.update(math.nan if k == lost else v)
        return d

    clean, lost = run(None), run(10)
    # the lost step only lacks one correction: 0.008 m/s^2 apart 20 steps later (measured),
    # against 0.073 with the stale speed compared one step late
    assert abs(lost - clean) < 0.02


def test_observer_does_not_wind_up_against_a_saturated_command():
    # full throttle and the vehicle does not move (stuck in its settling hole): a lower
    # estimate would only ask for more throttle, which there is not
    obs = DisturbanceObserver(ObserverConfig(), period=0.1)
    obs.update(0.0)
    for _ in range(50):
        obs.sent(1.0)
        d = obs.update(0.0)
    assert d == 0.0
    # nor when a compensator takes the plant's command just off the bound: the MPC's own
    # command is still there (the prediction uses the plant's)
    for _ in range(50):
        obs.sent(1.0)
        obs.applied(0.998)
        d = obs.update(0.0)
    assert d == 0.0
    # below the bound the same innovation does move it
    obs.sent(0.5)
    assert obs.update(0.0) < 0.0


@pytest.mark.parametrize("bias", [-0.8, -0.3, 0.4])
def test_offset_free_mpc_removes_the_offset_of_a_known_constant_resistance(bias,
                                                                          drive_speeds):
    path, profile = ReferencePath.straight(), SpeedProfile.constant(3.0)
    plain = drive_speeds(MPCController(path, profile), KinematicPlant(accel_bias=bias), 400)
    of = drive_speeds(OffsetFreeMPCController(path, profile), KinematicPlant(accel_bias=bias),
                      400)
    # the MPC alone holds an offset proportional to the resistance (its input weight against
    # its speed weight), the offset-free one none: 1e-3 m/s after 30 s, as the issue asks
    assert abs(plain[-1] - 3.0) > 0.05
    assert np.max(np.abs(of[300:] - 3.0)) < 1e-3


def test_offset_free_mpc_without_disturbance_is_the_mpc(drive_speeds):
    # on its own model the estimate stays at zero and the commands are the MPC's
    path, profile = s_curve_path(), SpeedProfile.constant(4.0)
    a = drive_speeds(MPCController(path, profile), KinematicPlant(), 150)
    of = OffsetFreeMPCController(path, profile)
    b = drive_speeds(of, KinematicPlant(), 150)
    assert np.max(np.abs(np.array(of.disturbances))) < 1e-9
    assert np.max(np.abs(a - b)) < 1e-9



@pytest.mark.parametrize("told", [True, False])
def test_the_observer_estimates_the_plant_from_the_command_it_got(told):
    """A compensator adds a constant 0.1 to the offset-free MPC's throttle on the kinematic
    plant with a known resistance of -0.8 m/s^2. Told the applied command (``applied``, as
    AC2MPC does), the observer estimates the plant's resistance, -0.8; not told, it reads the
    correction's 5 x 0.1 m/s^2 as part of the disturbance (-0.3) and cancels it."""
    path, profile = ReferencePath.straight(), SpeedProfile.constant(3.0)
    ctl, plant = OffsetFreeMPCController(path, profile), KinematicPlant(accel_bias=-0.8)
    m = plant.reset()
    ctl.reset()
    for _ in range(400):  # 40 s: about 28 time constants of the estimate (0.71 1/s)
        pedal = min(1.0, ctl.act(m).pedal + 0.1)
        if told:
            ctl.applied(pedal)
        m = plant.step(pedal, 0.0)
    expected = -0.8 if told else -0.8 + ACCEL_GAIN * 0.1
    assert ctl.disturbances[-1] == pytest.approx(expected, abs=1e-4)
    if told:  # the MPC's plan assumes no correction: a steady one moves the speed, as a
        # steady resistance moves the plain MPC's (the compensator learns what to add)
        assert m.speed - 3.0 > 0.1
    else:  # cancelled, as any disturbance: no offset
        assert m.speed == pytest.approx(3.0, abs=1e-3)

def test_rti_of_the_augmented_problem_matches_a_converged_solve():
    # the RTI solves the augmented problem in the shifted input a' = a + d/5; the converged
    # reference has the disturbance literally in its dynamics and cost (mpc.ConvergedReference)
    path = s_curve_path()
    ctl = OffsetFreeMPCController(path, SpeedProfile.constant(4.0))
    reference = ConvergedReference(ctl.config)
    plant = KinematicPlant(accel_bias=-0.6)
    m = plant.reset()
    ctl.reset()
    devs = []
    for k in range(150):
        c = ctl.act(m)
        if k >= 5:
            r = ctl.last_references
            x0 = np.array([m.x, m.y, m.yaw, m.steer, m.speed])
            offset = ctl.disturbances[-1] / ACCEL_GAIN
            conv = reference.solve(x0, r.states, r.controls, accel_offset=offset)
            assert conv.ok
            devs.append(float(np.max(np.abs(conv.u0 - np.array([c.pedal, c.steer_rate])))))
        m = plant.step(c.pedal, c.steer_rate)
    assert min(ctl.disturbances[100:]) < -0.5  # the estimate is active, not near zero
    # RTI against converged, as for the MPC itself (test_mpc: 1e-3)
    assert max(devs) < 1e-3


@pytest.mark.parametrize("offset", [-0.3, 0.3])
def test_the_acceleration_bounds_move_with_the_offset(offset):
    # from 0.5 m/s towards 4 m/s the first controls sit on the bound |a| <= 1: solved in the
    # shifted input a' = a + offset, the bound on a' must be 1 + offset, so that the plant's
    # a stays within 1; against the converged solve with the disturbance in its dynamics
    path = ReferencePath.straight()
    ctl = OffsetFreeMPCController(path, SpeedProfile.constant(4.0))
    reference = ConvergedReference(ctl.config)
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.5])
    refs = ctl.references(0.0, 0.0)
    mpc = BicycleMPC(MPCConfig(mode="sqp"))
    sol = mpc.solve(x0, refs.states, refs.controls, accel_offset=offset)
    conv = reference.solve(x0, refs.states, refs.controls, accel_offset=offset)
    assert sol.ok and conv.ok
    assert sol.u0[0] == pytest.approx(1.0, abs=1e-6)  # on the plant's bound
    assert np.max(np.abs(sol.controls - conv.controls)) < 1e-5


def test_observer_settings_are_checked():
    with pytest.raises(ParameterError, match="disturbance_walk"):
        ObserverConfig(disturbance_walk=0.0)
    with pytest.raises(ParameterError, match="speed_noise"):
        ObserverConfig(speed_noise=-1.0)


@pytest.mark.parametrize("base", BASES)
def test_every_base_follows_a_new_profile(base, drive_speeds):
    path = ReferencePath.straight()
    ctl = make_base(base, path, SpeedProfile.constant(1.0))
    ctl.set_profile(SpeedProfile.constant(3.0))
    v = drive_speeds(ctl, KinematicPlant(accel_bias=-0.3), 300)
    # 3 m/s, not 1: within the MPC's steady offset (0.3 m/s for this resistance)
    assert abs(v[-1] - 3.0) < 0.35


def test_unknown_base_is_a_clear_error():
    with pytest.raises(ParameterError, match="base = 'lqr'"):
        make_base("lqr", ReferencePath.straight(), SpeedProfile.constant(1.0))


def lateral_errors(controller, plant, path, steps):
    m = plant.reset()
    controller.reset()
    s, errors = None, []
    for _ in range(steps):
        c = controller.act(m)
        m = plant.step(c.pedal, c.steer_rate)
        s, e = path.project(m.x, m.y, s)
        errors.append(abs(e))
    return np.array(errors)


def test_steering_gain_is_estimated_and_removes_the_understeer_error():
    # a kinematic plant that turns with atan(0.8 tan(theta)): the estimate must find 0.8
    # (exact data, so to within the prior's pull, 1%) and the lateral error on the S-curve
    # must drop well below the plain MPC's, which steers for a vehicle that turns more
    path, profile = s_curve_path(), SpeedProfile.constant(3.0)
    plain = lateral_errors(MPCController(path, profile), KinematicPlant(steer_gain=0.8), path,
                           300)
    of = OffsetFreeMPCController(path, profile)
    errors = lateral_errors(of, KinematicPlant(steer_gain=0.8), path, 300)
    assert of.steer_gains[-1] == pytest.approx(0.8, rel=0.01)
    # measured 0.016 m against the plain MPC's 0.28; with the steering rate's factor left
    # at 1 it is 0.076 m
    assert np.max(errors[100:]) < min(0.03, 0.5 * np.max(plain[100:]))
