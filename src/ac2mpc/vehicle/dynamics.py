"""The vehicle's equations of motion and their integration (a numba kernel).

State layout ``S`` (a :func:`~ac2mpc.jit.layout`), all SI, world frame x forward at start,
y left, z up:

==========  =====================================================================
S.X, S.Y    position of the sprung centre of mass [m]
S.Z         its height [m]
S.YAW       heading psi [rad]
S.PITCH     pitch theta, nose *down* positive (right-handed about body y) [rad]
S.ROLL      roll phi, left side up positive [rad]
S.U, S.V    forward and leftward velocity in the heading frame [m/s]
S.W         vertical velocity of the sprung mass [m/s]
S.P, S.Q    roll and pitch rates [rad/s]
S.R         yaw rate [rad/s]
S.ZW+i      height of wheel centre i (FL, FR, RL, RR) [m]
S.WZ+i      its vertical velocity [m/s]
S.OMEGA+i   wheel spin, positive rolling forward [rad/s]
S.STEER     steering angle of the equivalent bicycle [rad]
S.ENGINE    crank speed [rad/s]
S.GEAR      gear index 1..3
S.SHIFT_T   time of the last gear shift [s]
S.TIME      simulated time [s]
==========  =====================================================================

Model (the simplest one that keeps what matters here): a sprung body with heave, pitch and
roll on four spring-damper corners; planar motion (u, v, yaw) of the whole vehicle; four
unsprung wheel masses moving vertically; four wheel spins coupled by the driveline's open
differentials and shaft inertias (a 4x4 mass matrix); crank speed coupled to the driveline
through the torque converter. Tyre/soil forces act at the wheel centres with their moments;
the drive and brake torques react on the sprung body, and the horizontal forces act at the
wheel centres, so that load moves between axles under throttle and braking.

Integration: semi-implicit Euler at the plant step (3 ms). Forces are computed once per step
from the state at its start (as Chrono does); the stiff parts are integrated linearly
implicitly: the contact's secant slip sensitivities couple wheel spins and planar chassis
velocities in one 7x7 solve, the unsprung vertical motion uses the contact's and suspension's
stiffness and damping, the brakes their secant damping.
"""

from __future__ import annotations

import math

import numpy as np

from ac2mpc.jit import inline_kernel, kernel, layout
from ac2mpc.soil.contact import C, scm_wheel_contact_mixed, tiles_per_wheel
from ac2mpc.soil.grid import META, STATUS_GRID_FULL
from ac2mpc.vehicle.params import RPM, VehicleParams

G = 9.81
STICK_SPEED = 0.05
"""[m/s] Sliding speed of the tyre on rigid ground below which its friction rises from the
sliding value to the peak (static friction; :func:`tyre_contact`)."""

# --- state (the table in the module docstring) ------------------------------------------
S = layout("State", "X", "Y", "Z", "YAW", "PITCH", "ROLL", "U", "V", "W", "P", "Q", "R",
           ("ZW", 4), ("WZ", 4), ("OMEGA", 4), "STEER", "ENGINE", "GEAR", "SHIFT_T", "TIME")

# --- packed parameters (pack_vehicle) ------------------------------------------------------
P = layout("VehiclePack",
           # chassis and wheels
           "MS", "IXX", "IYY", "IZZ", "MTOT", "MU", "JW", "RW", "WIDTH", "H0",
           "TRAVEL", "KSTOP", "WHEELBASE", "TRACK",
           # powertrain and brakes
           "JE", "NGEARS", "UP", "DOWN", "LATENCY", "KF", "JT", "JDS", "JCB", "JAS", "JAB",
           "TBRAKE", "BRAKE_EPS",
           # tyre on rigid ground
           "TR", "TKZ", "TCZ", "TRR", "TDFX", "TSXM", "TSXS", "TFXS", "TDFY", "TFYM", "TSYM",
           "TSYS", "TFYS", "MU_GROUND",
           # steering, ground, lowering
           "SMAX", "SRATE", "RIGID", "SPACING", "LOWER_T",
           "STEP_TILES",  # the most tiles the four wheels may allocate in one step
           ("CX", 4),  # corner x
           ("CY", 4),  # corner y
           ("KS", 4),  # wheel rate
           ("CB", 4),  # bump damping
           ("CR", 4),  # rebound damping
           ("F0", 4),  # spring preload at static equilibrium
           ("GEAR", 6))  # gear ratios (up to 6)

