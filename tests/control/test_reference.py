import math

import numpy as np
import pytest

from ac2mpc.control.reference import ReferenceGenerator, ReferencePath, SpeedProfile
from ac2mpc.errors import ParameterError
from ac2mpc.scenarios import resolve_path, resolve_profile, s_curve_path, varying_profile


def test_arc_length_heading_and_curvature_of_a_circle():
    r = 25.0
    a = np.linspace(0, math.pi, 400)
    path = ReferencePath(np.column_stack([r * np.sin(a), r - r * np.cos(a)]))
    assert path.length == pytest.approx(math.pi * r, rel=1e-4)
    x, y, heading, curv = path.point(path.length / 2)
    assert (x, y) == pytest.approx((r, r), abs=1e-3)
    assert heading == pytest.approx(math.pi / 2, abs=1e-3)
    assert curv == pytest.approx(1 / r, rel=1e-3)


def test_projection_gives_arc_length_and_signed_lateral_error():
    path = ReferencePath.straight(100.0)
    assert path.project(10.0, 2.0) == pytest.approx((10.0, 2.0))  # left of the path: +
    assert path.project(10.0, -1.5) == pytest.approx((10.0, -1.5))
    s, e = s_curve_path().project(30.0, 4.0 + 0.7)
    assert s == pytest.approx(30.0 + 0.6, abs=1.0) and e == pytest.approx(0.7, abs=0.05)


def test_the_lateral_error_is_the_distance_to_the_path_near_a_vertex():
    """On a path of few, long segments the heading blends from each segment's middle into
    the next one's; the lateral error is still the distance to the closest point (it once
    read the offset across the blended heading: 4.62 m for a point 5 m from a 90 deg
    corner's segment, 2.63 m for one 10.3 m off). Exact up to rounding: these are
    distances to straight segments."""
    corner = ReferencePath(np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]))
    assert corner.project(30.0, 5.0, s_hint=30.0) == pytest.approx((30.0, 5.0), abs=1e-12)
    assert corner.project(35.0, 3.0, s_hint=30.0) == pytest.approx((35.0, 3.0), abs=1e-12)
    # beyond the vertex on the outside of the left turn: right of the path, at the vertex
    s, e = corner.project(45.0, -5.0, s_hint=40.0)
    assert s == pytest.approx(40.0) and e == pytest.approx(-math.hypot(5.0, 5.0), abs=1e-12)
    # on the second segment, inside the turn (left of the path, which heads +y there)
    assert corner.project(37.0, 45.0, s_hint=85.0) == pytest.approx((85.0, 3.0), abs=1e-12)
    back = ReferencePath(np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 0.0]]))
    assert back.project(27.54, 10.32, s_hint=30.0) == pytest.approx((27.54, 10.32),
                                                                     abs=1e-12)


@pytest.mark.parametrize("shape", ["circle", "figure-8"])
def test_a_closed_path_starts_at_its_start_not_its_end(shape):
    """A closed path ends where it starts, and its end continues straight past the start:
    a run's first projection (no hint) once took the end there (a rotated circle's lateral
    error read 38 m at a vehicle 6 m off). It takes the earliest pass; later ones follow the
    hint (progress continues)."""
    t = np.linspace(0.0, 2 * math.pi, 201)
    rot = 0.5  # [rad] not along an axis
    if shape == "circle":
        x, y = 20 * np.sin(t), 20 - 20 * np.cos(t)
    else:
        x, y = 20 * np.sin(t), 10 * np.sin(2 * t)
    pts = np.column_stack([x * math.cos(rot) - y * math.sin(rot),
                           x * math.sin(rot) + y * math.cos(rot)])
    path = ReferencePath(pts)
    _, _, heading, _ = path.point(0.0)
    along = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-along[1], along[0]])
    # where a run starts: about at the start, a little behind or ahead of it, a little off
    for d, off in [(0.0, 0.0), (0.01, 0.0), (0.01, 0.05), (-0.3, 0.05), (0.5, -0.05)]:
        px, py = d * along + off * normal
        s, e = path.project(px, py)
        # behind the start: on its straight continuation backwards (s < 0)
        assert s == pytest.approx(d, abs=0.01) and abs(e) < 0.06, (d, off, s, e)
    # with a hint near the end, the end (a lap later)
    s, _ = path.project(0.01, 0.0, s_hint=path.length - 1.0)
    assert s > path.length - 1.0


