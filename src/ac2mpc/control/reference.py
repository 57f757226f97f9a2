"""Online reference generation (docs/method.md, The MPC): path, speed profile, references.

References are not timed in advance: at every control step the closest point of the path to
the vehicle is found and the N + 1 reference states are laid ahead of it, spaced by the
position-based speed profile (speed is a function of distance along the path). A vehicle
that fell behind gets references that start where it actually is.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ac2mpc.bicycle import ACCEL_GAIN, NU, NX, REAR_AXLE, WHEELBASE
from ac2mpc.errors import ParameterError, check_range
from ac2mpc.jit import inline_kernel, kernel


@inline_kernel
def _segment(s_nodes, s):
    """Index of the segment holding arc length s (clamped to the first/last)."""
    n = s_nodes.shape[0] - 1
    lo = 0
    hi = n
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if s_nodes[mid] <= s:
            lo = mid
        else:
            hi = mid
    return lo


@inline_kernel
def _interp(xs, ys, x):
    """np.interp(x, xs, ys) for a scalar x: linear, held constant beyond either end."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    k = _segment(xs, x)
    slope = (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])
    return slope * (x - xs[k]) + ys[k]


@inline_kernel
def _point(pts, s_nodes, seg_len, seg_dir, seg_heading, vcurv, s):
    """(x, y, heading, curvature) at arc length s; straight extrapolation beyond."""
    nseg = seg_len.shape[0]
    k = _segment(s_nodes, s)
    ds = s - s_nodes[k]
    x = pts[k, 0] + ds * seg_dir[k, 0]
    y = pts[k, 1] + ds * seg_dir[k, 1]
    f = min(max(ds / seg_len[k], 0.0), 1.0)
    curvature = (1.0 - f) * vcurv[k] + f * vcurv[k + 1]
    h = seg_heading[k]
    if nseg > 1 and 0.0 <= ds <= seg_len[k]:
        # Heading varies linearly from each vertex (mean of its two segments) to the middle
        # of the segment: continuous along the path.
        half = 0.5 * seg_len[k]
        if ds < half:
            start = 0.5 * (seg_heading[k - 1] + h) if k > 0 else h
            w = ds / half
            h = (1.0 - w) * start + w * h
        else:
            end = 0.5 * (h + seg_heading[k + 1]) if k + 1 < nseg else h
            w = (ds - half) / half
            h = (1.0 - w) * h + w * end
    return x, y, h, curvature


FIRST_PASS_TIE = 0.1
"""[m] A run's first projection onto the path takes the earliest of the path's passes within
this distance of the closest one (so a closed path starts at its start, not its end)."""


@kernel
def _project(pts, s_nodes, seg_len, seg_dir, seg_heading, vcurv, x, y, s_hint, window,
             use_hint, out):
    """out[0] = arc length of the closest point, out[1] = signed lateral error (left +)."""
    nseg = seg_len.shape[0]
    lo = 0
    hi = nseg
    if use_hint:
        lo = _segment(s_nodes, s_hint - window)
        hi = min(_segment(s_nodes, s_hint + window) + 1, nseg)
    best = 1e300
    best_s = 0.0
    # without a hint (a run's first projection), passes of the path within FIRST_PASS_TIE of
    # the closest one are the same place, and the earliest pass is taken: a closed path ends
    # where it starts, and its end's straight continuation is as close to the start. A pass
    # is a local minimum of the distance along the path (a foot inside a segment, on an end's
    # continuation, or at a vertex both of whose segments clamp to it), so that the nodes of
    # the closest pass itself, a little farther, are not taken for earlier passes
    first_d = 1e300
    first_s = 0.0
    for sweep in range(1 if use_hint else 2):
        for k in range(lo, hi):
            rx = x - pts[k, 0]
            ry = y - pts[k, 1]
            along = rx * seg_dir[k, 0] + ry * seg_dir[k, 1]
            t = along
            if k > 0 and t < 0.0:
                t = 0.0
            if k < nseg - 1 and t > seg_len[k]:
                t = seg_len[k]
            fx = pts[k, 0] + t * seg_dir[k, 0]
            fy = pts[k, 1] + t * seg_dir[k, 1]
            d2 = (x - fx) ** 2 + (y - fy) ** 2
            if sweep == 0:
                if d2 < best:
                    best = d2
                    best_s = s_nodes[k] + t
            elif math.sqrt(d2) <= first_d and s_nodes[k] + t < first_s:
                local = t == along  # inside the segment or on an end's continuation
                if not local and t > 0.0:  # clamped to the segment's end vertex k + 1
                    nx = x - pts[k + 1, 0]
                    ny = y - pts[k + 1, 1]
                    local = nx * seg_dir[k + 1, 0] + ny * seg_dir[k + 1, 1] <= 0.0
                if local:
                    first_s = s_nodes[k] + t
        if sweep == 0:
            first_d = math.sqrt(best) + FIRST_PASS_TIE
            first_s = best_s
    if not use_hint:
        best_s = first_s
    px, py, heading, _ = _point(pts, s_nodes, seg_len, seg_dir, seg_heading, vcurv, best_s)
    out[0] = best_s
    # the distance to the closest point, on the side the path's heading there gives: not the
    # offset across that heading, which near a vertex turns from the segment's (it blends
    # into the next segment's) and would shorten the distance by the cosine of the turn
    dx = x - px
    dy = y - py
    across = -math.sin(heading) * dx + math.cos(heading) * dy
    out[1] = math.copysign(math.sqrt(dx * dx + dy * dy), across)