# --- per-wheel and scalar diagnostics (values at the end of the last step) ---------------
W = layout("WheelDiagnostics", "SINK", "SINK_SCM", "SLIP", "FZ", "FL", "FA", "TORQUE",
           "HITS", "LOADED", "INV_B", "WORK", "COS", "SIN")
D = layout("Diagnostics", "ENGINE_TORQUE", "TC_OUT", "TURBINE_TORQUE", "PUMP_TORQUE", "AX",
           "AY")

# --- the course (pack_course): one row per segment, in order along the ground -------------
CS = layout("CourseSegment", "S0", "SIN", "COS", "SOIL")
"""S0: the segment's start as distance along the surface from x = 0 [m]; SIN, COS of its
inclination; SOIL: its row of the soil array, -1 for rigid ground."""

STATUS_DIVERGED = 2


def pack_vehicle(v: VehicleParams, rigid: bool, ground_friction: float, spacing: float,
                 lowering_time: float = 0.0):
    """Flat arrays for the kernel: parameters and the four powertrain maps.

    ``lowering_time`` > 0 lowers the vehicle onto the ground by a support force on each wheel
    that falls linearly from the corner's full weight to zero over that time (quasi-static
    loading); 0 lets it drop.
    """
    p = np.zeros(P.SIZE)
    c, w, s, pt, t, st = v.chassis, v.wheel, v.suspension, v.powertrain, v.tyre, v.steering
    corners = v.corner_positions()
    p[P.MS] = c.mass
    p[P.IXX] = c.roll_inertia
    p[P.IYY] = c.pitch_inertia
    p[P.MU] = w.unsprung_mass
    p[P.IZZ] = c.yaw_inertia + w.unsprung_mass * float(np.sum(corners**2))
    p[P.MTOT] = v.total_mass
    p[P.JW] = w.spin_inertia
    p[P.RW] = w.radius
    p[P.WIDTH] = w.width
    p[P.H0] = c.cg_above_axles
    p[P.TRAVEL] = s.travel
    p[P.KSTOP] = s.stop_stiffness
    p[P.WHEELBASE] = c.wheelbase
    p[P.TRACK] = c.track
    p[P.JE] = pt.crank_inertia
    p[P.NGEARS] = len(pt.gear_ratios)
    p[P.UP] = pt.upshift_rpm * RPM
    p[P.DOWN] = pt.downshift_rpm * RPM
    p[P.LATENCY] = pt.shift_latency
    p[P.KF] = pt.final_ratio
    p[P.JT] = pt.turbine_inertia
    p[P.JDS] = pt.driveshaft_inertia
    p[P.JCB] = pt.central_box_inertia
    p[P.JAS] = pt.axle_shaft_inertia
    p[P.JAB] = pt.axle_box_inertia
    p[P.TBRAKE] = pt.brake_torque
    p[P.BRAKE_EPS] = pt.brake_speed_eps
    p[P.TR] = t.radius
    p[P.TKZ] = t.vertical_stiffness
    p[P.TCZ] = t.vertical_damping
    p[P.TRR] = t.rolling_resistance
    p[P.TDFX] = t.slip_stiffness_x
    p[P.TSXM] = t.slip_peak_x
    p[P.TSXS] = t.slip_slide_x
    p[P.TFXS] = t.slide_ratio_x
    p[P.TDFY] = t.slip_stiffness_y
    p[P.TFYM] = t.peak_ratio_y
    p[P.TSYM] = t.slip_peak_y
    p[P.TSYS] = t.slip_slide_y
    p[P.TFYS] = t.slide_ratio_y
    p[P.MU_GROUND] = ground_friction
    p[P.SMAX] = st.max_angle
    p[P.SRATE] = st.max_rate
    p[P.RIGID] = 1.0 if rigid else 0.0
    p[P.SPACING] = spacing
    p[P.STEP_TILES] = 4 * tiles_per_wheel(w.radius, w.width, spacing)
    p[P.LOWER_T] = lowering_time
    p[P.CX:P.CX + 4] = corners[:, 0]
    p[P.CY:P.CY + 4] = corners[:, 1]
    p[P.KS:P.KS + 4] = [s.front_stiffness] * 2 + [s.rear_stiffness] * 2
    p[P.CB:P.CB + 4] = [s.front_damping_bump] * 2 + [s.rear_damping_bump] * 2
    p[P.CR:P.CR + 4] = [s.front_damping_rebound] * 2 + [s.rear_damping_rebound] * 2
    p[P.F0:P.F0 + 4] = v.static_corner_loads()
    p[P.GEAR:P.GEAR + len(pt.gear_ratios)] = pt.gear_ratios
    maps = tuple(np.array(m, dtype=np.float64) for m in
                 (pt.engine_map, pt.loss_map, pt.tc_capacity, pt.tc_torque_ratio))
    return p, maps


