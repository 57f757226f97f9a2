"""Courses: soil patches and grades along the ground's x axis.

A course is an ordered list of segments; each holds from its start ``x_m`` to the next
segment's start (the last one for ever) and gives the soil there and the ground's grade
(rise over run, percent). The surface height is continuous and piecewise linear in x, 0 at
x = 0; the vehicle starts at x = 0 heading +x. A uniform soil is a course of one segment at
grade 0 (:func:`as_course`), and the plant runs every terrain as a course.

The file format (TOML), accepted wherever ``--terrain`` is::

    [[segment]]
    x_m = -10.0          # where it starts [m]; the first must start at or before 0
    soil = "terrain-1"   # a preset name, "rigid", or an inline table of the eight soil keys
    grade_percent = 0.0  # from here on; within [-100, 100]

    [[segment]]
    x_m = 30.0
    grade_percent = 10.0
    [segment.soil]       # an inline soil: the eight keys (or soil = { ... } on one line)
    bekker_kphi = 5e5
    bekker_kc = 1e5
    bekker_n = 0.7
    mohr_cohesion = 0.0
    mohr_friction_deg = 14.0
    janosi_shear = 0.02
    elastic_stiffness = 2e7
    damping = 5e4

The plant works in the ground's own frame (:mod:`ac2mpc.vehicle.dynamics`): the surface of
a course is developable (its height depends on x only), so unrolling it along x gives a flat
plane with coordinates (s, y), s the distance along the surface; gravity there has a
component ``-g sin(theta)`` along s and ``g cos(theta)`` into the ground, theta = atan(grade).
Segment starts are converted to s (:meth:`Course.arc_starts`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ac2mpc.errors import ParameterError, check_range
from ac2mpc.soil.params import PRESETS, SOIL_KEYS, RigidGround, SoilParams

MAX_X_M = 1e7
"""[m] Bound on a segment's start: the course's arc lengths are differences of the starts,
and beyond about 1e15 m they lose the vehicle's metres (a course at +-1e300 read a vehicle
driving at 3 m/s as standing at x = 0)."""
MAX_GRADE_PERCENT = 100.0
SEGMENT_KEYS = ("x_m", "soil", "grade_percent")


@dataclass(frozen=True)
class Segment:
    x_m: float
    """Where the segment starts along the ground's x axis [m]."""
    soil: SoilParams | RigidGround
    grade_percent: float = 0.0
    """Rise over run from the start on [%]: 10 is a climb of 1 m per 10 m of x."""

    @property
    def angle(self) -> float:
        """The ground's inclination [rad] (positive: climbing towards +x)."""
        return math.atan(self.grade_percent / 100.0)


def _rise(run: float, seg: Segment) -> float:
    return run * seg.grade_percent / 100.0


def _surface(run: float, seg: Segment) -> float:
    return run / math.cos(seg.angle)


