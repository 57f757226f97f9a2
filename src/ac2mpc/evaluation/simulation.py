"""One simulation, as ``ac2mpc simulate`` runs it: build plant and controller, run, write
``trace.csv``, a figure and ``summary.json``, return the summary."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ac2mpc.agents.controllers import AC2MPCController, ACController
from ac2mpc.agents.policy import policy_metadata
from ac2mpc.bicycle import WHEELBASE
from ac2mpc.control.mpc import MPCConfig, MPCController
from ac2mpc.control.offset_free import OffsetFreeMPCController
from ac2mpc.control.open_loop import OpenLoop
from ac2mpc.control.pid import PIDController, PIDSpeed
from ac2mpc.control.reference import PathTracker, ReferencePath, SpeedProfile
from ac2mpc.deploy import DeployedController, policy_session, read_controller
from ac2mpc.envs.speed_tracking import DEFAULT_MAX_LATERAL_ERROR
from ac2mpc.errors import ParameterError
from ac2mpc.evaluation.figures import plot_simulation
from ac2mpc.evaluation.metrics import tracking_metrics
from ac2mpc.evaluation.rollout import RolloutResult, rollout, warm_up
from ac2mpc.evaluation.trace import plant_summary
from ac2mpc.files import write_json
from ac2mpc.soil.params import RigidGround, Terrain
from ac2mpc.vehicle.kinematic import KinematicPlant
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import TOP_SPEED, Plant

CONTROLLERS = ("open-loop", "mpc", "offset-free-mpc", "pid", "ac", "ac2mpc", "deployed")
PLANTS = ("vehicle", "kinematic")
MAX_START_OFFSET = 10.0
"""[m] The vehicle starts at (0, 0) heading +x; a path must pass this close to the start
(the training environments end an episode 10 m off the path)."""
FALLBACK_WARNING = 0.02
"""A run whose MPC fell back (no usable solution) in more than this share of its control
steps is reported with a warning."""


def check_path_start(path: ReferencePath) -> None:
    """Refuse a path the vehicle cannot start on: at its start (0, 0), the lateral error to
    the path as the controllers see it (the path continues straight beyond its ends) must
    be at most MAX_START_OFFSET."""
    _, lateral = path.project(0.0, 0.0)
    if abs(lateral) > MAX_START_OFFSET:
        x, y = path.points[0]
        raise ParameterError(f"path {path.name!r} passes {abs(lateral):.3g} m from the "
                             f"vehicle's start at (0, 0) (it begins at ({x:.6g}, {y:.6g})); "
                             f"it must pass within {MAX_START_OFFSET:g} m")


def start_warnings(path: ReferencePath, profile: SpeedProfile) -> list[str]:
    """What makes a tracking run measure nothing, or something else than asked, though it is
    allowed: a path that heads away from the vehicle at its start (the vehicle starts at
    (0, 0) facing +x), a profile whose speed at the start is 0 (a position-based profile
    then never moves a vehicle at rest, and its error reads near 0), a profile that comes
    to 0 m/s further on (the vehicle stops there for good: the profile beyond is never
    driven), a profile above the vehicle's top speed, a path that turns tighter than the
    steering can (its curvature at a vertex, the heading change over the adjacent half
    segments, above tan(max angle) / wheelbase: the bicycle's tightest turn, which the
    vehicle on soil does not even reach)."""
    s0, _ = path.project(0.0, 0.0)
    _, _, heading, _ = path.point(s0)
    out = []
    if s0 < -MAX_START_OFFSET:
        out.append(f"warning: path {path.name!r} begins {-s0:.3g} m ahead of the vehicle: it "
                   "drives the straight line to the path's first point, and is measured "
                   "against that line, which nobody drew")
    turn = math.degrees(math.atan2(math.sin(heading), math.cos(heading)))
    if abs(turn) > 90.0:
        out.append(f"warning: path {path.name!r} heads {turn:.0f} deg at the vehicle's start, "
                   "which faces 0 deg (+x): the vehicle starts facing away from it")
    if profile(s0) <= 0.0:
        out.append(f"warning: profile {profile.name!r} asks 0 m/s at the start: a speed "
                   "against distance never moves a vehicle that starts at rest (its error "
                   "reads near 0)")
    else:
        stops = np.flatnonzero((profile.s > s0) & (profile.v <= 0.0))
        if len(stops):
            at = float(profile.s[stops[0]])
            out.append(f"warning: profile {profile.name!r} asks 0 m/s at s = {at:g} m: a "
                       "speed against distance stops the vehicle there for good, and the "
                       "profile beyond it is never driven")
    if float(np.max(profile.v)) > TOP_SPEED:
        out.append(f"warning: profile {profile.name!r} asks up to {float(np.max(profile.v)):g} "
                   f"m/s, above the vehicle's top speed ({TOP_SPEED:g} m/s on level rigid "
                   "ground, less on soil): no controller reaches it, and the MPC's lateral-"
                   "acceleration bound at the speed it plans for leaves it almost no steering")
    turns = np.abs(np.diff(path.seg_heading))
    if len(turns) and turns.max() > math.radians(MAX_CORNER_DEG):
        k = int(np.argmax(turns))
        x, y = path.points[k + 1]
        out.append(f"warning: path {path.name!r} turns by {math.degrees(turns[k]):.0f} deg at "
                   f"its point {k + 2} ({x:.6g}, {y:.6g}), s = {path.s[k + 1]:.4g} m: a corner, "
                   "not a curve; the controllers round it over the adjacent half segments "
                   "and the lateral error is measured to the corner itself (give the turn as "
                   "points along an arc)")
    if len(path.vertex_curvature) > 3:
        # the steering angle the bicycle needs between two inner vertices, changed at the
        # profile's speed there (the ends' curvature is set to 0: left out)
        angle = np.arctan(WHEELBASE * path.vertex_curvature[1:-1])
        middle = 0.5 * (path.s[1:-2] + path.s[2:-1])
        rate = np.abs(np.diff(angle)) / path.seg_len[1:-1] * np.interp(middle, profile.s,
                                                                        profile.v)
        over = np.flatnonzero(rate > STEERING.max_rate)
        if len(over):
            k = int(over[0])
            out.append(f"warning: path {path.name!r} asks the steering to turn at up to "
                       f"{rate.max():.3g} rad/s at the profile's speed, first at s = "
                       f"{middle[k]:.4g} m ({rate[k]:.3g} rad/s at "
                       f"{np.interp(middle[k], profile.s, profile.v):g} m/s), above the "
                       f"steering's rate limit of {STEERING.max_rate:g} rad/s: the vehicle runs "
                       "wide there, whatever the controller")
    radius = min_turn_radius()
    curvature = np.abs(path.vertex_curvature)
    if len(curvature) and curvature.max() > 1.0 / radius:
        k = int(np.argmax(curvature))
        # a dense log with rounding noise (GPS) turns by its noise over centimetres, to
        # either side in turn
        near = path.vertex_curvature[max(1, k - 5):k + 6]
        noisy = (min(path.seg_len[k - 1], path.seg_len[min(k, len(path.seg_len) - 1)]) < 0.5
                 and near.max() > 0.0 > near.min())
        hint = (" (its points there are under 0.5 m apart and turn to either side in turn: "
                "noise in the coordinates of a densely sampled path, a GPS log say; smooth it "
                "along its length, --smooth-path 1 (ReferencePath.smoothed), or keep points "
                "about a metre apart)" if noisy else "")
        out.append(f"warning: path {path.name!r} turns with a radius of "
                   f"{1.0 / curvature[k]:.3g} m at s = {path.s[k]:.4g} m, tighter than the "
                   f"vehicle can turn (the bicycle model's {radius:.2f} m at the "
                   f"steering limit of {STEERING.max_angle:g} rad; on soil it turns wider): no "
                   f"controller can follow it there{hint}")
    return out


MAX_CORNER_DEG = 45.0
"""[deg] A path that changes heading by more than this at one of its points is reported as
a corner (:func:`start_warnings`): its curvature, the heading change over the adjacent half
segments, reads a 180 deg reversal between 30 m segments as a turn of radius 9.5 m, and a
90 deg corner between 50 m segments as one of 32 m, both wide enough to pass the turning
check."""
MAX_CREASE_DEG = 10.0
"""[deg] A course whose grade changes by more than this between two segments is reported
(:func:`course_warnings`): the plant switches gravity's direction and the ground's pitch
there at once, when the centre of mass crosses the crease (docs/plant.md, courses), where a
vehicle pitches over it within a wheelbase; the built-in course's creases are 5.7 deg."""