@inline_kernel
def interp(table, x):
    """Piecewise-linear interpolation in a (n, 2) table, clamped at both ends."""
    n = table.shape[0]
    if x <= table[0, 0]:
        return table[0, 1]
    if x >= table[n - 1, 0]:
        return table[n - 1, 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if table[mid, 0] <= x:
            lo = mid
        else:
            hi = mid
    f = (x - table[lo, 0]) / (table[hi, 0] - table[lo, 0])
    return table[lo, 1] + f * (table[hi, 1] - table[lo, 1])


@inline_kernel
def torque_converter(tc_cap, tc_tr, w_in, w_out):
    """(pump torque loading the crank, turbine torque driving the gearbox) [N m].

    Chrono's ChShaftsTorqueConverter: speed ratio R = w_out/w_in; pump torque (w_in/K(R))^2,
    turbine torque TR(R) times it; for R > 1 the flow reverses (K at 2 - R, ratio 1).
    """
    if w_in <= 1e-8:
        return 0.0, 0.0
    ratio = w_out / w_in
    if ratio < 0.0:
        ratio = 0.0
    if ratio <= 1.0:
        k = interp(tc_cap, ratio)
        t_pump = (w_in / k) ** 2
        return t_pump, interp(tc_tr, ratio) * t_pump
    k = interp(tc_cap, 2.0 - ratio)
    t_pump = -((w_in / k) ** 2)
    return t_pump, t_pump


@inline_kernel
def _tmeasy_curve(s, df0, fm, sm, fs, ss):
    """TMeasy's force against combined slip: rational rise to the peak (sm, fm), smooth
    fall to the sliding value fs at ss, flat beyond."""
    if s <= sm:
        if df0 < 2.0 * fm / sm:
            df0 = 2.0 * fm / sm
        sn = s / sm
        p = df0 * sm / fm - 2.0
        return df0 * s / (1.0 + sn * (sn + p))
    if s >= ss:
        return fs
    x = (s - sm) / (ss - sm)
    return fm + (fs - fm) * x * x * (3.0 - 2.0 * x)


@inline_kernel
def tyre_contact(p, zc, v_l, v_a, v_z, omega, out, wi):
    """Slip-based tyre on rigid flat ground; results in the ``C`` layout of the SCM kernel."""
    for c in range(C.SIZE):
        out[wi, c] = 0.0
    r0 = p[P.TR]
    defl = r0 - zc
    if defl <= 0.0:
        return
    fz = p[P.TKZ] * defl - p[P.TCZ] * v_z
    if fz <= 0.0:
        return
    mu = p[P.MU_GROUND]
    r_eff = (2.0 * r0 + zc) / 3.0
    v_wheel = omega * r_eff
    vref = abs(v_wheel) + 0.01
    sx = (v_wheel - v_l) / vref
    sy = -v_a / vref
    s = math.sqrt(sx * sx + sy * sy)
    c = 0.0
    if s > 1e-12:
        ca = sx / s
        sa = sy / s
        df0 = math.hypot(p[P.TDFX] * ca, p[P.TDFY] * sa) * fz
        fm = math.hypot(mu * ca, mu * p[P.TFYM] * sa) * fz
        sm = math.hypot(p[P.TSXM] * ca, p[P.TSYM] * sa)
        fs = math.hypot(mu * p[P.TFXS] * ca, mu * p[P.TFYM] * p[P.TFYS] * sa) * fz
        # static friction: at sliding speeds below STICK_SPEED the sliding force rises to the
        # peak (a Stribeck blend). TMeasy's slip is undefined at standstill, where 1 mm/s of
        # creep under a locked wheel already reads as full sliding (Chrono switches to a
        # deflection model there); without this a braked vehicle could not stand on a grade.
        v_slip = s * vref
        if v_slip < 4.0 * STICK_SPEED:
            fs += (fm - fs) * math.exp(-(v_slip / STICK_SPEED) ** 2)
        ss = math.hypot(p[P.TSXS] * ca, p[P.TSYS] * sa)
        f = _tmeasy_curve(s, df0, fm, sm, fs, ss)
        c = f / (s * vref)  # force per unit slip velocity (secant)
    else:
        c = p[P.TDFX] * fz / vref
    f_l = c * (v_wheel - v_l)
    f_a = -c * v_a
    m_rr = -p[P.TRR] * fz * r0 * math.tanh(omega)
    out[wi, C.FL] = f_l
    out[wi, C.FA] = f_a
    out[wi, C.FZ] = fz
    out[wi, C.ML] = zc * f_a
    out[wi, C.MA] = -zc * f_l + m_rr
    out[wi, C.S0] = c
    out[wi, C.S1] = c * r_eff
    out[wi, C.S2] = c * r_eff * r_eff
    out[wi, C.KZ] = p[P.TKZ]
    out[wi, C.CZ] = p[P.TCZ]
    out[wi, C.LOADED] = 1.0


@inline_kernel
def _solve_spd(a, b, n):
    """Solve a x = b in place (b becomes x) for a symmetric positive definite a, by LDL^T
    without pivoting from the lower triangle; L overwrites the strict lower triangle, D the
    diagonal. Returns False if a pivot is not positive (a is not positive definite, or not
    finite)."""
    for i in range(n):
        for j in range(i):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k] * a[k, k]
            a[i, j] = acc / a[j, j]
        d = a[i, i]
        for k in range(i):
            d -= a[i, k] * a[i, k] * a[k, k]
        if not d > 0.0:
            return False
        a[i, i] = d
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= a[i, k] * b[k]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i] / a[i, i]
        for k in range(i + 1, n):
            acc -= a[k, i] * b[k]
        b[i] = acc
    return True


