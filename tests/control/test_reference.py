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


def _logged_circle(radius: float, length: float, spacing: float = 0.05,
                   rounding: int | None = 2) -> np.ndarray:
    """An arc sampled every ``spacing`` metres, its coordinates rounded to ``rounding``
    decimals (a GPS log's 1 cm)."""
    th = np.arange(0.0, length / radius, spacing / radius)
    pts = np.column_stack([radius * np.sin(th), radius * (1.0 - np.cos(th))])
    return pts if rounding is None else np.round(pts, rounding)


def test_smoothing_a_circle_gives_the_gaussians_known_radius():
    """Averaging a circle of radius R over arc-length offsets u with a kernel of variance
    s^2 scales every point's offset from the centre by E[cos(u / R)] = exp(-s^2 / (2 R^2));
    here s^2 = (sigma^2 + h^2 / 12) / f^2: the Gaussian's and the bins' (h = sigma / 8)
    variances, in the chords' length, which f = sin(a / 2R) / (a / 2R) makes shorter than
    the arcs a (the points are placed along chords 2 sigma long). Away from the ends (4 sigma
    + 1 m) the smoothed points lie on that circle: to 1e-4 m on the exact arc (its 5 cm
    chords lie up to 1.6e-5 m inside it, and the kernel's truncation at 4 sigma and its
    sampling at the bins leave 5e-5 m at sigma = 2), to 2e-3 m on the rounded log (its
    uniform rounding noise, std 3 mm per coordinate, averaged over ~16 points of the 5 cm
    log per sigma of its width). The points come sigma / 2 apart."""
    radius = 20.0
    for rounding, tol in ((None, 1e-4), (2, 2e-3)):
        raw = ReferencePath(_logged_circle(radius, 40.0, rounding=rounding), "arc")
        for sigma in (0.5, 1.0, 2.0):
            p = raw.smoothed(sigma)
            mid = (p.s > 4 * sigma + 1) & (p.s < p.length - 4 * sigma - 1)
            r = np.hypot(p.points[mid, 0], p.points[mid, 1] - radius)
            half = math.asin(sigma / radius)  # half the angle of a chord 2 sigma long
            f = math.sin(half) / half
            expected = radius * math.exp(-(sigma ** 2 + (sigma / 8) ** 2 / 12)
                                         / (2 * (f * radius) ** 2))
            assert np.abs(r - expected).max() < tol, (rounding, sigma)
            # the shrink itself is resolved: sigma^2 / (2 R) = 6 mm at sigma = 0.5
            assert abs(np.median(r) - radius) > 0.5 * sigma ** 2 / (2 * radius)
            assert np.median(np.diff(p.s)) == pytest.approx(sigma / 2, rel=0.01)


def test_smoothing_removes_a_logs_noise_curvature_and_keeps_a_line_straight():
    """Rounding a 5 cm log to 1 cm gives vertex curvatures of several 1/m (radii under the
    vehicle's 4.3 m turning circle); smoothed by sigma = 1 m the curvature is the arc's 0.05
    1/m to 2e-3 (the residual noise: 3 mm over sigma, differentiated twice) and a rounded
    straight log is straight to 5 mm (the rounding's 3 mm std averaged) with curvature under
    2e-3 1/m, ends included (the local-linear fit at the ends)."""
    raw = ReferencePath(_logged_circle(20.0, 40.0), "arc")
    assert np.abs(raw.vertex_curvature).max() > 1.0
    p = raw.smoothed(1.0)
    mid = (p.s > 5.0) & (p.s < p.length - 5.0)
    assert np.abs(p.vertex_curvature[mid] - 0.05).max() < 2e-3
    x = np.arange(0.0, 50.0, 0.05)
    line = ReferencePath(np.round(np.column_stack([x, 0.3 * x]), 2), "line").smoothed(1.0)
    off = (line.points[:, 1] - 0.3 * line.points[:, 0]) / math.hypot(1.0, 0.3)
    assert np.abs(off).max() < 5e-3
    assert np.abs(line.vertex_curvature).max() < 2e-3
    assert line.length == pytest.approx(math.hypot(49.95, 0.3 * 49.95), abs=0.01)


