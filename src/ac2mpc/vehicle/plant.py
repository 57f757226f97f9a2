"""The plant: the vehicle on its terrain, stepped one control step at a time.

A controller sees only :class:`~ac2mpc.signals.Measurement` (what sensors on a real vehicle
give); the plant's internals (per-wheel sinkage, slip and load, engine speed, gear) are in
:class:`Internals`, for logging only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ac2mpc.errors import DivergenceError, ParameterError, check_range, check_seed
from ac2mpc.signals import Measurement
from ac2mpc.soil.contact import SOIL, C, contact_buffers, pack_soil
from ac2mpc.soil.course import Course, as_course
from ac2mpc.soil.grid import MAX_SOIL_BYTES, STATUS_GRID_FULL, SoilGrid
from ac2mpc.soil.params import RigidGround, SoilParams, Terrain
from ac2mpc.vehicle.dynamics import CS, STATUS_DIVERGED, D, P, S, W, advance, pack_vehicle
from ac2mpc.vehicle.params import RPM, VehicleParams

WHEELS = ("FL", "FR", "RL", "RR")

#: Plant integration step [s] and integration steps per control step (Chrono's setup).
PLANT_DT = 0.003
SUBSTEPS = 33
CONTROL_PERIOD = PLANT_DT * SUBSTEPS
TOP_SPEED = 20.2
"""[m/s] The vehicle's top speed on level rigid ground at full throttle (docs/plant.md):
less on soil and uphill."""
PLAUSIBLE = {"speed_mps": 40.0, "normal_force_weights": 5.0, "sinkage_radii": 1.0}
"""Bounds of a physically possible state, checked after every control step: speed twice the
vehicle's top speed on level rigid ground (20.2 m/s at full throttle, docs/plant.md); a
wheel's normal force five times the whole vehicle's weight (a wheel carries a quarter of it
at rest, about twice that when the vehicle is dropped 2 cm onto hard ground); a wheel's
lowest point deeper than its radius below the initial surface (the hub buried)."""
"""Duration of one control step [s]: 0.099 (a command is held for SUBSTEPS plant steps)."""


@dataclass(frozen=True)
class Internals:
    """Plant internals, for logs and validation; controllers must not use them."""

    sinkage: tuple[float, float, float, float]
    """Depth of each wheel's lowest point below the initial surface [m] (FL, FR, RL, RR);
    on rigid ground the tyre deflection."""
    node_sinkage: tuple[float, float, float, float]
    """SCM node sinkage under each wheel centre [m] (0 on rigid ground)."""
    slip: tuple[float, float, float, float]
    """Longitudinal slip (omega r - v)/max(|omega r|, |v|) [-]."""
    normal_force: tuple[float, float, float, float]
    """Vertical ground force on each wheel [N]."""
    traction: tuple[float, float, float, float]
    """Ground force along each wheel's heading [N]."""
    wheel_torque: tuple[float, float, float, float]
    """Drive plus brake torque on each wheel [N m]."""
    wheel_speed: tuple[float, float, float, float]
    """[rad/s]."""
    engine_rpm: float
    engine_torque: float
    """Net crank torque (throttle x map + losses) [N m]."""
    tc_out_rpm: float
    """Torque-converter output (gearbox input) speed [rpm]."""
    turbine_torque: float
    """[N m]."""
    gear: int
    chassis_z: float
    """Height of the sprung centre of mass [m]."""
    pitch_noseup_deg: float
    roll_deg: float
    """Left side up positive [deg]."""
    lateral_speed: float
    """[m/s]."""
    nodes_touched: int
    """SCM nodes that have carried load (0 on rigid ground)."""
    ground_height: float = 0.0
    """Height of the course's surface under the sprung centre of mass [m] (0 at x = 0)."""
    grade_percent: float = 0.0
    """The course's grade there [%]."""
    soil_front: str = ""
    """Name of the ground under the front axle (a soil, or rigid)."""
    soil_rear: str = ""


def check_pedals(command: float, steer_rate: float) -> None:
    """Raise a ParameterError naming the bad input (NaN fails every comparison)."""
    check_range("command", command, -1.0, 1.0)
    check_range("steer_rate", steer_rate, unit="rad/s")