@dataclass(frozen=True)
class Course:
    """Segments in order of ``x_m`` (strictly increasing, the first at or before 0)."""

    segments: tuple[Segment, ...]
    name: str = "course"

    def __post_init__(self) -> None:
        if not self.segments:
            raise ParameterError(f"course {self.name!r}: it has no segment")
        for k, seg in enumerate(self.segments):
            where = f"course {self.name!r}, segment {k + 1}"
            if not math.isfinite(seg.x_m):
                raise ParameterError(f"{where}: x_m = {seg.x_m!r} must be a finite number")
            check_range(f"{where}: x_m", seg.x_m, -MAX_X_M, MAX_X_M, unit="m")
            if not -MAX_GRADE_PERCENT <= seg.grade_percent <= MAX_GRADE_PERCENT:
                raise ParameterError(
                    f"{where}: grade_percent = {seg.grade_percent!r} is outside the allowed "
                    f"range [-{MAX_GRADE_PERCENT:g}, {MAX_GRADE_PERCENT:g}]")
            if k and seg.x_m <= self.segments[k - 1].x_m:
                raise ParameterError(
                    f"{where}: x_m = {seg.x_m:g} must be greater than the previous segment's "
                    f"({self.segments[k - 1].x_m:g}): segments are listed in order of x_m, "
                    "each start once")
        if self.segments[0].x_m > 0.0:
            raise ParameterError(
                f"course {self.name!r}, segment 1: x_m = {self.segments[0].x_m:g} must be "
                "<= 0: the first segment must start at or before the vehicle (x = 0)")
        rigid = [s for s in self.segments if isinstance(s.soil, RigidGround)]
        frictions = {s.soil.friction for s in rigid}
        if len(frictions) > 1:
            raise ParameterError(f"course {self.name!r}: rigid segments with different "
                                 f"frictions {sorted(frictions)}; use one")

    # --- geometry ------------------------------------------------------------------------
    def segment_index(self, x: float) -> int:
        """The segment that holds the ground point x (the first one before its start)."""
        k = 0
        for i, seg in enumerate(self.segments):
            if x >= seg.x_m:
                k = i
        return k

    def height(self, x: float) -> float:
        """Surface height at x [m] (0 at x = 0, continuous, piecewise linear)."""
        return float(self._integral(x, _rise) - self._integral(0.0, _rise))

    def _integral(self, x: float, over) -> float:
        """The sum over the segments of ``over(run, segment)``, run the length of x from the
        first segment's start (or x, if before it) to x that lies in the segment."""
        total = 0.0
        segs = self.segments
        for i, seg in enumerate(segs):
            start = seg.x_m if i else min(seg.x_m, x)
            end = segs[i + 1].x_m if i + 1 < len(segs) else math.inf
            if x <= start:
                break
            total += over(min(x, end) - start, seg)
        return total

    def grade_percent(self, x: float) -> float:
        return self.segments[self.segment_index(x)].grade_percent

    @functools.cached_property
    def _arc_starts(self) -> np.ndarray:
        return np.array([self.arc_length(seg.x_m) for seg in self.segments])

    def arc_starts(self) -> np.ndarray:
        """Each segment's start as a distance along the surface from x = 0 [m]."""
        return self._arc_starts.copy()

    def arc_length(self, x: float) -> float:
        """Distance along the surface from x = 0 to x (negative behind) [m]."""
        return self._integral(x, _surface) - self._integral(0.0, _surface)

    def x_of_arc(self, s: float) -> float:
        """The ground point x at distance s along the surface from x = 0 (inverse of
        :meth:`arc_length`)."""
        starts = self._arc_starts
        k = max(int(np.searchsorted(starts, s, side="right")) - 1, 0)
        seg = self.segments[k]
        return float(seg.x_m + (s - starts[k]) * math.cos(seg.angle))

    # --- soils ---------------------------------------------------------------------------
    @property
    def soils(self) -> list[SoilParams]:
        """The distinct deformable soils, in order of first appearance."""
        out: list[SoilParams] = []
        for seg in self.segments:
            if isinstance(seg.soil, SoilParams) and seg.soil not in out:
                out.append(seg.soil)
        return out

    @property
    def rigid_friction(self) -> float:
        for seg in self.segments:
            if isinstance(seg.soil, RigidGround):
                return seg.soil.friction
        return 0.0

    @property
    def all_rigid(self) -> bool:
        return all(isinstance(s.soil, RigidGround) for s in self.segments)

    def soil_name(self, x: float) -> str:
        return self.segments[self.segment_index(x)].soil.name

    @property
    def uniform(self) -> bool:
        """One segment: a uniform soil."""
        return len(self.segments) == 1


MIXED_COURSE = Course((
    Segment(-20.0, PRESETS["terrain-1"], 0.0),
    Segment(10.0, PRESETS["terrain-2"], 10.0),
    Segment(30.0, PRESETS["terrain-2"], 0.0),
    Segment(40.0, PRESETS["terrain-3"], -10.0),
    Segment(60.0, PRESETS["terrain-1"], 0.0),
), name="mixed-course")
"""The course of scenarios 4A/4B: loose sand (terrain-1) to x = 10 m, then sand over rock
(terrain-2) climbing 10% for 20 m (2 m up) and flat for 10 m, then soft clay (terrain-3)
descending 10% for 20 m back to the start's height, then loose sand again. Three soils, a
climb and a descent, all within the first 30 s of a run at 3 m/s; agents never train on it."""