@kernel
def _lay(pts, s_nodes, seg_len, seg_dir, seg_heading, vcurv, prof_s, prof_v, s0, stage_dt,
         wheelbase, rear, accel_gain, states, controls):
    """The N + 1 reference states from arc length s0, and feedforward controls."""
    n = states.shape[1] - 1
    s = s0
    for k in range(n + 1):
        px, py, heading, curvature = _point(pts, s_nodes, seg_len, seg_dir, seg_heading,
                                            vcurv, s)
        v = _interp(prof_s, prof_v, s)
        steer = math.atan(wheelbase * curvature)
        beta = math.atan(rear / wheelbase * math.tan(steer))
        states[0, k] = px
        states[1, k] = py
        states[2, k] = heading - beta
        states[3, k] = steer
        states[4, k] = v
        # midpoint rule for the distance covered in one stage at the profile's speed
        v_mid = _interp(prof_s, prof_v, s + 0.5 * stage_dt * v)
        s = s + stage_dt * v_mid
    for k in range(n):
        a = (states[4, k + 1] - states[4, k]) / (accel_gain * stage_dt)
        controls[0, k] = min(max(a, -1.0), 1.0)
        controls[1, k] = (states[3, k + 1] - states[3, k]) / stage_dt


MAX_COORDINATE = 1e7
"""[m] Bound on a path's coordinates. Its arc lengths and projections are float64 sums of
them: at 1e16 m they resolve 2 m (a vehicle on the line read up to 1 m off it), and at 1e308
the segment lengths overflow (every lateral error NaN); at 1e7 m they resolve 2e-9 m."""


MAX_SMOOTHING = 50.0
"""[m] The largest ``sigma`` of :meth:`ReferencePath.smoothed` (and a quarter of the path's
length): a Gaussian wider than that flattens any curve a vehicle would drive."""
MAX_SMOOTHING_SAMPLES = 2_000_000
"""The most bins (``sigma / 8`` long) :meth:`ReferencePath.smoothed` averages a path over:
sigma of 4 mm on a 1 km path, 4 cm on 10 km (a smaller sigma smooths nothing a vehicle
notices, and the arrays would take gigabytes)."""


def _thinned_arc(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Each point's distance along the path measured on a thinned copy: the points kept
    (the first, each next one at least ``spacing`` from the last kept, the last) are placed
    by the chords between them, the points between two kept ones by their share of the
    polyline's length between those. Noise much smaller than ``spacing`` adds nearly
    nothing to it (a zigzag would add to the polyline's own length)."""
    seg = np.hypot(*np.diff(pts, axis=0).T)
    raw = np.r_[0.0, np.cumsum(seg)]
    kept = [0]
    last = pts[0]
    for j in range(1, len(pts)):
        if math.dist(pts[j], last) >= spacing:
            kept.append(j)
            last = pts[j]
    if kept[-1] != len(pts) - 1:
        kept.append(len(pts) - 1)
    kept_arr = np.asarray(kept)
    chords = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts[kept_arr], axis=0).T))]
    return np.interp(raw, raw[kept_arr], chords)