@inline_kernel
def segment_at(course, s):
    """The row of ``course`` whose segment holds the distance ``s`` along the surface (the
    first one before its start)."""
    k = 0
    for i in range(1, course.shape[0]):
        if s >= course[i, CS.S0]:
            k = i
    return k


@inline_kernel
def _wheel_forces(state, p, keys, slots, data, meta, course, soils, rows, work, contact, wdiag,
                  dt, cy, sy, u, v, r):
    """The contact at every wheel (tyre on rigid ground, or SCM soil) from the state at the
    step's start, into ``contact`` and ``wdiag``. The ground under a wheel is that of the
    course segment under its centre; on soil, the nodes of its patch that lie in a
    neighbouring soil segment take that soil. Returns STATUS_GRID_FULL if the soil storage
    must grow first, else 0."""
    rw = p[P.RW]
    spacing = p[P.SPACING]
    # Ackermann steering of the front wheels from the bicycle angle.
    delta = state[S.STEER]
    tan_d = math.tan(delta)
    wb = p[P.WHEELBASE]
    half_t = 0.5 * p[P.TRACK]
    # each front wheel's angle is atan2(wb tan_d, wb -/+ half_t tan_d): its cosine and sine
    # follow without trigonometry
    ay = wb * tan_d
    ax_left = wb - half_t * tan_d
    ax_right = wb + half_t * tan_d
    h_left = 1.0 / math.sqrt(ax_left * ax_left + ay * ay)
    h_right = 1.0 / math.sqrt(ax_right * ax_right + ay * ay)

    # --- contact forces at every wheel -----------------------------------------------
    for i in range(4):
        xi = p[P.CX + i]
        yi = p[P.CY + i]
        cd = 1.0
        sd = 0.0
        if i == 0:
            cd = ax_left * h_left
            sd = ay * h_left
        elif i == 1:
            cd = ax_right * h_right
            sd = ay * h_right
        wdiag[i, W.COS] = cd
        wdiag[i, W.SIN] = sd
        vbx = u - r * yi
        vby = v + r * xi
        vl = vbx * cd + vby * sd
        va = -vbx * sd + vby * cd
        vz = state[S.WZ + i]
        zc = state[S.ZW + i]
        om = state[S.OMEGA + i]
        xw = state[S.X] + xi * cy - yi * sy
        k = segment_at(course, xw)
        here = int(course[k, CS.SOIL])
        if here < 0:
            tyre_contact(p, zc, vl, va, vz, om, contact, i)
            wdiag[i, W.SINK] = p[P.TR] - zc
            r_roll = p[P.TR]
        else:
            yw = state[S.Y] + xi * sy + yi * cy
            # a soil boundary under the patch (nodes within a radius of the centre)
            lo = here
            hi = here
            boundary = math.inf
            if k + 1 < course.shape[0] and course[k + 1, CS.S0] < xw + rw:
                nxt = int(course[k + 1, CS.SOIL])
                if nxt >= 0 and nxt != here:
                    hi = nxt
                    boundary = course[k + 1, CS.S0]
            # the boundary behind, unless one ahead took the patch's second soil (a boundary
            # ahead to the same soil or a rigid segment once hid the one behind)
            if boundary == math.inf and k > 0 and course[k, CS.S0] > xw - rw:
                prv = int(course[k - 1, CS.SOIL])
                if prv >= 0 and prv != here:
                    lo = prv
                    boundary = course[k, CS.S0]
            status = scm_wheel_contact_mixed(
                keys, slots, data, meta, soils[lo], soils[hi], boundary, spacing,
                xw, yw, zc, cy * cd - sy * sd, sy * cd + cy * sd, rw, p[P.WIDTH],
                vl, va, vz, om, r, dt, wdiag[i, W.INV_B], rows, work, contact, i)
            if status == STATUS_GRID_FULL:
                return STATUS_GRID_FULL
            wdiag[i, W.SINK] = rw - zc
            wdiag[i, W.SINK_SCM] = contact[i, C.SINK_CENTRE]
            wdiag[i, W.HITS] = contact[i, C.HITS]
            wdiag[i, W.INV_B] = contact[i, C.INV_B]
            wdiag[i, W.WORK] += contact[i, C.WORK]
            r_roll = rw
        wdiag[i, W.LOADED] = contact[i, C.LOADED]
        wdiag[i, W.FZ] = contact[i, C.FZ]
        wdiag[i, W.FL] = contact[i, C.FL]
        wdiag[i, W.FA] = contact[i, C.FA]
        vw = om * r_roll
        den = max(abs(vw), abs(vl), 1e-3)
        wdiag[i, W.SLIP] = (vw - vl) / den

    return 0


