"""Courses: soil patches and grades. The file format and its errors, the plant on grades
(brakes, gravity, energy) and across soil boundaries (location-dependent soil, the gearbox)."""

import math

import numpy as np
import pytest

from ac2mpc.errors import DivergenceError, ParameterError
from ac2mpc.soil.course import Course, Segment, as_course
from ac2mpc.soil.params import PRESETS, RigidGround, resolve_terrain
from ac2mpc.vehicle.dynamics import P, S
from ac2mpc.vehicle.params import RPM
from ac2mpc.vehicle.plant import Plant

G = 9.81
RIGID = RigidGround()


def course(*segments, name="test"):
    return Course(tuple(Segment(*s) for s in segments), name=name)


def write(tmp_path, text, name="c.toml"):
    f = tmp_path / name
    f.write_text(text)
    return str(f)


# --- the format ---------------------------------------------------------------------------
def test_course_file_round_trip_and_geometry(tmp_path):
    f = write(tmp_path, """
[[segment]]
x_m = -10.0
soil = "terrain-1"
[[segment]]
x_m = 20.0
soil = "rigid"
grade_percent = 10.0
[[segment]]
x_m = 40.0
grade_percent = -8.0
[segment.soil]
bekker_kphi = 5e5
bekker_kc = 1e5
bekker_n = 0.7
mohr_cohesion = 0.0
mohr_friction_deg = 14.0
janosi_shear = 0.02
elastic_stiffness = 2e7
damping = 5e4
""")
    c = resolve_terrain(f)
    assert isinstance(c, Course) and len(c.segments) == 3
    assert c.segments[0].soil == PRESETS["terrain-1"] and c.segments[1].soil == RIGID
    assert c.segments[2].soil.bekker_kphi == 5e5
    # height: flat to 20, +2 m over 20 m, then down 8% (continuous, piecewise linear)
    assert c.height(0.0) == 0.0 and c.height(20.0) == 0.0
    assert c.height(40.0) == pytest.approx(2.0) and c.height(50.0) == pytest.approx(1.2)
    assert c.grade_percent(30.0) == 10.0 and c.soil_name(45.0).endswith("3")
    # distance along the surface and back
    s = c.arc_length(50.0)
    assert s == pytest.approx(20.0 + 20.0 * math.hypot(1, 0.1) + 10.0 * math.hypot(1, 0.08))
    assert c.x_of_arc(s) == pytest.approx(50.0)


@pytest.mark.parametrize("body, message", [
    ('[[segment]]\nx_m = 5.0\nsoil = "terrain-1"\n',
     "segment 1: x_m = 5 must be <= 0"),
    ('[[segment]]\nx_m = 0.0\nsoil = "terrain-1"\n[[segment]]\nx_m = 0.0\nsoil = "rigid"\n',
     "segment 2: x_m = 0 must be greater than the previous"),
    ('[[segment]]\nx_m = 0.0\nsoil = "terrain-1"\n[[segment]]\nx_m = -3.0\nsoil = "rigid"\n',
     "segment 2: x_m = -3 must be greater"),
    ('[[segment]]\nx_m = 0.0\nsoil = "mud"\n', "segment 1: soil = 'mud' is unknown"),
    ('[[segment]]\nx_m = 0.0\nsoil = "rigid"\ngrade_percent = 120.0\n',
     "segment 1: grade_percent = 120"),
    # beyond 1e15 m the arc lengths lost the vehicle's metres (it read x = 0 at 3 m/s)
    ('[[segment]]\nx_m = -1e300\nsoil = "rigid"\n[[segment]]\nx_m = 1e300\nsoil = "rigid"\n',
     "segment 1: x_m = -1e+300 m is outside the allowed range [-1e+07, 1e+07] m"),
    ('[[segment]]\nx_m = 0.0\nsoil = "rigid"\nslope = 3\n', "segment 1: unknown key(s) slope"),
    ('[[segment]]\nsoil = "rigid"\n', "segment 1: missing key x_m"),
    ('[[segment]]\nx_m = 0.0\nsoil = { bekker_kphi = 1.0 }\n', "segment 1: soil table"),
])
def test_bad_courses_are_clear_errors(tmp_path, body, message):
    escaped = (message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
               .replace("]", r"\]").replace("+", r"\+"))
    with pytest.raises(ParameterError, match=escaped):
        resolve_terrain(write(tmp_path, body))