def course_warnings(terrain) -> list[str]:
    """A course with creases steeper than MAX_CREASE_DEG, and one where soil gives way to a
    rigid segment (the first of each): there the plant's wheel, in its rut, takes the rigid
    surface at once (docs/plant.md, what courses leave out)."""
    segments = getattr(terrain, "segments", ())
    out = []
    pairs = list(zip(segments, segments[1:], strict=False))
    for before, after in pairs:
        crease = math.degrees(abs(after.angle - before.angle))
        if crease > MAX_CREASE_DEG:
            out.append(f"warning: course {terrain.name!r} changes its grade from "
                       f"{before.grade_percent:g}% to {after.grade_percent:g}% at x = "
                       f"{after.x_m:g} m, a crease of {crease:.0f} deg: the plant switches the "
                       "ground's pitch and gravity there at once (a vehicle pitches over it "
                       f"within a wheelbase), so it is approximate above {MAX_CREASE_DEG:g} deg")
            break
    for before, after in pairs:
        if isinstance(after.soil, RigidGround) and not isinstance(before.soil, RigidGround):
            out.append(f"warning: course {terrain.name!r} goes from soil onto rigid ground at "
                       f"x = {after.x_m:g} m: a wheel takes the rigid surface at once when its "
                       "centre crosses, from the depth of its rut (centimetres: a load peak "
                       "of several times the wheel's and a bounce), where a tyre climbs the "
                       "slab's edge; the run is approximate there")
            break
    return out