def test_the_first_projection_of_a_point_off_a_single_pass_is_its_foot():
    """The earliest-pass rule above picks between passes, not between the points of one:
    its first version took the densely sampled path's own vertices just behind the foot (a
    point 5 m off a straight line projected 1 m early). Unhinted and hinted agree."""
    line = ReferencePath(np.column_stack([np.arange(-100, 201) * 0.1, np.zeros(301)]))
    assert line.project(0.0, 5.0) == pytest.approx((10.0, 5.0), abs=1e-9)
    a = np.linspace(0, 2 * math.pi, 2001)
    circle = ReferencePath(np.column_stack([20 * np.sin(a), 20 - 20 * np.cos(a)]))
    px, py = 18.0 * math.sin(0.9), 20 - 18.0 * math.cos(0.9)  # 2 m inside, at 18 m
    assert circle.project(px, py) == pytest.approx(circle.project(px, py, 18.0), abs=1e-9)
    assert circle.project(px, py)[0] == pytest.approx(18.0, abs=0.01)


def test_references_follow_the_position_based_speed_profile():
    profile = SpeedProfile(np.array([0.0, 10.0, 20.0]), np.array([2.0, 2.0, 6.0]))
    gen = ReferenceGenerator(ReferencePath.straight(), profile, stages=10, stage_dt=0.5)
    refs = gen(3.0, 0.4)
    assert refs.s == pytest.approx(3.0) and refs.lateral_error == pytest.approx(0.4)
    xs, v = refs.states[0], refs.states[4]
    assert xs[0] == pytest.approx(3.0)
    np.testing.assert_allclose(v, [profile(x) for x in xs])  # speed is a function of position
    # spacing matches the speed (midpoint rule), and grows where the profile accelerates
    gaps = np.diff(xs)
    expected = [0.5 * profile(x + 0.25 * profile(x)) for x in xs[:-1]]
    np.testing.assert_allclose(gaps, expected, rtol=1e-12)
    assert gaps[0] == pytest.approx(1.0) and gaps[-1] > 1.5
    assert refs.controls[0, -1] > 0.0  # feedforward acceleration


def test_references_restart_where_the_vehicle_actually_is():
    gen = ReferenceGenerator(ReferencePath.straight(), SpeedProfile.constant(5.0))
    first = gen(0.0, 0.0)
    # the vehicle made less progress than planned (2 m instead of 2.5 m in half a second)
    later = gen(2.0, 0.0)
    assert later.states[0, 0] == pytest.approx(2.0)
    assert later.states[0, 1] == pytest.approx(4.5)
    assert first.states[0, 1] == pytest.approx(2.5)


def test_profiles_and_paths_from_files(tmp_path):
    (tmp_path / "p.csv").write_text("s_m,v_mps\n0,1\n50,3\n")
    (tmp_path / "path.csv").write_text("x_m,y_m\n0,0\n10,0\n20,5\n")
    prof = resolve_profile(str(tmp_path / "p.csv"))
    assert prof(25.0) == pytest.approx(2.0)
    assert resolve_path(str(tmp_path / "path.csv")).length == pytest.approx(10 + math.hypot(10, 5))
    assert resolve_profile("constant:4.5")(1e4) == 4.5
    v = np.array([varying_profile()(s) for s in np.arange(0, 200, 0.5)])
    assert v.min() == pytest.approx(1.5, abs=1e-3) and v.max() == pytest.approx(3.5, abs=1e-3)


@pytest.mark.parametrize(
    ("text", "match"),
    [("s_m,v\n0,1\n", "columns s_m,v_mps"), ("s_m,v_mps\n0,1\n0,2\n", "increase"),
     ("s_m,v_mps\n0,-1\n", r"v_mps = -1 is outside the allowed range \[0, 40\]"),
     ("s_m,v_mps\n0,1\n5,fast\n", "line 3: column v_mps = 'fast' is not a number"),
     ("s_m,v_mps\n0,1\n5\n", "line 3: column v_mps = missing is not a number"),
     ("s_m,v_mps\n0,1\n5,2,7\n", "line 3: 3 values for the header's 2 columns")],
)
def test_bad_profile_files(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ParameterError, match=match):
        SpeedProfile.from_csv(f)


def test_a_spreadsheets_trailing_commas_are_no_values(tmp_path):
    f = tmp_path / "v.csv"
    f.write_text("s_m,v_mps,\n0,1,\n5,2,,\n")
    prof = SpeedProfile.from_csv(f)
    assert prof(0.0) == 1.0 and prof(5.0) == 2.0


def test_bad_specs():
    with pytest.raises(ParameterError, match="constant:V"):
        resolve_profile("constant:fast")
    with pytest.raises(ParameterError, match="path = 'zigzag'"):
        resolve_path("zigzag")
    with pytest.raises(ParameterError, match="at least 2 points"):
        ReferencePath(np.array([[0.0, 0.0]]))