def test_a_bad_course_exits_2_naming_segment_and_field(tmp_path, capsys):
    from ac2mpc.cli import main

    f = write(tmp_path, '[[segment]]\nx_m = 0.0\nsoil = "rigid"\ngrade_percent = -150\n')
    assert main(["simulate", "--throttle", "0.5", "--terrain", f, "--duration", "1", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the file, the segment and the field (the file was once left out of this one, of an
    # unknown soil's and of an inline soil's bad value)
    assert len(err) == 1 and f"course file {f!r}, segment 1: grade_percent = -150" in err[0]
    for body, field in (('soil = "mud"', "soil = 'mud' is unknown"),
                        ("soil = { bekker_kphi = 1e6, bekker_kc = 0, bekker_n = 1.1, "
                         "mohr_cohesion = 0, mohr_friction_deg = 61, janosi_shear = 0.02, "
                         "elastic_stiffness = 1e8, damping = 3e4 }",
                         "soil: mohr_friction_deg = 61 deg is outside")):
        f = write(tmp_path, f'[[segment]]\nx_m = 0.0\n{body}\n')
        assert main(["simulate", "--throttle", "0.5", "--terrain", f, "--duration", "1",
                     "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"course file {f!r}, segment 1: {field}" in err[0], err
    # the checks of the whole course (order, start) name the file too, not its stem
    f = write(tmp_path, '[[segment]]\nx_m = 0.0\nsoil = "rigid"\n'
                        '[[segment]]\nx_m = -5.0\nsoil = "terrain-1"\n')
    assert main(["simulate", "--throttle", "0.5", "--terrain", f, "--duration", "1", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"course file {f!r}, segment 2: x_m = -5 must be greater" in err[0]


def test_one_segment_course_is_bit_identical_to_the_uniform_soil(tmp_path):
    one = resolve_terrain(write(tmp_path, '[[segment]]\nx_m = 0.0\nsoil = "terrain-2"\n'))
    a, b = Plant(PRESETS["terrain-2"]), Plant(one)
    for k in range(60):
        a.step(0.6, 0.03 if k < 30 else -0.03)
        b.step(0.6, 0.03 if k < 30 else -0.03)
        assert np.array_equal(a.state, b.state)


# --- grades on rigid ground -----------------------------------------------------------------
def hill(grade):
    return course((-20.0, RIGID, grade))


def test_braked_vehicle_stands_on_80_percent_and_slides_on_100():
    # all-wheel braking holds up to tan(theta) = mu = 0.9 (a 90% grade)
    moved = {}
    for grade in (80.0, 100.0):
        plant = Plant(hill(grade), settled=True)
        for _ in range(20):
            plant.step(-1.0)
        x0 = plant.measurement().x
        for _ in range(30):
            m = plant.step(-1.0)
        moved[grade] = (m.x - x0, m.speed)
    # 80%: a creep of the regularised brake (its torque grows over |omega| < 0.05 rad/s),
    # millimetres per second, not a slide
    assert abs(moved[80.0][1]) < 0.02 and abs(moved[80.0][0]) < 0.05
    # 100%: sliding, and gaining speed (about 2 m/s^2 on the tyres' sliding friction)
    assert moved[100.0][1] < -3.0 and moved[100.0][0] < -5.0


def effective_mass(plant):
    """Translating mass plus the rotating parts (wheels, axles, driveline in the current
    gear) referred to the wheel's rolling radius: the kinetic energy's factor."""
    p = plant._p
    ratio = p[P.GEAR + int(plant.state[S.GEAR]) - 1]
    kf = p[P.KF]
    ct, cds, cax = 1 / (4 * kf * ratio), 1 / (4 * kf), 1 / (2 * kf)
    jt = p[P.JT] * ct * ct + (p[P.JDS] + p[P.JCB]) * cds * cds
    jax = p[P.JAS] * cax * cax + p[P.JAB] * 0.25
    j_total = 16 * jt + 8 * jax + 4 * p[P.JW]  # sum of the 4x4 driveline matrix
    r_roll = p[P.TR] - 0.01  # rolling radius under the static load (~3 cm deflection / 3)
    return p[P.MTOT] + j_total / r_roll ** 2


def coast_down(plant, v0, steps):
    """Decelerations of the vehicle set rolling at v0 with the engine stopped, throttle 0."""
    plant.state[S.U] = v0
    plant.state[S.OMEGA:S.OMEGA + 4] = v0 / (plant._p[P.TR] - 0.01)
    u = [v0]
    for _ in range(steps):
        u.append(plant.step(0.0).speed)
    return np.array(u)


def test_released_on_a_descent_accelerates_with_gravity_less_losses():
    grade = -10.0
    theta = math.atan(grade / 100.0)
    plant = Plant(hill(grade), settled=True)
    u = [0.0] + [plant.step(0.0).speed for _ in range(10)]  # the first second, from rest
    accel = (u[-1] - u[0]) / 1.0
    # the rolling losses on flat ground over the same speeds (engine stopped, first gear)
    flat = Plant(RIGID, settled=True)
    v = coast_down(flat, u[-1], 10)
    loss = (v[0] - v[-1]) / 1.0
    m_eff = effective_mass(plant)
    expected = plant._p[P.MTOT] * G * math.sin(-theta) / m_eff - loss
    # g sin(theta) = 0.98 m/s^2 acts on the translating mass only; the driveline in first
    # gear adds half the vehicle's mass in inertia. 10%: the rolling radius and the losses'
    # speed dependence are approximated
    assert accel == pytest.approx(expected, rel=0.10)
    assert accel < G * math.sin(-theta)


def test_coasting_up_a_grade_stops_where_the_energy_runs_out():
    grade, v0 = 15.0, 3.0
    theta = math.atan(grade / 100.0)
    plant = Plant(hill(grade), settled=True)
    m_eff = effective_mass(plant)
    u = coast_down(plant, v0, 40)
    stop = int(np.argmax(u <= 0.0)) if np.any(u <= 0.0) else len(u) - 1
    x_stop = plant.course.arc_length(plant.ground_x(0.0))  # 0: the start
    distance = sum(0.5 * (u[k] + u[k + 1]) * 0.099 for k in range(stop))
    flat = Plant(RIGID, settled=True)
    v = coast_down(flat, v0, 10)
    loss_force = m_eff * (v[0] - v[-1]) / 0.99  # the flat-ground losses as a force
    # energy: 1/2 m_eff v0^2 = (m g sin(theta) + losses) d (within 10%)
    expected = 0.5 * m_eff * v0 ** 2 / (plant._p[P.MTOT] * G * math.sin(theta) + loss_force)
    assert x_stop == 0.0 and stop < len(u) - 1
    assert distance == pytest.approx(expected, rel=0.10)
    # and the translating-mass-only estimate v0^2 / (2 g sin(theta)) is exceeded: the
    # rotating parts carry energy too
    assert distance > v0 ** 2 / (2 * G * math.sin(theta))


# --- grades and soils -------------------------------------------------------------------------
@pytest.mark.parametrize("soil", list(PRESETS))
def test_full_throttle_up_a_grade_is_slower_than_on_flat_soil(soil):
    speeds = {}
    for grade in (0.0, 10.0):
        plant = Plant(course((-20.0, PRESETS[soil], grade)))
        for _ in range(100):
            m = plant.step(1.0)
        speeds[grade] = m.speed
    # slower by more than the 1e-3 the runs' noise could give; on terrain-1 and -2 the
    # vehicle runs at first gear's top engine speed and loses only 5%, on terrain-3 more
    assert speeds[10.0] < 0.97 * speeds[0.0]


def test_soil_boundary_moves_the_speed_to_the_new_soils_and_the_gearbox_rules_the_return():
    def final(terrain, throttle=0.4, seconds=35.0):
        plant = Plant(terrain)
        for _ in range(int(seconds * 10)):
            m = plant.step(throttle)
        return plant, m

    t1, t3 = PRESETS["terrain-1"], PRESETS["terrain-3"]
    _, v1 = final(t1)
    _, v3 = final(t3)
    onto3, m13 = final(course((-5.0, t1, 0.0), (40.0, t3, 0.0)))
    # onto the faster soil: the uniform terrain-3 speed at this throttle (15%)
    assert m13.x > 60.0
    assert m13.speed == pytest.approx(v3.speed, rel=0.15)
    # back onto terrain-1 from terrain-3: the gearbox keeps the gear it arrived in while the
    # turbine turns above the down-shift speed, so the speed is not terrain-1's uniform one
    onto1, m31 = final(course((-5.0, t3, 0.0), (40.0, t1, 0.0)))
    uniform1, _ = final(t1)
    gear = int(onto1.state[S.GEAR])
    turbine = onto1._ddiag[0 + 1] / RPM  # D.TC_OUT, rpm
    if gear > int(uniform1.state[S.GEAR]):
        assert turbine > onto1.vehicle.powertrain.downshift_rpm
        assert m31.speed > v1.speed + 0.5
    assert m31.x > 60.0


def test_mixed_soil_under_a_wheel_takes_each_nodes_own_soil():
    # a boundary at 0.1 m lies under the front wheels from the start: their loads settle
    # between the two uniform soils' (node by node mixing, not one soil per wheel)
    t1, t3 = PRESETS["terrain-1"], PRESETS["terrain-3"]
    sink = {}
    for name, terrain in (("t1", t1), ("t3", t3)):
        plant = Plant(terrain)
        for _ in range(15):
            plant.step(-1.0)
        sink[name] = plant.internals().sinkage[0]
    front_x = Plant(t1).vehicle.corner_positions()[0, 0]
    mixed = Plant(course((-5.0, t1, 0.0), (front_x, t3, 0.0)))
    for _ in range(15):
        mixed.step(-1.0)
    s = mixed.internals().sinkage[0]
    assert min(sink.values()) < s < max(sink.values())


def test_a_split_of_one_soil_changes_nothing_at_the_boundary_behind():
    """A wheel whose patch reaches a boundary behind it (terrain-3 | terrain-1) took one soil
    for all its nodes when the next segment's start, of the same soil, lay within its radius
    ahead: a split that changes nothing moved the speed by 2e-3 m/s. Now it changes the
    course's arithmetic only (1e-12 m/s measured: the segments' starts are sums)."""
    t1, t3 = PRESETS["terrain-1"], PRESETS["terrain-3"]
    speeds = []
    for extra in ((), ((10.3, t1, 0.0),)):
        plant = Plant(course((-20.0, t3, 0.0), (10.0, t1, 0.0), *extra))
        speeds.append([plant.step(0.4).speed for _ in range(100)])  # 9.9 s, past x = 10.3
    assert np.max(np.abs(np.subtract(*speeds))) < 1e-9


def test_as_course_wraps_uniform_terrains():
    c = as_course(PRESETS["terrain-1"])
    assert c.uniform and c.segments[0].grade_percent == 0.0
    assert as_course(RIGID).all_rigid
    with pytest.raises(ParameterError):
        as_course("terrain-1")


def test_trace_reports_the_ground_and_the_soils_crossed(tmp_path):
    from ac2mpc.control.open_loop import OpenLoop
    from ac2mpc.evaluation.rollout import rollout
    from ac2mpc.evaluation.trace import read_trace_csv
    from ac2mpc.soil.course import MIXED_COURSE

    plant = Plant(MIXED_COURSE)
    result = rollout(plant, OpenLoop(throttle=0.6, control_period=plant.control_period), 25.0)
    result.trace.write_csv(tmp_path / "t.csv")
    tr = read_trace_csv(tmp_path / "t.csv")
    assert tr["x_m"][-1] > 70.0  # over the whole course
    # the height and grade under the vehicle are the course's (6 significant digits in the
    # file), and the soils follow the segments in order
    expected = [MIXED_COURSE.height(x) for x in tr["x_m"]]
    assert np.allclose(tr["ground_height_m"], expected, atol=1e-4)
    assert tr["ground_height_m"].max() == pytest.approx(2.0, abs=0.05)
    assert set(tr["grade_percent"]) == {0.0, 10.0, -10.0}
    assert result.trace.soils_crossed() == ["terrain-1", "terrain-2", "terrain-3", "terrain-1"]
    assert list(tr["soil_rear"][:3]) == ["terrain-1"] * 3


def test_a_runaway_down_a_slope_is_not_called_an_integration_error():
    """Beyond 40 m/s the plant stops the run; on a course with grades that is a vehicle
    sliding down a slope steeper than the soil holds (seen: 60% on terrain-2), which the
    message once blamed on the integration alone."""
    for terrain, slope in ((hill(60.0), True), (PRESETS["terrain-2"], False)):
        plant = Plant(terrain, settled=isinstance(terrain, Course))
        plant.state[S.U] = 41.0
        with pytest.raises(DivergenceError, match="exceeds 40 m/s") as err:
            plant._check_plausible()
        assert ("slope" in str(err.value)) == slope, str(err.value)