COURSES: dict[str, Course] = {"mixed-course": MIXED_COURSE}
"""Named courses, accepted wherever ``--terrain`` is."""


def as_course(terrain) -> Course:
    """Any terrain as a course (a uniform soil or rigid ground: one flat segment)."""
    if isinstance(terrain, Course):
        return terrain
    if isinstance(terrain, (SoilParams, RigidGround)):
        return Course((Segment(0.0, terrain, 0.0),), name=terrain.name)
    raise ParameterError(f"terrain = {terrain!r} is not a soil, rigid ground or a course")


def _segment_soil(where: str, spec, path: Path) -> SoilParams | RigidGround:
    if isinstance(spec, str):
        if spec in PRESETS:
            return PRESETS[spec]
        if spec == "rigid":
            return RigidGround()
        raise ParameterError(f"{where}: soil = {spec!r} is unknown; choose a preset "
                             f"({', '.join(PRESETS)}, rigid) or an inline table of the soil "
                             f"keys ({', '.join(SOIL_KEYS)})")
    if isinstance(spec, dict):
        missing = [k for k in SOIL_KEYS if k not in spec]
        unknown = sorted(k for k in spec if k not in SOIL_KEYS)
        if unknown or missing:
            wrong = "; ".join(part for part in (
                f"unknown key(s) {', '.join(unknown)}" if unknown else "",
                f"missing key(s) {', '.join(missing)}" if missing else "") if part)
            raise ParameterError(f"{where}: soil table: {wrong}; the keys are "
                                 f"{', '.join(SOIL_KEYS)}")
        for k in SOIL_KEYS:
            v = spec[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{where}: soil.{k} = {v!r} is not a number")
        try:
            return SoilParams(**{k: float(spec[k]) for k in SOIL_KEYS},
                              name=f"{path.stem}:{where.rsplit(' ', 1)[-1]}")
        except ParameterError as exc:
            raise ParameterError(f"{where}: soil: {exc}") from None
    raise ParameterError(f"{where}: soil = {spec!r} must be a preset name or a table")


def parse_course(data: dict, path: Path) -> Course:
    """A course from a TOML document's contents (``[[segment]]`` tables)."""
    unknown = sorted(k for k in data if k != "segment")
    if unknown:
        raise ParameterError(f"course file {str(path)!r}: unknown key(s) {', '.join(unknown)}; "
                             "a course holds [[segment]] tables only")
    raw = data["segment"]
    if not isinstance(raw, list) or not raw:
        raise ParameterError(f"course file {str(path)!r}: [[segment]] must be a non-empty "
                             "list of tables")
    segments = []
    for k, seg in enumerate(raw):
        where = f"course file {str(path)!r}, segment {k + 1}"
        if not isinstance(seg, dict):
            raise ParameterError(f"{where}: must be a table")
        bad = sorted(key for key in seg if key not in SEGMENT_KEYS)
        if bad:
            raise ParameterError(f"{where}: unknown key(s) {', '.join(bad)}; allowed keys are "
                                 f"{', '.join(SEGMENT_KEYS)}")
        for key in ("x_m", "soil"):
            if key not in seg:
                raise ParameterError(f"{where}: missing key {key}")
        numbers = {}
        for key in ("x_m", "grade_percent"):
            v = seg.get(key, 0.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{where}: {key} = {v!r} is not a number")
            numbers[key] = float(v)
        check_range(f"{where}: grade_percent", numbers["grade_percent"],
                    -MAX_GRADE_PERCENT, MAX_GRADE_PERCENT, unit="%")
        segments.append(Segment(numbers["x_m"], _segment_soil(where, seg["soil"], path),
                                numbers["grade_percent"]))
    try:
        return Course(tuple(segments), name=path.stem)
    except ParameterError as exc:  # name the file, as the errors above do
        rest = str(exc).removeprefix(f"course {path.stem!r}")
        raise ParameterError(f"course file {str(path)!r}{rest}") from None


__all__ = ["Course", "Segment", "as_course", "parse_course"]