def test_a_logged_lap_is_smoothed_round_the_loop_and_stays_closed():
    """A lap of a 20 m circle, logged every 5 cm to 1 cm and ending 0.5 m short of its start
    (the logger stopped early), smoothed by 1 m: one closed loop, on the known radius R
    exp(-sigma^2 / 2R^2) to 2e-3 m everywhere, its ends and the gap included (the tolerance
    of the arc's test; smoothed as an open path, its ends would bend straight: curvature
    0.027 there against 0.05), and curvature within 4e-3 of 0.05 1/m (residual noise). An
    out-and-back path that ends at its start heading back is not a lap."""
    radius = 20.0
    lap = _logged_circle(radius, 2 * math.pi * radius - 0.5)
    p = ReferencePath(lap, "lap").smoothed(1.0)
    assert np.array_equal(p.points[0], p.points[-1])
    r = np.hypot(p.points[:, 0], p.points[:, 1] - radius)
    assert np.abs(r - radius * math.exp(-1.0 / (2 * radius ** 2))).max() < 2e-3
    assert np.abs(p.vertex_curvature[1:-1] - 0.05).max() < 4e-3
    # a lap that ran 0.95 m past its start is cut back to it (a wrapped spur bent it to
    # curvature 0.18), and a closed square whose first point is a corner is a loop too
    over = ReferencePath(_logged_circle(radius, 2 * math.pi * radius + 0.95), "over")
    p = over.smoothed(1.0)
    assert np.array_equal(p.points[0], p.points[-1])
    assert np.abs(p.vertex_curvature[1:-1] - 0.05).max() < 4e-3
    square = ReferencePath(np.array([[0, 0], [50, 0], [50, 50], [0, 50], [0, 0]]), "sq")
    p = square.smoothed(1.0)
    assert np.array_equal(p.points[0], p.points[-1]) and p.points[0, 0] > 0.3  # rounded
    x = np.arange(0.0, 50.0, 0.05)
    there_and_back = np.r_[np.column_stack([x, 0 * x]), np.column_stack([x[::-1], 0 * x + 0.5])]
    q = ReferencePath(there_and_back, "back").smoothed(1.0)
    assert math.dist(q.points[0], q.points[-1]) > 0.4  # its ends kept apart


def test_a_log_noisier_than_its_spacing_is_smoothed_by_its_length_not_its_zigzag():
    """A 1 km straight line logged every centimetre with 0.5 m of noise across it: the
    polyline's own length is 56 km, so a Gaussian along it would average millimetres of the
    line. Placed along a thinned copy (points 2 sigma apart) and smoothed by 20 m, it is the
    line again: 1,000 m long to 1 m, within 0.1 m of it (0.5 m of noise averaged over the
    ~5,000 points a sigma holds: 7 mm; the ends, fitted on one side, 0.03 m), its tightest
    radius over 1 km."""
    x = np.arange(0.0, 1000.0, 0.01)
    noisy = np.column_stack([x, np.random.default_rng(0).normal(0.0, 0.5, len(x))])
    raw = ReferencePath(noisy, "noisy")
    assert raw.length > 50_000
    p = raw.smoothed(20.0)
    assert p.length == pytest.approx(1000.0, abs=1.0)
    assert np.abs(p.points[:, 1]).max() < 0.1
    assert 1.0 / np.abs(p.vertex_curvature).max() > 1000.0


def test_smoothing_specs_and_bad_widths(tmp_path):
    f = tmp_path / "log.csv"
    np.savetxt(f, _logged_circle(20.0, 40.0), delimiter=",", header="x_m,y_m", comments="",
               fmt="%.2f")
    p = resolve_path(f"smoothed:1.0:{f}")
    assert p.name == "log (smoothed, 1 m)"
    assert np.array_equal(p.points, ReferencePath.from_csv(f).smoothed(1.0).points)
    assert resolve_path("smoothed:2:s-curve").length < s_curve_path().length
    for spec, match in ((f"smoothed:x:{f}", "use smoothed:SIGMA:PATH"),
                        ("smoothed:1.0", "use smoothed:SIGMA:PATH"),
                        ("smoothed:0:s-curve", r"sigma = 0 .* \(0, 50\] m"),
                        ("smoothed:nan:s-curve", "sigma = nan"),
                        ("smoothed:60:s-curve", r"\(0, 50\] m"),
                        (f"smoothed:20:{f}",
                         r"quarter of the length of path 'log' \(\d+.\d+ m, .*2 sigma apart\)"),
                        ("smoothed:0.0001:s-curve", r"too small .* allowed \[0.00\d+, ")):
        with pytest.raises(ParameterError, match=match):
            resolve_path(spec)