def min_turn_radius() -> float:
    """[m] The kinematic bicycle's (the MPC's model's) tightest turn at the vehicle's steering
    limit, at the rear axle: wheelbase / tan(max angle)."""
    return WHEELBASE / math.tan(STEERING.max_angle)


def ends_passed(path: ReferencePath, profile: SpeedProfile, trace) -> dict[str, float | None]:
    """When the vehicle first passed the path's end (``path_end_s``) and the last point of a
    profile of more than one point (``profile_end_s``) [s], followed along the path as the
    metrics do, or None. Beyond its end the path continues straight and the profile holds
    its last speed, so a run that outlasts them (a closed lap driven for longer than one
    lap, a 1 mm path, a profile of the first 5 m) is measured against a continuation that
    nobody drew."""
    ends = {"path_end_s": None, "profile_end_s": None}
    profile_end = profile.s[-1] if len(profile.s) > 1 else math.inf
    s = None
    for t, x, y in zip(trace.column("t_s"), trace.column("x_m"), trace.column("y_m"),
                       strict=True):
        s, _ = path.project(x, y, s)
        if s >= path.length and ends["path_end_s"] is None:
            ends["path_end_s"] = float(t)
        if s > profile_end and ends["profile_end_s"] is None:
            ends["profile_end_s"] = float(t)
        if None not in ends.values():
            break
    return ends


def _passed_warning(summary: dict[str, Any], key: str, what: str, beyond: str) -> str | None:
    """A one-line warning if the run passed ``what`` (at ``summary[key]`` [s]), and what it
    was measured against from there on (``beyond``)."""
    t = summary.get(key)
    if t is None:
        return None
    return (f"warning: the vehicle passed {what} at t = {t:.1f} s of "
            f"{summary.get('sim_seconds', math.nan):.1f} s; from there on {beyond}")


def end_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the run went on past its path's end."""
    return _passed_warning(summary, "path_end_s", f"the end of path {summary.get('path')!r}",
                           "it is measured against the path's straight continuation (a "
                           "longer path, or a shorter --duration)")


def profile_end_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the run went on past its profile's last point."""
    return _passed_warning(summary, "profile_end_s",
                           f"the last point of profile {summary.get('profile')!r}",
                           "its reference is the profile's last speed, held (a longer "
                           "profile, or a shorter --duration)")


def beyond_ends_warning(rows: list[dict[str, Any]], path: str, profile: str) -> str | None:
    """For an evaluation's result rows: one line if any run passed its path's end or its
    profile's last point (:func:`ends_passed`), with the earliest time."""
    parts = []
    for key, what in (("path_end_s", f"the end of path {path!r}"),
                      ("profile_end_s", f"the last point of profile {profile!r}")):
        times = [r[key] for r in rows if r.get(key) is not None]
        if times:
            parts.append(f"{len(times)} of {len(rows)} runs passed {what} (the first at t = "
                         f"{min(times):.1f} s)")
    if not parts:
        return None
    return ("warning: " + "; ".join(parts) + ": from there on they are measured against the "
            "path's straight continuation or the profile's last speed, which nobody drew (a "
            "longer path or profile, or a shorter --duration)")