@inline_kernel
def _powertrain(state, p, emap, lmap, tc_cap, tc_tr, ddiag, throttle, t):
    """Gear shifts (on torque-converter output speed, after the shift latency), engine and
    torque-converter torques. Returns (gear ratio, crank speed, engine torque, pump torque,
    drive torque at each wheel)."""
    kf = p[P.KF]
    # --- powertrain --------------------------------------------------------------------
    gear = int(state[S.GEAR])
    ratio = p[P.GEAR + gear - 1]
    w_mean = 0.25 * (state[S.OMEGA] + state[S.OMEGA + 1] + state[S.OMEGA + 2]
                     + state[S.OMEGA + 3])
    w_turb = w_mean / (kf * ratio)
    if t - state[S.SHIFT_T] >= p[P.LATENCY]:
        if w_turb > p[P.UP] and gear < int(p[P.NGEARS]):
            gear += 1
            state[S.SHIFT_T] = t
        elif w_turb < p[P.DOWN] and gear > 1:
            gear -= 1
            state[S.SHIFT_T] = t
        if gear != int(state[S.GEAR]):
            state[S.GEAR] = gear
            ratio = p[P.GEAR + gear - 1]
            w_turb = w_mean / (kf * ratio)
    we = state[S.ENGINE]
    t_engine = throttle * interp(emap, we) + interp(lmap, we)
    t_pump, t_turb = torque_converter(tc_cap, tc_tr, we, w_turb)
    ddiag[D.ENGINE_TORQUE] = t_engine
    ddiag[D.TC_OUT] = w_turb
    ddiag[D.TURBINE_TORQUE] = t_turb
    ddiag[D.PUMP_TORQUE] = t_pump
    drive = t_turb / (4.0 * kf * ratio)  # open differentials: equal torque at each wheel

    return ratio, we, t_engine, t_pump, drive


