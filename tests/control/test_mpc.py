"""The MPC: C1 tracking, agreement with a converged IPOPT solve, robustness, C2 vs C3."""

import math

import numpy as np
import pytest

from ac2mpc.bicycle import WHEELBASE
from ac2mpc.control.mpc import QP_SOLVERS, ConvergedReference, MPCConfig, MPCController
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.evaluation.simulation import SimulationSetup, make_plant, run_tracking
from ac2mpc.scenarios import s_curve_path
from ac2mpc.signals import Measurement
from ac2mpc.soil.params import PRESETS, RigidGround
from ac2mpc.vehicle.kinematic import KinematicPlant


def test_c1_constant_speed_from_rest_on_the_kinematic_plant(drive):
    ctl = MPCController(ReferencePath.straight(), SpeedProfile.constant(10.0))
    rows = drive(ctl, KinematicPlant(), 120)
    for m, _ in rows:
        if m.t >= 5.0:
            assert abs(m.speed - 10.0) < 0.05, m
    assert ctl.stats.fallbacks == 0


def test_c1_curved_path_tracking_respects_every_constraint(drive):
    path = s_curve_path()
    cfg = MPCConfig()
    ctl = MPCController(path, SpeedProfile.constant(5.0), cfg)
    plant = KinematicPlant()
    rows = drive(ctl, plant, 300)
    lateral = []
    s = None
    for m, c in rows:
        s, e = path.project(m.x, m.y, s)
        lateral.append(abs(e))
        assert m.speed >= 0.0
        assert abs(m.steer) <= cfg.max_steer + 1e-12
        # lateral acceleration of the bicycle (1e-3 m/s^2: the plant integrates at 3 ms what
        # the MPC enforces at its 0.5 s stage nodes)
        assert abs(m.speed**2 * math.tan(m.steer) / WHEELBASE) <= cfg.max_lateral_accel + 1e-3
        assert abs(c.pedal) <= cfg.max_accel and abs(c.steer_rate) <= cfg.max_steer_rate
    assert max(lateral) < 0.2
    assert ctl.stats.fallbacks == 0


def rti_deviation(path, speed, steps=200, warmup=5):
    ctl = MPCController(path, SpeedProfile.constant(speed))
    reference = ConvergedReference(ctl.config)
    plant = KinematicPlant()
    m = plant.reset()
    ctl.reset()
    devs, saturated = [], 0
    for k in range(steps):
        c = ctl.act(m)
        if k >= warmup:
            r = ctl.last_references
            x0 = np.array([m.x, m.y, m.yaw, m.steer, m.speed])
            conv = reference.solve(x0, r.states, r.controls, guess=ctl.last_solution)
            assert conv.ok
            devs.append(float(np.max(np.abs(conv.u0 - np.array([c.pedal, c.steer_rate])))))
        saturated += abs(c.steer_rate) >= ctl.config.max_steer_rate - 1e-9
        m = plant.step(c.pedal, c.steer_rate)
    return max(devs), saturated


def test_rti_matches_a_converged_ipopt_solve_in_an_easy_case():
    dev, _ = rti_deviation(ReferencePath.straight(), 8.0, steps=80)
    assert dev < 1e-3


def test_rti_matches_ipopt_while_the_steering_rate_saturates(sharp_turn):
    dev, saturated = rti_deviation(sharp_turn, 4.5, steps=220)
    assert saturated >= 15  # the case really saturates the steering rate, for many steps
    assert dev < 1e-3


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_no_qp_solver_gives_an_accepted_wrong_answer(solver, sharp_turn):
    # From a state entering the turn with references that saturate the steering rate: a
    # solver's answer is either accepted and equal to IPOPT's converged solution, or
    # rejected by the MPC's own check (qrqp returns infeasible points reporting success).
    cfg = MPCConfig(mode="sqp", qp_solver=solver)
    ctl = MPCController(sharp_turn, SpeedProfile.constant(6.0), cfg)
    refs = ctl.references(31.0, 0.5)
    x0 = np.array([31.0, 0.5, 0.1, 0.02, 5.0])
    sol = ctl.mpc.solve(x0, refs.states, refs.controls)
    conv = ConvergedReference(cfg).solve(x0, refs.states, refs.controls)
    assert conv.ok
    if solver == "daqp":
        assert sol.ok  # the default solver must solve it
    if sol.ok:
        assert np.max(np.abs(sol.controls - conv.controls)) < 1e-5
        assert np.max(np.abs(sol.states - conv.states)) < 1e-5
    else:
        assert np.all(np.isnan(sol.u0))


def bad_measurement(**kw):
    base = dict(t=1.0, x=0.0, y=0.0, yaw=0.0, speed=3.0, yaw_rate=0.0, steer=0.0, accel=0.0)
    base.update(kw)
    return Measurement(**base)


@pytest.mark.parametrize("kw", [dict(speed=math.nan), dict(x=math.inf), dict(yaw=math.nan)])
def test_non_finite_measurement_gives_a_counted_fallback(kw):
    ctl = MPCController(ReferencePath.straight(), SpeedProfile.constant(5.0))
    ctl.act(bad_measurement())
    assert ctl.stats.fallbacks == 0
    cmd = ctl.act(bad_measurement(**kw))
    assert ctl.stats.fallbacks == 1 and ctl.stats.failures == 1
    # first the shifted previous plan, and the bounds always hold
    assert abs(cmd.pedal) <= 1.0 and abs(cmd.steer_rate) <= 0.05
    assert cmd.pedal == pytest.approx(ctl._plan[0, 1])


def test_wildly_infeasible_state_falls_back_then_brakes():
    ctl = MPCController(s_curve_path(), SpeedProfile.constant(5.0))
    # 40 m/s with the wheels at full lock: the lateral-acceleration limit cannot be met
    bad = bad_measurement(speed=40.0, steer=0.57, x=20.0, y=1.0)
    commands = [ctl.act(bad) for _ in range(15)]
    assert ctl.stats.failures == 15 and ctl.stats.fallbacks == 15
    assert ctl.stats.braking_fallbacks == 15  # no previous plan: brake
    for c in commands:
        assert c.pedal == pytest.approx(-0.5) and c.steer_rate == 0.0


def test_an_exception_inside_the_solver_never_escapes(monkeypatch):
    ctl = MPCController(ReferencePath.straight(), SpeedProfile.constant(5.0))
    ctl.act(bad_measurement())

    def boom(*a, **k):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(ctl.mpc, "solve", boom)
    cmd = ctl.act(bad_measurement())
    assert ctl.stats.fallbacks == 1 and abs(cmd.pedal) <= 1.0


def delta_v(terrain, seconds=30.0):
    setup = SimulationSetup("mpc", "vehicle", terrain, SpeedProfile.constant(3.0),
                            ReferencePath.straight(), seconds)
    plant = make_plant("vehicle", terrain, 0)
    ctl = MPCController(setup.path, setup.profile, control_period=plant.control_period)
    _, metrics = run_tracking(plant, ctl, setup)
    return metrics["v_rms_error_mps"]


def test_c2_c3_soil_degrades_the_mpcs_speed_tracking():
    rigid = delta_v(RigidGround())
    soil = delta_v(PRESETS["terrain-1"])
    # the paper's motivating result: the kinematic model's mismatch on soil costs tracking
    assert soil > 1.25 * rigid, (rigid, soil)