SHORTFALL_SPEED = 0.5
"""[m/s] A step whose speed is this far below the reference at full throttle counts toward
:func:`shortfall_summary`."""
SHORTFALL_WARNING = 0.2
"""A run that spent more than this share of its time (and over 3 s) at full throttle and
SHORTFALL_SPEED below the reference is reported with a warning."""


def shortfall_summary(trace) -> dict[str, float | None]:
    """The time [s] the throttle was at its top while the speed stayed SHORTFALL_SPEED or
    more below the reference (``full_throttle_short_s``): where the vehicle, not the
    controller, sets the speed (besides a launch from rest, under a second); and over those
    steps the mean speed and reference [m/s] (None without such steps)."""
    command = np.asarray(trace.column("command"), dtype=float)
    ref = np.asarray(trace.column("v_ref_mps"), dtype=float)
    speed = np.asarray(trace.column("speed_mps"), dtype=float)
    t = np.asarray(trace.column("t_s"), dtype=float)
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    short = (command >= 0.999) & (ref - speed >= SHORTFALL_SPEED)
    if not short.any():
        return {"full_throttle_short_s": 0.0, "full_throttle_short_speed_mps": None,
                "full_throttle_short_ref_mps": None}
    return {"full_throttle_short_s": float(np.count_nonzero(short) * period),
            "full_throttle_short_speed_mps": float(speed[short].mean()),
            "full_throttle_short_ref_mps": float(ref[short].mean())}


def short_of_reference(spent: float | None, total: float | None) -> bool:
    """Whether ``spent`` seconds at full throttle short of the reference
    (:func:`shortfall_summary`) of a run of ``total`` seconds deserve a warning."""
    return bool(total) and (spent or 0.0) > max(3.0, SHORTFALL_WARNING * total)


def shortfall_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the vehicle could not go as fast as the reference asked for
    much of the run (SHORTFALL_WARNING)."""
    spent = summary.get("full_throttle_short_s") or 0.0
    total = summary.get("sim_seconds") or 0.0
    if not short_of_reference(spent, total):
        return None
    speed = summary.get("full_throttle_short_speed_mps")
    ref = summary.get("full_throttle_short_ref_mps")
    over = (f" (over those steps a mean {speed:.2f} m/s against {ref:.2f})"
            if speed is not None and ref is not None else "")
    return (f"warning: the throttle was at its top for {spent:.1f} s of {total:.1f} s while "
            f"the speed stayed {SHORTFALL_SPEED:g} m/s or more below the reference{over}: the "
            "vehicle cannot go faster there (a soil its wheels cannot push on, a slope too "
            "steep, first gear's top speed on loose soil, or its top speed), so the speed "
            "error measures the vehicle, not the controller")


STALL_FRACTION = 0.25
"""A run whose vehicle covered less than this share of the distance its reference asked for
(and over 1 m less) is reported with a warning (:func:`stall_warning`)."""


def stall_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the vehicle stayed (nearly) where it started although its
    reference asked it to move: a controller that cannot break it out of its settling ruts
    at a slow reference, say (the MPC at 0.3 m/s on terrain-1 held the pedal at 0.11-0.14
    and came 0.33 m in 30 s), which the full-throttle warning does not catch."""
    asked = summary.get("reference_distance_m") or 0.0
    came = summary.get("distance_m") or 0.0
    if asked - came <= 1.0 or came >= STALL_FRACTION * asked:
        return None
    return (f"warning: the vehicle came {came:.2f} m of the {asked:.1f} m its reference asked "
            f"for: it barely left its start (the speed error then measures a standstill)")


SLOW_SOLVE = 0.5
"""A run whose slowest MPC solve took more than this share of the control period is
reported with a warning (:func:`slow_solve_warning`)."""


def slow_solve_warning(summary: dict[str, Any], period: float) -> str | None:
    """A one-line warning if the MPC's slowest solve took more than SLOW_SOLVE of the
    control period ``period`` [s]: a real vehicle would have waited for its command (the
    simulation does not; osqp and qrqp took up to 180 ms and more on curved paths, daqp
    under 1 ms)."""
    slowest = summary.get("mpc_solve_ms_max")
    if slowest is None or not math.isfinite(slowest) or slowest <= SLOW_SOLVE * period * 1e3:
        return None
    return (f"warning: the MPC's slowest solve took {slowest:.0f} ms (99th percentile "
            f"{summary.get('mpc_solve_ms_p99', math.nan):.1f} ms, median "
            f"{summary.get('mpc_solve_ms_median', math.nan):.2f} ms) of the "
            f"{period * 1e3:.0f} ms control period: a real vehicle would have waited for "
            "its command (the default QP solver, daqp, takes under 1 ms)")