@inline_kernel
def _planar_solve(state, p, contact, wdiag, ddiag, mat, rhs, dt, brake, u, v, r, ratio, drive,
                  we, t_engine, t_pump, gx, gy):
    """Planar chassis velocities and wheel spins, linearly implicit in one 7x7 solve; updates
    the spins and the crank speed. (gx, gy): gravity's component in the ground plane, in
    the heading frame [m/s^2]. Returns (solved, u, v, r after the step, ax, ay)."""
    mtot = p[P.MTOT]
    jw = p[P.JW]
    kf = p[P.KF]
    # --- implicit solve for planar velocities and wheel spins ----------------------------
    # Unknowns: du, dv, dr, domega_0..3.
    for a in range(7):  # fixed counts: stores, not a call to memset
        for b in range(7):
            mat[a, b] = 0.0
    mat[0, 0] = mtot
    mat[1, 1] = mtot
    mat[2, 2] = p[P.IZZ]
    # Driveline mass matrix: each shaft adds J c c^T, c mapping wheel spins to its speed.
    ct = 1.0 / (4.0 * kf * ratio)
    cds = 1.0 / (4.0 * kf)
    cax = 1.0 / (2.0 * kf)
    jt = p[P.JT] * ct * ct + (p[P.JDS] + p[P.JCB]) * cds * cds
    jax = p[P.JAS] * cax * cax + p[P.JAB] * 0.25
    for a in range(4):
        for b in range(4):
            m_ab = jt
            if (a < 2) == (b < 2):
                m_ab += jax
            if a == b:
                m_ab += jw
            mat[3 + a, 3 + b] = m_ab
    fx_sum = 0.0
    fy_sum = 0.0
    mz_sum = 0.0
    for i in range(4):
        cd = wdiag[i, W.COS]
        sd = wdiag[i, W.SIN]
        xi = p[P.CX + i]
        yi = p[P.CY + i]
        fbx = contact[i, C.FL] * cd - contact[i, C.FA] * sd
        fby = contact[i, C.FL] * sd + contact[i, C.FA] * cd
        fx_sum += fbx
        fy_sum += fby
        mz_sum += xi * fby - yi * fbx + contact[i, C.MZ]
        # Jacobian rows of (v_l, v_a) with respect to (u, v, r).
        g_l0 = cd
        g_l1 = sd
        g_l2 = -yi * cd + xi * sd
        g_a0 = -sd
        g_a1 = cd
        g_a2 = yi * sd + xi * cd
        s0 = contact[i, C.S0] * dt
        s1 = contact[i, C.S1] * dt
        gl = (g_l0, g_l1, g_l2)
        ga = (g_a0, g_a1, g_a2)
        for a in range(3):
            for b in range(3):
                mat[a, b] += s0 * (gl[a] * gl[b] + ga[a] * ga[b])
            mat[a, 3 + i] -= s1 * gl[a]
            mat[3 + i, a] -= s1 * gl[a]
        brake_c = brake * p[P.TBRAKE] / math.sqrt(
            state[S.OMEGA + i] ** 2 + p[P.BRAKE_EPS] ** 2)
        mat[3 + i, 3 + i] += (contact[i, C.S2] + contact[i, C.SPIN_DAMP] + brake_c) * dt
        rhs[3 + i] = dt * (contact[i, C.MA] + drive - brake_c * state[S.OMEGA + i])
        wdiag[i, W.TORQUE] = drive - brake_c * state[S.OMEGA + i]
    rhs[0] = dt * (fx_sum + mtot * v * r + mtot * gx)
    rhs[1] = dt * (fy_sum - mtot * u * r + mtot * gy)
    rhs[2] = dt * mz_sum
    if not _solve_spd(mat, rhs, 7):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    u_new = u + rhs[0]
    v_new = v + rhs[1]
    r_new = r + rhs[2]
    ax = rhs[0] / dt - v * r
    ay = rhs[1] / dt + u * r
    ddiag[D.AX] = ax
    ddiag[D.AY] = ay
    for i in range(4):
        state[S.OMEGA + i] += rhs[3 + i]
    state[S.ENGINE] = we + dt * (t_engine - t_pump) / p[P.JE]

    return True, u_new, v_new, r_new, ax, ay