def _polyline_integral(t: np.ndarray, x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The integral from t[0] of the piecewise-linear x(t) through (t, x), at ``at``."""
    area = np.r_[0.0, np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))]
    seg = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    dt = at - t[seg]
    slope = (x[seg + 1] - x[seg]) / (t[seg + 1] - t[seg])
    return area[seg] + x[seg] * dt + 0.5 * slope * dt * dt


def _local_linear(mean: np.ndarray, w: np.ndarray, u: np.ndarray, k: int) -> np.ndarray:
    """At each of the ``len(mean) + 1`` bin edges, the value of the straight line fitted by
    weights ``w`` (at offsets ``u`` of the bins' centres) to the bins' means; beyond the
    ends there are no bins."""
    def window(values: np.ndarray, kernel: np.ndarray) -> np.ndarray:
        return np.correlate(np.r_[np.zeros(k), values, np.zeros(k)], kernel, "valid")

    ones = np.ones_like(mean)
    s0, s1, s2 = window(ones, w), window(ones, w * u), window(ones, w * u * u)
    t0, t1 = window(mean, w), window(mean, w * u)
    return (s2 * t0 - s1 * t1) / (s0 * s2 - s1 * s1)


class ReferencePath:
    """A planar path: a polyline with arc length, heading and curvature."""

    def __init__(self, points: np.ndarray, name: str = "path") -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ParameterError(f"path {name!r} needs at least 2 points (x, y), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            k = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise ParameterError(f"path {name!r} has non-finite coordinates: point {k + 1} "
                                 f"is (x_m, y_m) = ({pts[k, 0]:g}, {pts[k, 1]:g})")
        if np.any(np.abs(pts) > MAX_COORDINATE):
            k = int(np.flatnonzero((np.abs(pts) > MAX_COORDINATE).any(axis=1))[0])
            raise ParameterError(f"path {name!r}: point {k + 1} is (x_m, y_m) = "
                                 f"({pts[k, 0]:g}, {pts[k, 1]:g}), outside the allowed range "
                                 f"[-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] m (shift the "
                                 "path's origin to the vehicle's start)")
        seg = np.diff(pts, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        keep = np.r_[True, length > 1e-9]  # drop repeated points
        pts = pts[keep]
        if len(pts) < 2:
            raise ParameterError(f"path {name!r} has zero length")
        self.name = name
        self.points = pts
        seg = np.diff(pts, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.s = np.r_[0.0, np.cumsum(self.seg_len)]
        self.seg_dir = seg / self.seg_len[:, None]
        self.seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        # Curvature at the vertices from the heading change over the adjacent half segments.
        dh = np.diff(self.seg_heading)
        ds = 0.5 * (self.seg_len[1:] + self.seg_len[:-1])
        self.vertex_curvature = np.r_[0.0, dh / ds, 0.0]

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @classmethod
    def straight(cls, length: float = 10_000.0, heading: float = 0.0) -> ReferencePath:
        end = length * np.array([math.cos(heading), math.sin(heading)])
        return cls(np.array([[0.0, 0.0], end]), name="straight")

    @classmethod
    def from_csv(cls, file: str | Path) -> ReferencePath:
        """A path from a CSV file with columns ``x_m,y_m``."""
        cols = _read_csv(file, ("x_m", "y_m"))
        return cls(np.column_stack([cols["x_m"], cols["y_m"]]), name=Path(file).stem)

    def smoothed(self, sigma: float, name: str = "path smoothing sigma") -> ReferencePath:
        """This path smoothed along its length by a Gaussian of standard deviation ``sigma``
        [m]: for a logged path (a GPS track), whose coordinate noise, differentiated twice
        over the few centimetres between its points, reads as curvature that no vehicle can
        follow (1 cm of rounding every 5 cm: radii under a metre, to either side in turn).
        ``name`` names ``sigma`` in errors.

        The points are placed along the path by the length of a thinned copy of it (points
        at least ``2 sigma`` apart), not by the polyline's own length, which a noisy log's
        zigzag inflates (0.5 m of noise every centimetre: 56 km for a 1 km line; thinned,
        1,000 m). The path
        is averaged over bins ``sigma / 8`` long (the polyline's mean over each, so that
        neither a dense log aliases nor a sparse one leaves bins empty), and each coordinate
        is fitted around every bin edge by a straight line with Gaussian weights (truncated
        at 4 sigma): a local-linear kernel smoother, which away from the ends is the
        Gaussian's convolution and at the ends fits the data on one side only, so that a
        straight path stays straight and its ends lose their noise too. A path that ends
        where it started (within ``sigma``, its last point the one nearest the start there,
        so a lap that ran past its start is cut back to it; the closure turning by less than
        135 degrees) is convolved round the loop instead and comes out closed; an
        out-and-back path is not a loop. Every fourth edge is kept (``sigma / 2`` apart),
        and the last.

        A circle of radius R comes out with the radius ``R exp(-s^2 / (2 R^2))``, ``s^2 =
        sigma^2 + h^2 / 12`` with the bins' length h (the Gaussian's variance and the bins';
        its chords make s larger by ``sigma^2 / (6 R^2)`` of itself; 2.5 cm less for sigma =
        1 m on a 20 m radius); curves much gentler than sigma are kept and
        bends much shorter are rounded, but a reversal (a cusp) stays one. Choose sigma
        above the noise's amplitude and its correlation length along the path (a GPS error
        wanders over metres) and well below the shortest curve that matters. A position-
        based speed profile is then measured along the smoothed path, which is shorter than
        the noisy one.
        """
        sigma = check_range(name, sigma, 0.0, MAX_SMOOTHING, low_open=True, unit="m")
        pts, loop = self._loop_points(sigma)
        t = _thinned_arc(pts, 2.0 * sigma)
        if loop:  # the closing segment back to the start
            pts = np.vstack([pts, pts[:1]])
            t = np.r_[t, t[-1] + math.dist(pts[-2], pts[-1])]
        length = float(t[-1])
        if sigma > length / 4.0:
            raise ParameterError(f"{name} = {sigma:g} m is more than a quarter of the length "
                                 f"of path {self.name!r} ({length:.4g} m, measured on points "
                                 f"2 sigma apart): allowed (0, {length / 4.0:.4g}] m for it")
        n = max(int(math.ceil(length / (sigma / 8.0))), 4)
        if n > MAX_SMOOTHING_SAMPLES:
            raise ParameterError(f"{name} = {sigma:g} m is too small for the {length:.4g} m "
                                 f"of path {self.name!r} (it is averaged over bins sigma / 8 "
                                 f"long, at most {MAX_SMOOTHING_SAMPLES:,}): allowed "
                                 f"[{8.0 * length / MAX_SMOOTHING_SAMPLES:.3g}, "
                                 f"{min(MAX_SMOOTHING, length / 4.0):.4g}] m for it")
        h = length / n
        k = min(int(math.ceil(4.0 * sigma / h)), n)  # bins on either side of an edge
        u = (np.arange(-k, k) + 0.5) * h  # bin centres' offsets from an edge
        w = np.exp(-0.5 * (u / sigma) ** 2)
        edges = np.arange(n + 1) * h
        out = np.empty((n + 1, 2))
        for i in (0, 1):
            mean = np.diff(_polyline_integral(t, pts[:, i], edges)) / h  # per bin
            if loop:  # the Gaussian's convolution, wrapped: edge n is edge 0 again
                wrapped = np.r_[mean[n - k:], mean, mean[:k]]
                out[:n, i] = np.correlate(wrapped, w / w.sum(), "valid")[:n]
                out[n, i] = out[0, i]
            else:
                out[:, i] = _local_linear(mean, w, u, k)
        keep = np.r_[np.arange(0, n, 4), n]
        return ReferencePath(out[keep], name=f"{self.name} (smoothed, {sigma:g} m)")

    def _loop_points(self, sigma: float) -> tuple[np.ndarray, bool]:
        """(points, whether they close a loop) for :meth:`smoothed`: a path whose last
        stretch (its last 2 sigma) comes within ``sigma`` of its start is cut at the point
        of that stretch nearest the start, and is a loop if the closure from the heading at
        its end to the heading at its start turns by less than 135 degrees (each taken over
        ``sigma`` of path); otherwise the points unchanged. The stretch is at most the
        path's second half."""
        pts = self.points
        tail = np.flatnonzero(self.s >= max(self.length - 2.0 * sigma, 0.5 * self.length))
        d = np.hypot(*(pts[tail] - pts[0]).T)
        if not len(tail) or d.min() > sigma:
            return pts, False
        cut = int(tail[np.argmin(d)])
        ends = self.point(0.0), self.point(sigma), self.point(max(self.s[cut] - sigma, 0.0))
        start = math.atan2(ends[1][1] - ends[0][1], ends[1][0] - ends[0][0])
        end = math.atan2(pts[cut, 1] - ends[2][1], pts[cut, 0] - ends[2][0])
        if abs(math.remainder(start - end, 2.0 * math.pi)) >= 0.75 * math.pi:
            return pts, False
        closed = pts[:cut + 1]
        if math.dist(closed[0], closed[-1]) < 1e-9:  # closed in the data already
            closed = closed[:-1]
        return (closed, True) if len(closed) >= 3 else (pts, False)

    def _arrays(self):
        return (self.points, self.s, self.seg_len, self.seg_dir, self.seg_heading,
                self.vertex_curvature)

    def point(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length ``s`` (extrapolated straight beyond)."""
        return _point(*self._arrays(), float(s))

    def project(self, x: float, y: float, s_hint: float | None = None,
                window: float = 30.0) -> tuple[float, float]:
        """(arc length of the closest point, signed lateral error, left positive).

        With ``s_hint`` only segments within ``window`` metres of it are searched, so that
        progress along self-crossing or long paths stays continuous. Beyond either end the
        path continues straight.
        """
        out = np.empty(2)
        _project(*self._arrays(), float(x), float(y), 0.0 if s_hint is None else float(s_hint),
                 float(window), s_hint is not None, out)
        return float(out[0]), float(out[1])


class SpeedProfile:
    """Reference speed as a function of distance along the path (linear interpolation)."""

    def __init__(self, s: np.ndarray, v: np.ndarray, name: str = "profile") -> None:
        s = np.asarray(s, dtype=float)
        v = np.asarray(v, dtype=float)
        if s.ndim != 1 or s.shape != v.shape or len(s) < 1:
            raise ParameterError(f"speed profile {name!r}: s and v must be 1-D of equal length")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))):
            k = int(np.flatnonzero(~(np.isfinite(s) & np.isfinite(v)))[0])
            raise ParameterError(f"speed profile {name!r} has non-finite values: point {k + 1} "
                                 f"is (s_m, v_mps) = ({s[k]:g}, {v[k]:g})")
        if np.any(np.diff(s) <= 0):
            k = int(np.flatnonzero(np.diff(s) <= 0)[0]) + 1
            raise ParameterError(f"speed profile {name!r}: s_m must increase strictly; point "
                                 f"{k + 1} has s_m = {s[k]:g} after {s[k - 1]:g}")
        if np.any(v < 0) or np.any(v > 40.0):
            bad = v[(v < 0) | (v > 40.0)][0]
            raise ParameterError(f"speed profile {name!r}: v_mps = {bad:g} is outside the "
                                 "allowed range [0, 40] m/s")
        self.s, self.v, self.name = s, v, name

    @classmethod
    def constant(cls, speed: float) -> SpeedProfile:
        check_range("constant speed", speed, 0.0, 40.0, unit="m/s")
        return cls(np.array([0.0]), np.array([float(speed)]), name=f"constant:{speed:g}")

    @classmethod
    def from_csv(cls, file: str | Path) -> SpeedProfile:
        """A profile from a CSV file with columns ``s_m,v_mps``."""
        cols = _read_csv(file, ("s_m", "v_mps"))
        return cls(cols["s_m"], cols["v_mps"], name=Path(file).stem)

    def __call__(self, s: float) -> float:
        return float(np.interp(s, self.s, self.v))


def _read_csv(file: str | Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The named columns of a CSV file (header names compared without case, surrounding
    spaces or a byte-order mark)."""
    p = Path(file)
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames:
                reader.fieldnames = [f.strip().lower() for f in reader.fieldnames]
            header = list(reader.fieldnames or [])
            rows = [(reader.line_num, r) for r in reader]
    except FileNotFoundError:
        raise ParameterError(f"file {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise ParameterError(f"{str(p)!r} is a folder, not a CSV file") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{str(p)!r} is not a text (UTF-8) CSV file") from None
    except OSError as exc:
        raise ParameterError(f"{str(p)!r} cannot be read: {exc.strerror}") from None
    twice = sorted({c for c in header if c and header.count(c) > 1})
    if twice:  # DictReader would keep the last of them, silently
        raise ParameterError(f"{str(p)!r} has the column {twice[0]} more than once in its "
                             "header")
    missing = [c for c in columns if c not in header]
    if missing:
        found = ",".join(header) if header else "none (an empty file)"
        raise ParameterError(f"{str(p)!r} must have the columns {','.join(columns)}; its "
                             f"header has {found}")
    if not rows:
        raise ParameterError(f"{str(p)!r} has a header but no data rows")
    values: dict[str, list[float]] = {c: [] for c in columns}
    for line, r in rows:
        if any(str(x).strip() for x in r.get(None, ())):  # DictReader's key for the values
            # beyond the header's; blank ones (a spreadsheet's trailing commas) are no values
            raise ParameterError(f"{str(p)!r} line {line}: {len(header) + len(r[None])} "
                                 f"values for the header's {len(header)} columns")
        for c in columns:
            try:
                values[c].append(float(r[c]))
            except (TypeError, ValueError):
                shown = "missing" if r[c] is None else f"{r[c]!r}"
                raise ParameterError(f"{str(p)!r} line {line}: column {c} = {shown} is not a "
                                     "number") from None
    return {c: np.array(v) for c, v in values.items()}


class PathTracker:
    """Where the vehicle is on the path: reference speed and lateral error at its position.

    Keeps the last arc length as the search hint, so progress stays continuous. ``profile``
    may be replaced between runs; call ``reset()`` at the start of each.
    """

    columns = ["v_ref_mps", "lateral_error_m"]

    def __init__(self, path: ReferencePath, profile: SpeedProfile) -> None:
        self.path, self.profile = path, profile
        self.s: float | None = None

    def reset(self) -> None:
        self.s = None

    def __call__(self, m) -> list[float]:
        """[reference speed, signed lateral error] at the measurement's position."""
        self.s, lateral = self.path.project(m.x, m.y, self.s)
        return [self.profile(self.s), lateral]

    def heading_error(self, m) -> float:
        """The vehicle's heading less the path's at the point found by the last call [rad],
        wrapped to [-pi, pi]."""
        _, _, heading, _ = self.path.point(self.s or 0.0)
        return math.remainder(m.yaw - heading, 2 * math.pi)


@dataclass
class References:
    """What the MPC gets at one control step."""

    states: np.ndarray
    """(NX, N + 1) reference states."""
    controls: np.ndarray
    """(NU, N) feedforward controls."""
    s: float
    """Arc length of the vehicle's closest path point [m]."""
    lateral_error: float
    """Signed distance of the vehicle from the path, left positive [m]."""
    speed: float
    """Reference speed at the vehicle's position [m/s]."""


class ReferenceGenerator:
    """Lays the N + 1 references ahead of the vehicle's closest path point."""

    def __init__(self, path: ReferencePath, profile: SpeedProfile, stages: int = 10,
                 stage_dt: float = 0.5, wheelbase: float = WHEELBASE, rear: float = REAR_AXLE,
                 accel_gain: float = ACCEL_GAIN) -> None:
        self.path, self.profile = path, profile
        self.stages, self.stage_dt = stages, stage_dt
        self.wheelbase, self.rear, self.accel_gain = wheelbase, rear, accel_gain
        self._s: float | None = None

    def reset(self) -> None:
        self._s = None

    def __call__(self, x: float, y: float) -> References:
        s0, lateral = self.path.project(x, y, self._s)
        self._s = s0
        states = np.zeros((NX, self.stages + 1))
        controls = np.zeros((NU, self.stages))
        _lay(*self.path._arrays(), self.profile.s, self.profile.v, s0, self.stage_dt,
             self.wheelbase, self.rear, self.accel_gain, states, controls)
        return References(states, controls, s0, lateral, float(states[4, 0]))