def reference_distance(trace) -> float:
    """[m] The distance the reference speed would have covered over the run (its integral
    over time, at the reference the vehicle was given at each step)."""
    t = np.asarray(trace.column("t_s"), dtype=float)
    if len(t) < 2:
        return 0.0
    ref = np.asarray(trace.column("v_ref_mps"), dtype=float)
    return float(np.sum(ref[:-1] * np.diff(t)))


OFF_PATH_M = DEFAULT_MAX_LATERAL_ERROR
"""[m] A run whose largest lateral error exceeds this left the path (a training episode
ends there): reported with a warning (:func:`off_path_warning`)."""


def left_path(worst: float | None) -> bool:
    """Whether a run whose largest lateral error was ``worst`` [m] left the path."""
    return worst is not None and math.isfinite(worst) and worst > OFF_PATH_M


def off_path_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the vehicle left the path: its speed error then measures a
    vehicle driving somewhere else (the PID at 4.5 m/s on the tight S-curve: 14.5 m off,
    and the lowest speed error of the rows)."""
    worst = summary.get("max_lateral_error_m")
    if not left_path(worst):
        return None
    return (f"warning: the vehicle left the path: its largest lateral error was {worst:.1f} m "
            f"(a training episode ends at {OFF_PATH_M:g} m), so its speed error is not that "
            "of following this path")


def flagged_runs(rows: list[dict[str, Any]], seconds: float,
                 label: Callable[[str], str] = str) -> tuple[list[str], list[str]]:
    """The runs of an evaluation (its result rows, of ``seconds`` each) whose speed error
    measures the vehicle rather than the controller, each as 'label(controller) (seed N)',
    in order of controller and seed: those that spent their time at full throttle short of
    the reference (:func:`short_of_reference`), and those that left the path
    (:func:`left_path`, with their largest lateral error)."""
    ordered = sorted(rows, key=lambda r: (r["controller"], r["seed"]))
    short = [f"{label(r['controller'])} (seed {r['seed']})" for r in ordered
             if short_of_reference(r.get("full_throttle_short_s"), seconds)]
    off = [f"{label(r['controller'])} (seed {r['seed']}, {r['max_lateral_error_m']:.1f} m)"
           for r in ordered if left_path(r.get("max_lateral_error_m"))]
    return short, off


def fallback_warning(summary: dict[str, Any]) -> str | None:
    """A one-line warning if the MPC fell back in more than FALLBACK_WARNING of the steps."""
    n = summary.get("mpc_fallbacks") or 0
    steps = summary.get("control_steps") or 0
    if steps and n > FALLBACK_WARNING * steps:
        return (f"warning: the MPC found no usable solution in {n} of {steps} control steps "
                f"({100 * n / steps:.0f}%); those steps braked or held the last plan")
    return None


@dataclass
class SimulationSetup:
    controller: str
    plant: str
    terrain: Terrain
    profile: SpeedProfile
    path: ReferencePath
    duration: float
    seed: int = 0
    open_loop: dict[str, float] | None = None
    mpc_options: dict[str, Any] | None = None
    policy: str | None = None
    model: str | None = None
    """Folder of an exported controller (``ac2mpc export``), for ``deployed``."""


def make_plant(kind: str, terrain: Terrain, seed: int):
    if kind == "vehicle":
        return Plant(terrain, seed=seed)
    if kind == "kinematic":
        return KinematicPlant(seed=seed)
    raise ParameterError(f"plant = {kind!r}; choose one of {', '.join(PLANTS)}")


def check_controller_inputs(setup: SimulationSetup) -> None:
    """A trained controller's policy (present, for its agent) or an exported controller's
    folder (present, readable): checked without building the controller, so that a command
    can refuse them before it creates any output."""
    if setup.controller in ("ac", "ac2mpc"):
        if not setup.policy:
            raise ParameterError(f"--controller {setup.controller} needs --policy PATH")
        policy_metadata(setup.policy, setup.controller)
    if setup.controller == "deployed":
        if not setup.model:
            raise ParameterError("--controller deployed needs --model DIR (from ac2mpc export)")
        policy_session(setup.model, read_controller(setup.model))


def make_controller(setup: SimulationSetup, control_period: float):
    """The controller ``setup`` names, built for its path and profile at ``control_period``
    [s] (a trained one from its policy, a deployed one from its export folder), its inputs
    checked first (:func:`check_controller_inputs`)."""
    check_controller_inputs(setup)
    if setup.controller == "open-loop":
        return OpenLoop(**(setup.open_loop or {}), control_period=control_period)
    if setup.controller == "mpc":
        return MPCController(setup.path, setup.profile, MPCConfig(**(setup.mpc_options or {})),
                             control_period=control_period)
    if setup.controller == "offset-free-mpc":
        return OffsetFreeMPCController(setup.path, setup.profile,
                                       MPCConfig(**(setup.mpc_options or {})),
                                       control_period=control_period)
    if setup.controller == "pid":
        return PIDController(setup.path, setup.profile, PIDSpeed(dt=control_period))
    if setup.controller in ("ac", "ac2mpc"):
        if setup.controller == "ac":
            return ACController(setup.policy, setup.path, setup.profile)

        return AC2MPCController(setup.policy, setup.path, setup.profile,
                                MPCConfig(**(setup.mpc_options or {})), control_period)
    if setup.controller == "deployed":
        return DeployedController(setup.model, setup.path, setup.profile, control_period)
    raise ParameterError(f"controller = {setup.controller!r}; choose one of "
                         f"{', '.join(CONTROLLERS)}")


def run_tracking(plant, controller, setup: SimulationSetup) -> tuple[RolloutResult, dict]:
    """Run and compute the tracking metrics (and the MPC's statistics, if it is one)."""
    # reference speed and lateral error for traces and metrics, whatever the controller does
    tracker = PathTracker(setup.path, setup.profile)
    result = rollout(plant, controller, setup.duration, tracker, PathTracker.columns)
    tr = result.trace
    metrics: dict[str, Any] = tracking_metrics(
        tr.column("t_s"), tr.column("speed_mps"), tr.column("accel_mps2"),
        tr.column("v_ref_mps"), tr.column("lateral_error_m"))
    stats = getattr(controller, "stats", None)
    if stats is not None and hasattr(stats, "summary"):
        metrics.update(stats.summary())
    else:
        metrics.update({"mpc_fallbacks": 0, "mpc_solve_ms_median": None,
                        "mpc_solve_ms_p99": None})
    return result, metrics


def simulate(setup: SimulationSetup, out: str | Path) -> dict[str, Any]:
    if setup.controller != "open-loop":
        check_path_start(setup.path)
    plant = make_plant(setup.plant, setup.terrain, setup.seed)
    controller = make_controller(setup, plant.control_period)
    warm_up()
    if setup.controller in ("mpc", "offset-free-mpc", "ac2mpc", "deployed"):  # load the solver
        rollout(make_plant(setup.plant, setup.terrain, setup.seed), controller, 0.3)
    result, metrics = run_tracking(plant, controller, setup)
    out = Path(out)
    result.trace.write_csv(out / "trace.csv")
    terrain_name = setup.terrain.name if setup.plant == "vehicle" else "none (kinematic)"
    title = f"{setup.controller} on the {setup.plant} plant, {terrain_name}, {setup.profile.name}"
    plot_simulation(result.trace, out / "simulation.png", title)
    summary = {
        "controller": setup.controller, "plant": setup.plant, "terrain": terrain_name,
        "profile": setup.profile.name, "path": setup.path.name, "seed": setup.seed,
        "control_steps": len(result.trace.rows),
        "policy": setup.policy,
        **({"model": setup.model} if setup.controller == "deployed" else {}),
        # a compensator's base comes from its policy (or export), so it is named here
        **({"base": controller.base_name} if getattr(controller, "base", None) is not None
           else {}),
        **plant_summary(result.trace, result.internals, result.sim_seconds,
                        result.wall_seconds),
        **metrics,
        **ends_passed(setup.path, setup.profile, result.trace),
        **shortfall_summary(result.trace),
        "reference_distance_m": reference_distance(result.trace),
    }
    summary = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in summary.items()}
    write_json(out / "summary.json", summary)
    return summary