@inline_kernel
def _vertical(state, p, contact, wdiag, dt, t, ax, ay, gx, gy, gz):
    """Suspension forces, the sprung body's heave, pitch and roll, and the unsprung masses'
    motion normal to the ground (linearly implicit in contact and suspension stiffness and
    damping). gz: gravity's component into the ground; (gx, gy) its component in the ground
    plane, which the unsprung masses need from the body as they need their acceleration."""
    ms = p[P.MS]
    mu_ = p[P.MU]
    h0 = p[P.H0]
    # --- suspension, sprung body and unsprung masses -------------------------------------
    zs = state[S.Z]
    pitch = state[S.PITCH]
    roll = state[S.ROLL]
    w = state[S.W]
    pr = state[S.P]
    qr = state[S.Q]
    f_heave = -ms * gz
    support = 0.0
    if t < p[P.LOWER_T]:
        support = 1.0 - t / p[P.LOWER_T]
    m_roll = 0.0
    m_pitch = 0.0
    for i in range(4):
        xi = p[P.CX + i]
        yi = p[P.CY + i]
        z_att = zs - xi * pitch + yi * roll
        w_att = w - xi * qr + yi * pr
        zw = state[S.ZW + i]
        wz = state[S.WZ + i]
        comp = h0 - (z_att - zw)
        comp_rate = wz - w_att
        k = p[P.KS + i]
        c = p[P.CB + i] if comp_rate > 0.0 else p[P.CR + i]
        fs = p[P.F0 + i] + k * comp + c * comp_rate
        k_eff = k
        over = abs(comp) - p[P.TRAVEL]
        if over > 0.0:
            fs += p[P.KSTOP] * over * (1.0 if comp > 0.0 else -1.0)
            k_eff += p[P.KSTOP]
        f_heave += fs
        # Horizontal forces reach the body at the wheel centre, less what accelerates the
        # unsprung mass; drive/brake torques and overturning moments react on the body.
        cd = wdiag[i, W.COS]
        sd = wdiag[i, W.SIN]
        ftx = contact[i, C.FL] * cd - contact[i, C.FA] * sd - mu_ * (ax - gx)
        fty = contact[i, C.FL] * sd + contact[i, C.FA] * cd - mu_ * (ay - gy)
        rz = zw - zs
        torque = wdiag[i, W.TORQUE]
        m_roll += yi * fs - rz * fty + contact[i, C.ML] * cd + torque * sd
        m_pitch += rz * ftx - xi * fs + contact[i, C.ML] * sd - torque * cd
        # Unsprung vertical motion, linearly implicit in contact + suspension.
        f_net = contact[i, C.FZ] - fs - mu_ * gz + support * (p[P.F0 + i] + mu_ * gz)
        k_tot = contact[i, C.KZ] + k_eff
        c_tot = contact[i, C.CZ] + c
        dwz = dt * (f_net - dt * k_tot * wz) / (mu_ + dt * c_tot + dt * dt * k_tot)
        state[S.WZ + i] = wz + dwz
        state[S.ZW + i] = zw + dt * state[S.WZ + i]
    state[S.W] = w + dt * f_heave / ms
    state[S.P] = pr + dt * m_roll / p[P.IXX]
    state[S.Q] = qr + dt * m_pitch / p[P.IYY]
    state[S.Z] = zs + dt * state[S.W]
    state[S.ROLL] = roll + dt * state[S.P]
    state[S.PITCH] = pitch + dt * state[S.Q]


