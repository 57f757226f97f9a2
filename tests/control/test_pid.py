import numpy as np
import pytest

from ac2mpc.control.pid import PIDController, PIDSpeed
from ac2mpc.scenarios import s_curve_path, varying_profile
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.kinematic import KinematicPlant
from ac2mpc.vehicle.plant import Plant


def test_anti_windup_keeps_the_integral_bounded_while_saturated():
    pid = PIDSpeed(kp=0.5, ki=0.2, dt=0.1)
    for _ in range(500):  # 50 s far below the reference: output saturated at +1
        assert pid(10.0, 0.0) == 1.0
    # without anti-windup the integral would be 500 m/s*s and keep the output at +1 for
    # tens of seconds after the error reverses; with it, the output drops at once
    assert pid.integral < 1.0 / pid.ki + 10.0 * 0.1
    assert pid(10.0, 12.0) < 1.0


@pytest.mark.parametrize("plant", [KinematicPlant(), Plant(PRESETS["terrain-1"])],
                         ids=["kinematic", "terrain-1"])
def test_pid_tracks_speed_and_path(plant):
    path, profile = s_curve_path(), varying_profile()
    ctl = PIDController(path, profile)
    m = plant.reset()
    ctl.reset()
    err, lat = [], []
    for k in range(300):
        c = ctl.act(m)
        m = plant.step(c.pedal, c.steer_rate)
        if k > 60:
            err.append(m.speed - profile(ctl.steering.s))
            lat.append(abs(ctl.steering.lateral_error))
    assert np.sqrt(np.mean(np.square(err))) < 0.5  # m/s, after the start-up
    assert max(lat) < 0.5  # m, with the steering rate limited to 0.05 rad/s