def pack_course(course: Course) -> tuple[np.ndarray, np.ndarray]:
    """The course's kernel arrays: segments (rows of the layout ``CS``) and the packed
    deformable soils, one row each (zero-padded to the longest; a row of zeros if none)."""
    soils = course.soils
    packs = [pack_soil(soil) for soil in soils] or [np.zeros(SOIL.SIZE)]
    soil_rows = np.zeros((len(packs), max(len(p) for p in packs)))
    for k, pk in enumerate(packs):
        soil_rows[k, :len(pk)] = pk
    rows = np.zeros((len(course.segments), CS.SIZE))
    for k, (seg, s0) in enumerate(zip(course.segments, course.arc_starts(), strict=True)):
        rows[k, CS.S0] = s0
        rows[k, CS.SIN] = math.sin(seg.angle)
        rows[k, CS.COS] = math.cos(seg.angle)
        rows[k, CS.SOIL] = soils.index(seg.soil) if isinstance(seg.soil, SoilParams) else -1
    return rows, soil_rows


class Plant:
    """The high-fidelity plant: HMMWV-class vehicle on SCM soil or on rigid ground.

    ``step(command, steer_rate)`` advances one control step (33 steps of 3 ms): ``command``
    in [-1, 1] is throttle pedal when positive, brake pedal when negative; ``steer_rate``
    [rad/s] drives the steering angle (saturated at the actuator's rate and angle limits).
    ``seed`` drives the optional measurement noise; with the default (no noise) the plant is
    deterministic whatever the seed.

    The run starts as Chrono's do: at rest, wheels ``drop_height`` above the surface, dropped.
    A dropped vehicle loads the soil dynamically and, soil plasticity remembering the peak
    load, rests deeper than the static Bekker sinkage; ``lowering_time`` > 0 instead lowers it
    quasi-statically (a support force on each wheel fading out over that time).
    """

    def __init__(
        self,
        terrain: Terrain,
        vehicle: VehicleParams | None = None,
        seed: int = 0,
        *,
        grid_spacing: float = 0.05,
        dt: float = PLANT_DT,
        substeps: int = SUBSTEPS,
        speed_noise: float = 0.0,
        yaw_rate_noise: float = 0.0,
        drop_height: float = 0.02,
        lowering_time: float = 0.0,
        max_soil_bytes: int = MAX_SOIL_BYTES,
        settled: bool = False,
    ) -> None:
        if not isinstance(terrain, (SoilParams, RigidGround, Course)):
            raise ParameterError(f"terrain = {terrain!r} is not a SoilParams, RigidGround or "
                                 "Course")
        self.terrain = terrain
        self.course = course = as_course(terrain)
        self.vehicle = vehicle or VehicleParams()
        self.seed = check_seed("seed", seed)
        self.dt = check_range("dt", dt, 1e-4, 0.01, unit="s")
        if not isinstance(substeps, int) or substeps < 1:
            raise ParameterError(f"substeps = {substeps!r} must be an integer >= 1")
        self.substeps = substeps
        self.speed_noise = check_range("speed_noise", speed_noise, 0.0, None, unit="m/s")
        self.yaw_rate_noise = check_range("yaw_rate_noise", yaw_rate_noise, 0.0, None,
                                          unit="rad/s")
        self.drop_height = check_range("drop_height", drop_height, 0.0, 0.5, unit="m")
        self.lowering_time = check_range("lowering_time", lowering_time, 0.0, 60.0, unit="s")
        self.settled = bool(settled)
        self.rigid = course.all_rigid
        """Rigid ground everywhere (no soil storage)."""
        self._p, self._maps = pack_vehicle(self.vehicle, self.rigid, course.rigid_friction,
                                           grid_spacing, self.lowering_time)
        self.grid = SoilGrid(grid_spacing, max_bytes=max_soil_bytes,
                             step_tiles=int(self._p[P.STEP_TILES]))
        self._course, self._soils = pack_course(course)
        self._flat = all(seg.grade_percent == 0.0 for seg in course.segments)
        self._rows, self._work = contact_buffers(self.vehicle.wheel.radius,
                                                 self.vehicle.wheel.width, grid_spacing)
        self._contact = np.zeros((4, C.SIZE))
        self._mat = np.zeros((7, 7))
        self._rhs = np.zeros(7)
        self.state = np.zeros(S.SIZE)
        self._wdiag = np.zeros((4, W.SIZE))
        self._ddiag = np.zeros(D.SIZE)
        radius = self.vehicle.tyre.radius if self.rigid else self.vehicle.wheel.radius
        weight = self.vehicle.total_mass * 9.81
        start = course.segments[course.segment_index(0.0)]
        self._start_rigid = isinstance(start.soil, RigidGround)
        self._start_cos = math.cos(start.angle)
        if self.settled and not self._start_rigid:
            raise ParameterError("settled = true needs rigid ground at the start (x = 0): on "
                                 "soil the vehicle settles by sinking in; drop or lower it")
        sloped = any(seg.angle != 0.0 for seg in course.segments)
        self._plausible = (
            ("speed", PLAUSIBLE["speed_mps"], "m/s",
             "twice the top speed on level ground: "
             + ("the vehicle ran away down a slope steeper than the soil or the brakes can "
                "hold, or the integration went wrong" if sloped
                else "the integration went wrong")),
            ("wheel normal force", PLAUSIBLE["normal_force_weights"] * weight, "N",
             "five times the vehicle's weight: the integration went wrong"),
            ("wheel sinkage", PLAUSIBLE["sinkage_radii"] * radius, "m",
             "the wheel's radius: the vehicle would rest on its chassis, which the model "
             "does not include"))
        self.reset()

    def _place_settled(self) -> None:
        """Wheels at their tyres' static deflection under gravity's component into the
        ground, the body at the suspension's static equilibrium (pitched by the difference
        of the axle loads): a vehicle placed at rest instead of dropped. On a grade a dropped
        vehicle slides before its tyres carry load."""
        p, s = self._p, self.state
        cos = self._start_cos
        f0 = p[P.F0:P.F0 + 4]
        zw = p[P.TR] - (f0 + p[P.MU] * 9.81) * cos / p[P.TKZ]
        s[S.ZW:S.ZW + 4] = zw
        # each spring carries its share of the body's weight into the ground, F0 cos(theta)
        att = zw + p[P.H0] + f0 * (1.0 - cos) / p[P.KS:P.KS + 4]
        xf, xr = p[P.CX], p[P.CX + 2]
        front, rear = 0.5 * (att[0] + att[1]), 0.5 * (att[2] + att[3])
        s[S.PITCH] = (rear - front) / (xf - xr)
        s[S.Z] = front + xf * s[S.PITCH]

    @property
    def control_period(self) -> float:
        """Duration of one control step [s]."""
        return self.dt * self.substeps

    def reset(self) -> Measurement:
        """At rest, wheels ``drop_height`` above a fresh surface, first gear, engine stopped."""
        self.grid.reset()
        self._rng = np.random.default_rng(self.seed)
        s = self.state
        s[:] = 0.0
        radius = self.vehicle.tyre.radius if self._start_rigid else self.vehicle.wheel.radius
        s[S.ZW:S.ZW + 4] = radius + self.drop_height
        s[S.Z] = radius + self.drop_height + self.vehicle.chassis.cg_above_axles
        if self.settled:
            self._place_settled()
        s[S.GEAR] = 1
        self._wdiag[:] = 0.0
        self._ddiag[:] = 0.0
        self._last_accel = 0.0
        return self.measurement()

    def step(self, command: float, steer_rate: float = 0.0) -> Measurement:
        """One control step with the pedal ``command`` and steering rate held."""
        command = float(command)
        steer_rate = float(steer_rate)
        if not (-1.0 <= command <= 1.0 and math.isfinite(steer_rate)):
            check_pedals(command, steer_rate)
        return self._control_step(max(command, 0.0), max(-command, 0.0), steer_rate)

    def step_pedals(self, throttle: float, brake: float, steer_rate: float = 0.0) -> Measurement:
        """One control step with separate pedals, each in [0, 1]."""
        check_range("throttle", throttle, 0.0, 1.0)
        check_range("brake", brake, 0.0, 1.0)
        check_range("steer_rate", steer_rate, unit="rad/s")
        return self._control_step(float(throttle), float(brake), float(steer_rate))

    def _control_step(self, throttle: float, brake: float, steer_rate: float) -> Measurement:
        u0 = self.state[S.U]
        self._advance(self.substeps, throttle, brake, steer_rate)
        self._check_plausible()
        self._last_accel = float(self.state[S.U] - u0) / self.control_period
        return self.measurement()

    def _check_plausible(self) -> None:
        """Refuse states no real run reaches (bounds ``self._plausible``, from PLAUSIBLE): an
        integration that went wrong without going non-finite, as with soil far stiffer than
        any measured one."""
        values = (math.hypot(self.state[S.U], self.state[S.V]),
                  float(self._wdiag[:, W.FZ].max()), float(self._wdiag[:, W.SINK].max()))
        for value, (what, limit, unit, why) in zip(values, self._plausible, strict=True):
            if value > limit:
                t = float(self.state[S.TIME])
                raise DivergenceError(
                    f"{what} {value:.4g} {unit} at t = {t:.3f} s on {self.terrain.name} "
                    f"exceeds {limit:.4g} {unit}, {why}", t)

    def _advance(self, n: int, throttle: float, brake: float, steer_rate: float) -> None:
        # The kernel stops before a step that could exhaust the soil storage; grow, resume.
        done = 0
        while done < n:
            keys, slots, data, meta = self.grid.state_arrays()
            status, k = advance(
                self.state, self._p, *self._maps, keys, slots, data, meta, self._course,
                self._soils, self._rows, self._work, self._contact, self._mat, self._rhs,
                self._wdiag,
                self._ddiag, n - done, self.dt, throttle, brake, steer_rate)
            done += k
            if status == STATUS_GRID_FULL:
                self.grid.make_room(float(self.state[S.X]), float(self.state[S.Y]))
            elif status == STATUS_DIVERGED:
                t = float(self.state[S.TIME])
                raise DivergenceError(
                    f"plant state became non-finite at t = {t:.3f} s "
                    f"(terrain {self.terrain.name}); the integration diverged", t)

    def measurement(self) -> Measurement:
        s = self.state.tolist()
        speed = s[S.U]
        yaw_rate = s[S.R]
        if self.speed_noise > 0.0:
            speed += float(self._rng.normal(0.0, self.speed_noise))
        if self.yaw_rate_noise > 0.0:
            yaw_rate += float(self._rng.normal(0.0, self.yaw_rate_noise))
        return Measurement(s[S.TIME], self.ground_x(s[S.X]), s[S.Y], s[S.YAW], speed, yaw_rate,
                           s[S.STEER], self._last_accel)

    def ground_x(self, arc: float) -> float:
        """The ground's x [m] at the distance ``arc`` along the surface (the state's x)."""
        return arc if self._flat else self.course.x_of_arc(arc)

    def ground(self) -> tuple[float, float, str, str]:
        """Under the vehicle now: (surface height [m], grade [%], soil under the front axle,
        soil under the rear axle)."""
        s = self.state
        x = self.ground_x(float(s[S.X]))
        c = self.course
        cy = math.cos(float(s[S.YAW]))
        front = self.ground_x(float(s[S.X] + self._p[P.CX] * cy))
        rear = self.ground_x(float(s[S.X] + self._p[P.CX + 2] * cy))
        return c.height(x), c.grade_percent(x), c.soil_name(front), c.soil_name(rear)

    def internals(self) -> Internals:
        s, wd, dd = self.state, self._wdiag, self._ddiag

        height, grade, front, rear = self.ground()

        def four(col: int) -> tuple[float, float, float, float]:
            return tuple(float(x) for x in wd[:, col])  # type: ignore[return-value]

        return Internals(
            sinkage=four(W.SINK), node_sinkage=four(W.SINK_SCM), slip=four(W.SLIP),
            normal_force=four(W.FZ), traction=four(W.FL), wheel_torque=four(W.TORQUE),
            wheel_speed=tuple(float(x) for x in s[S.OMEGA:S.OMEGA + 4]),  # type: ignore[arg-type]
            engine_rpm=float(s[S.ENGINE] / RPM), engine_torque=float(dd[D.ENGINE_TORQUE]),
            tc_out_rpm=float(dd[D.TC_OUT] / RPM), turbine_torque=float(dd[D.TURBINE_TORQUE]),
            gear=int(s[S.GEAR]), chassis_z=float(s[S.Z]),
            # the body's pitch in the world: relative to the ground plus the ground's
        pitch_noseup_deg=float(math.degrees(math.atan(grade / 100.0) - s[S.PITCH])),
            roll_deg=float(math.degrees(s[S.ROLL])), lateral_speed=float(s[S.V]),
            nodes_touched=self.grid.nodes_touched, ground_height=height,
            grade_percent=grade, soil_front=front, soil_rear=rear)

    @property
    def time(self) -> float:
        return float(self.state[S.TIME])