@inline_kernel
def _pose_steering_time(state, p, dt, t, yaw, cy, sy, u_new, v_new, r_new, steer_rate):
    """Planar pose, the rate-limited steering, time. Returns whether the state is finite."""
    delta = state[S.STEER]
    # --- planar pose, steering, time -----------------------------------------------------
    state[S.U] = u_new
    state[S.V] = v_new
    state[S.R] = r_new
    state[S.X] += dt * (u_new * cy - v_new * sy)
    state[S.Y] += dt * (u_new * sy + v_new * cy)
    state[S.YAW] = yaw + dt * r_new
    rate = steer_rate
    if rate > p[P.SRATE]:
        rate = p[P.SRATE]
    elif rate < -p[P.SRATE]:
        rate = -p[P.SRATE]
    ds = delta + dt * rate
    if ds > p[P.SMAX]:
        ds = p[P.SMAX]
    elif ds < -p[P.SMAX]:
        ds = -p[P.SMAX]
    state[S.STEER] = ds
    state[S.TIME] = t + dt
    return (math.isfinite(u_new) and math.isfinite(state[S.Z])
            and math.isfinite(state[S.ENGINE]) and math.isfinite(state[S.OMEGA])
            and math.isfinite(state[S.OMEGA + 2]) and math.isfinite(state[S.ZW])
            and math.isfinite(state[S.ZW + 3]) and math.isfinite(r_new))


@kernel
def advance(state, p, emap, lmap, tc_cap, tc_tr,
            keys, slots, data, meta, course, soils, rows, work,
            contact, mat, rhs, wdiag, ddiag,
            n_steps, dt, throttle, brake, steer_rate):
    """Integrate ``n_steps`` plant steps of ``dt`` with the pedals and steering rate held,
    on the course ``course`` (rows of the layout ``CS``) with the packed soils ``soils``
    (one row each).

    The ground frame: x (S.X) is the distance along the course's surface, which unrolls
    flat (its height depends on the ground's x only); gravity has the component
    ``-g sin(theta)`` along it and ``g cos(theta)`` into the ground, theta the inclination of
    the segment under the sprung centre of mass. Heights (S.Z, S.ZW) are above that surface.

    Returns (status, steps done): status 0 when all steps were done, STATUS_GRID_FULL when
    the soil storage must grow before the remaining steps, STATUS_DIVERGED when the state
    became non-finite. Forces come from the state at each step's start (as in Chrono).
    """
    rigid = p[P.RIGID] > 0.5
    for step in range(n_steps):
        if not rigid:
            # Each wheel may allocate the tiles of its bounding box in a step (3 x 3 at the
            # default spacing); never start a step that could run out half-way (its nodes
            # would be updated twice on the retry).
            free = min(data.shape[0] - meta[META.TILES],
                       keys.shape[0] // 2 - meta[META.HASH_USED])
            if free < p[P.STEP_TILES]:
                return STATUS_GRID_FULL, step
        t = state[S.TIME]
        yaw = state[S.YAW]
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        u = state[S.U]
        v = state[S.V]
        r = state[S.R]
        if _wheel_forces(state, p, keys, slots, data, meta, course, soils, rows, work, contact,
                         wdiag, dt, cy, sy, u, v, r) == STATUS_GRID_FULL:
            return STATUS_GRID_FULL, step
        kg = segment_at(course, state[S.X])
        g_along = G * course[kg, CS.SIN]
        gz = G * course[kg, CS.COS]
        gx = -g_along * cy
        gy = g_along * sy
        ratio, we, t_engine, t_pump, drive = _powertrain(state, p, emap, lmap, tc_cap, tc_tr,
                                                         ddiag, throttle, t)
        ok, u_new, v_new, r_new, ax, ay = _planar_solve(
            state, p, contact, wdiag, ddiag, mat, rhs, dt, brake, u, v, r, ratio, drive, we,
            t_engine, t_pump, gx, gy)
        if not ok:
            return STATUS_DIVERGED, step + 1
        _vertical(state, p, contact, wdiag, dt, t, ax, ay, gx, gy, gz)
        if not _pose_steering_time(state, p, dt, t, yaw, cy, sy, u_new, v_new, r_new,
                                   steer_rate):
            return STATUS_DIVERGED, step + 1
    return 0, n_steps
