"""The vehicle's equations of motion and their integration (a numba kernel).

State layout (``S_*``), all SI, world frame x forward at start, y left, z up:

==========  =====================================================================
S_X, S_Y    position of the sprung centre of mass [m]
S_Z         its height [m]
S_YAW       heading psi [rad]
S_PITCH     pitch theta, nose *down* positive (right-handed about body y) [rad]
S_ROLL      roll phi, left side up positive [rad]
S_U, S_V    forward and leftward velocity in the heading frame [m/s]
S_W         vertical velocity of the sprung mass [m/s]
S_P, S_Q    roll and pitch rates [rad/s]
S_R         yaw rate [rad/s]
S_ZW+i      height of wheel centre i (FL, FR, RL, RR) [m]
S_WZ+i      its vertical velocity [m/s]
S_OMEGA+i   wheel spin, positive rolling forward [rad/s]
S_STEER     steering angle of the equivalent bicycle [rad]
S_ENGINE    crank speed [rad/s]
S_GEAR      gear index 1..3
S_SHIFT_T   time of the last gear shift [s]
S_TIME      simulated time [s]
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

from ac2mpc.jit import inline_kernel, kernel
from ac2mpc.soil.contact import (
    C_CZ,
    C_FA,
    C_FL,
    C_FZ,
    C_HITS,
    C_INV_B,
    C_KZ,
    C_LOADED,
    C_MA,
    C_ML,
    C_MZ,
    C_S0,
    C_S1,
    C_S2,
    C_SINK_CENTRE,
    C_SPIN_DAMP,
    C_WORK,
    CONTACT_SIZE,
    scm_wheel_contact,
)
from ac2mpc.soil.grid import META_HASH_USED, META_TILES, STATUS_GRID_FULL
from ac2mpc.vehicle.params import RPM, VehicleParams

G = 9.81

# --- state -------------------------------------------------------------------------------
S_X, S_Y, S_Z, S_YAW, S_PITCH, S_ROLL = 0, 1, 2, 3, 4, 5
S_U, S_V, S_W, S_P, S_Q, S_R = 6, 7, 8, 9, 10, 11
S_ZW = 12
S_WZ = 16
S_OMEGA = 20
S_STEER = 24
S_ENGINE = 25
S_GEAR = 26
S_SHIFT_T = 27
S_TIME = 28
STATE_SIZE = 29

# --- packed parameters -------------------------------------------------------------------
(P_MS, P_IXX, P_IYY, P_IZZ, P_MTOT, P_MU, P_JW, P_RW, P_WIDTH, P_H0,
 P_TRAVEL, P_KSTOP, P_WHEELBASE, P_TRACK,
 P_JE, P_NGEARS, P_UP, P_DOWN, P_LATENCY, P_KF, P_JT, P_JDS, P_JCB, P_JAS, P_JAB,
 P_TBRAKE, P_BRAKE_EPS,
 P_TR, P_TKZ, P_TCZ, P_TRR, P_TDFX, P_TSXM, P_TSXS, P_TFXS, P_TDFY, P_TFYM, P_TSYM,
 P_TSYS, P_TFYS, P_MU_GROUND,
 P_SMAX, P_SRATE, P_RIGID, P_SPACING, P_LOWER_T) = range(46)
P_CX = 46  # corner x, 4 values
P_CY = 50  # corner y
P_KS = 54  # wheel rate
P_CB = 58  # bump damping
P_CR = 62  # rebound damping
P_F0 = 66  # spring preload at static equilibrium
P_GEAR = 70  # gear ratios (up to 6)
P_SIZE = 76

# --- per-wheel and scalar diagnostics (values at the end of the last step) ---------------
W_SINK, W_SINK_SCM, W_SLIP, W_FZ, W_FL, W_FA, W_TORQUE, W_HITS, W_LOADED, W_INV_B, \
    W_WORK, W_COS, W_SIN = range(13)
WDIAG_SIZE = 13
D_ENGINE_TORQUE, D_TC_OUT, D_TURBINE_TORQUE, D_PUMP_TORQUE, D_AX, D_AY = range(6)
DDIAG_SIZE = 6

STATUS_DIVERGED = 2


def pack_vehicle(v: VehicleParams, rigid: bool, ground_friction: float, spacing: float,
                 lowering_time: float = 0.0):
    """Flat arrays for the kernel: parameters and the four powertrain maps.

    ``lowering_time`` > 0 lowers the vehicle onto the ground by a support force on each wheel
    that falls linearly from the corner's full weight to zero over that time (quasi-static
    loading); 0 lets it drop.
    """
    p = np.zeros(P_SIZE)
    c, w, s, pt, t, st = v.chassis, v.wheel, v.suspension, v.powertrain, v.tyre, v.steering
    corners = v.corner_positions()
    p[P_MS] = c.mass
    p[P_IXX] = c.roll_inertia
    p[P_IYY] = c.pitch_inertia
    p[P_MU] = w.unsprung_mass
    p[P_IZZ] = c.yaw_inertia + w.unsprung_mass * float(np.sum(corners**2))
    p[P_MTOT] = v.total_mass
    p[P_JW] = w.spin_inertia
    p[P_RW] = w.radius
    p[P_WIDTH] = w.width
    p[P_H0] = c.cg_above_axles
    p[P_TRAVEL] = s.travel
    p[P_KSTOP] = s.stop_stiffness
    p[P_WHEELBASE] = c.wheelbase
    p[P_TRACK] = c.track
    p[P_JE] = pt.crank_inertia
    p[P_NGEARS] = len(pt.gear_ratios)
    p[P_UP] = pt.upshift_rpm * RPM
    p[P_DOWN] = pt.downshift_rpm * RPM
    p[P_LATENCY] = pt.shift_latency
    p[P_KF] = pt.final_ratio
    p[P_JT] = pt.turbine_inertia
    p[P_JDS] = pt.driveshaft_inertia
    p[P_JCB] = pt.central_box_inertia
    p[P_JAS] = pt.axle_shaft_inertia
    p[P_JAB] = pt.axle_box_inertia
    p[P_TBRAKE] = pt.brake_torque
    p[P_BRAKE_EPS] = pt.brake_speed_eps
    p[P_TR] = t.radius
    p[P_TKZ] = t.vertical_stiffness
    p[P_TCZ] = t.vertical_damping
    p[P_TRR] = t.rolling_resistance
    p[P_TDFX] = t.slip_stiffness_x
    p[P_TSXM] = t.slip_peak_x
    p[P_TSXS] = t.slip_slide_x
    p[P_TFXS] = t.slide_ratio_x
    p[P_TDFY] = t.slip_stiffness_y
    p[P_TFYM] = t.peak_ratio_y
    p[P_TSYM] = t.slip_peak_y
    p[P_TSYS] = t.slip_slide_y
    p[P_TFYS] = t.slide_ratio_y
    p[P_MU_GROUND] = ground_friction
    p[P_SMAX] = st.max_angle
    p[P_SRATE] = st.max_rate
    p[P_RIGID] = 1.0 if rigid else 0.0
    p[P_SPACING] = spacing
    p[P_LOWER_T] = lowering_time
    p[P_CX:P_CX + 4] = corners[:, 0]
    p[P_CY:P_CY + 4] = corners[:, 1]
    p[P_KS:P_KS + 4] = [s.front_stiffness] * 2 + [s.rear_stiffness] * 2
    p[P_CB:P_CB + 4] = [s.front_damping_bump] * 2 + [s.rear_damping_bump] * 2
    p[P_CR:P_CR + 4] = [s.front_damping_rebound] * 2 + [s.rear_damping_rebound] * 2
    p[P_F0:P_F0 + 4] = v.static_corner_loads()
    p[P_GEAR:P_GEAR + len(pt.gear_ratios)] = pt.gear_ratios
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
    """Slip-based tyre on rigid flat ground; results in the ``C_*`` layout of the SCM kernel."""
    for c in range(CONTACT_SIZE):
        out[wi, c] = 0.0
    r0 = p[P_TR]
    defl = r0 - zc
    if defl <= 0.0:
        return
    fz = p[P_TKZ] * defl - p[P_TCZ] * v_z
    if fz <= 0.0:
        return
    mu = p[P_MU_GROUND]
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
        df0 = math.hypot(p[P_TDFX] * ca, p[P_TDFY] * sa) * fz
        fm = math.hypot(mu * ca, mu * p[P_TFYM] * sa) * fz
        sm = math.hypot(p[P_TSXM] * ca, p[P_TSYM] * sa)
        fs = math.hypot(mu * p[P_TFXS] * ca, mu * p[P_TFYM] * p[P_TFYS] * sa) * fz
        ss = math.hypot(p[P_TSXS] * ca, p[P_TSYS] * sa)
        f = _tmeasy_curve(s, df0, fm, sm, fs, ss)
        c = f / (s * vref)  # force per unit slip velocity (secant)
    else:
        c = p[P_TDFX] * fz / vref
    f_l = c * (v_wheel - v_l)
    f_a = -c * v_a
    m_rr = -p[P_TRR] * fz * r0 * math.tanh(omega)
    out[wi, C_FL] = f_l
    out[wi, C_FA] = f_a
    out[wi, C_FZ] = fz
    out[wi, C_ML] = zc * f_a
    out[wi, C_MA] = -zc * f_l + m_rr
    out[wi, C_S0] = c
    out[wi, C_S1] = c * r_eff
    out[wi, C_S2] = c * r_eff * r_eff
    out[wi, C_KZ] = p[P_TKZ]
    out[wi, C_CZ] = p[P_TCZ]
    out[wi, C_LOADED] = 1.0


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


@kernel
def advance(state, p, emap, lmap, tc_cap, tc_tr,
            keys, slots, data, meta, soil, rows, work,
            contact, mat, rhs, wdiag, ddiag,
            n_steps, dt, throttle, brake, steer_rate):
    """Integrate ``n_steps`` plant steps of ``dt`` with the pedals and steering rate held.

    Returns (status, steps done): status 0 when all steps were done, STATUS_GRID_FULL when
    the soil storage must grow before the remaining steps, STATUS_DIVERGED when the state
    became non-finite.
    """
    rigid = p[P_RIGID] > 0.5
    ms = p[P_MS]
    mu_ = p[P_MU]
    mtot = p[P_MTOT]
    jw = p[P_JW]
    rw = p[P_RW]
    kf = p[P_KF]
    h0 = p[P_H0]
    spacing = p[P_SPACING]
    for step in range(n_steps):
        if not rigid:
            # Each wheel may allocate up to 3 x 3 tiles in a step; never start a step that
            # could run out half-way (its nodes would be updated twice on the retry).
            free = min(data.shape[0] - meta[META_TILES], keys.shape[0] // 2 - meta[META_HASH_USED])
            if free < 36:
                return STATUS_GRID_FULL, step
        t = state[S_TIME]
        yaw = state[S_YAW]
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        u = state[S_U]
        v = state[S_V]
        r = state[S_R]
        # Ackermann steering of the front wheels from the bicycle angle.
        delta = state[S_STEER]
        tan_d = math.tan(delta)
        wb = p[P_WHEELBASE]
        half_t = 0.5 * p[P_TRACK]
        # each front wheel's angle is atan2(wb tan_d, wb -/+ half_t tan_d): its cosine and sine
        # follow without trigonometry
        ay = wb * tan_d
        ax_left = wb - half_t * tan_d
        ax_right = wb + half_t * tan_d
        h_left = 1.0 / math.sqrt(ax_left * ax_left + ay * ay)
        h_right = 1.0 / math.sqrt(ax_right * ax_right + ay * ay)

        # --- contact forces at every wheel -----------------------------------------------
        for i in range(4):
            xi = p[P_CX + i]
            yi = p[P_CY + i]
            cd = 1.0
            sd = 0.0
            if i == 0:
                cd = ax_left * h_left
                sd = ay * h_left
            elif i == 1:
                cd = ax_right * h_right
                sd = ay * h_right
            wdiag[i, W_COS] = cd
            wdiag[i, W_SIN] = sd
            vbx = u - r * yi
            vby = v + r * xi
            vl = vbx * cd + vby * sd
            va = -vbx * sd + vby * cd
            vz = state[S_WZ + i]
            zc = state[S_ZW + i]
            om = state[S_OMEGA + i]
            if rigid:
                tyre_contact(p, zc, vl, va, vz, om, contact, i)
                wdiag[i, W_SINK] = p[P_TR] - zc
                r_roll = p[P_TR]
            else:
                xw = state[S_X] + xi * cy - yi * sy
                yw = state[S_Y] + xi * sy + yi * cy
                status = scm_wheel_contact(
                    keys, slots, data, meta, soil, spacing,
                    xw, yw, zc, cy * cd - sy * sd, sy * cd + cy * sd, rw, p[P_WIDTH],
                    vl, va, vz, om, r, dt, wdiag[i, W_INV_B], rows, work, contact, i)
                if status == STATUS_GRID_FULL:
                    return STATUS_GRID_FULL, step
                wdiag[i, W_SINK] = rw - zc
                wdiag[i, W_SINK_SCM] = contact[i, C_SINK_CENTRE]
                wdiag[i, W_HITS] = contact[i, C_HITS]
                wdiag[i, W_INV_B] = contact[i, C_INV_B]
                wdiag[i, W_WORK] += contact[i, C_WORK]
                r_roll = rw
            wdiag[i, W_LOADED] = contact[i, C_LOADED]
            wdiag[i, W_FZ] = contact[i, C_FZ]
            wdiag[i, W_FL] = contact[i, C_FL]
            wdiag[i, W_FA] = contact[i, C_FA]
            vw = om * r_roll
            den = max(abs(vw), abs(vl), 1e-3)
            wdiag[i, W_SLIP] = (vw - vl) / den

        # --- powertrain --------------------------------------------------------------------
        gear = int(state[S_GEAR])
        ratio = p[P_GEAR + gear - 1]
        w_mean = 0.25 * (state[S_OMEGA] + state[S_OMEGA + 1] + state[S_OMEGA + 2]
                         + state[S_OMEGA + 3])
        w_turb = w_mean / (kf * ratio)
        if t - state[S_SHIFT_T] >= p[P_LATENCY]:
            if w_turb > p[P_UP] and gear < int(p[P_NGEARS]):
                gear += 1
                state[S_SHIFT_T] = t
            elif w_turb < p[P_DOWN] and gear > 1:
                gear -= 1
                state[S_SHIFT_T] = t
            if gear != int(state[S_GEAR]):
                state[S_GEAR] = gear
                ratio = p[P_GEAR + gear - 1]
                w_turb = w_mean / (kf * ratio)
        we = state[S_ENGINE]
        t_engine = throttle * interp(emap, we) + interp(lmap, we)
        t_pump, t_turb = torque_converter(tc_cap, tc_tr, we, w_turb)
        ddiag[D_ENGINE_TORQUE] = t_engine
        ddiag[D_TC_OUT] = w_turb
        ddiag[D_TURBINE_TORQUE] = t_turb
        ddiag[D_PUMP_TORQUE] = t_pump
        drive = t_turb / (4.0 * kf * ratio)  # open differentials: equal torque at each wheel

        # --- implicit solve for planar velocities and wheel spins ----------------------------
        # Unknowns: du, dv, dr, domega_0..3.
        for a in range(7):  # fixed counts: stores, not a call to memset
            for b in range(7):
                mat[a, b] = 0.0
        mat[0, 0] = mtot
        mat[1, 1] = mtot
        mat[2, 2] = p[P_IZZ]
        # Driveline mass matrix: each shaft adds J c c^T, c mapping wheel spins to its speed.
        ct = 1.0 / (4.0 * kf * ratio)
        cds = 1.0 / (4.0 * kf)
        cax = 1.0 / (2.0 * kf)
        jt = p[P_JT] * ct * ct + (p[P_JDS] + p[P_JCB]) * cds * cds
        jax = p[P_JAS] * cax * cax + p[P_JAB] * 0.25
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
            cd = wdiag[i, W_COS]
            sd = wdiag[i, W_SIN]
            xi = p[P_CX + i]
            yi = p[P_CY + i]
            fbx = contact[i, C_FL] * cd - contact[i, C_FA] * sd
            fby = contact[i, C_FL] * sd + contact[i, C_FA] * cd
            fx_sum += fbx
            fy_sum += fby
            mz_sum += xi * fby - yi * fbx + contact[i, C_MZ]
            # Jacobian rows of (v_l, v_a) with respect to (u, v, r).
            g_l0 = cd
            g_l1 = sd
            g_l2 = -yi * cd + xi * sd
            g_a0 = -sd
            g_a1 = cd
            g_a2 = yi * sd + xi * cd
            s0 = contact[i, C_S0] * dt
            s1 = contact[i, C_S1] * dt
            gl = (g_l0, g_l1, g_l2)
            ga = (g_a0, g_a1, g_a2)
            for a in range(3):
                for b in range(3):
                    mat[a, b] += s0 * (gl[a] * gl[b] + ga[a] * ga[b])
                mat[a, 3 + i] -= s1 * gl[a]
                mat[3 + i, a] -= s1 * gl[a]
            brake_c = brake * p[P_TBRAKE] / math.sqrt(
                state[S_OMEGA + i] ** 2 + p[P_BRAKE_EPS] ** 2)
            mat[3 + i, 3 + i] += (contact[i, C_S2] + contact[i, C_SPIN_DAMP] + brake_c) * dt
            rhs[3 + i] = dt * (contact[i, C_MA] + drive - brake_c * state[S_OMEGA + i])
            wdiag[i, W_TORQUE] = drive - brake_c * state[S_OMEGA + i]
        rhs[0] = dt * (fx_sum + mtot * v * r)
        rhs[1] = dt * (fy_sum - mtot * u * r)
        rhs[2] = dt * mz_sum
        if not _solve_spd(mat, rhs, 7):
            return STATUS_DIVERGED, step + 1
        u_new = u + rhs[0]
        v_new = v + rhs[1]
        r_new = r + rhs[2]
        ax = rhs[0] / dt - v * r
        ay = rhs[1] / dt + u * r
        ddiag[D_AX] = ax
        ddiag[D_AY] = ay
        for i in range(4):
            state[S_OMEGA + i] += rhs[3 + i]
        state[S_ENGINE] = we + dt * (t_engine - t_pump) / p[P_JE]

        # --- suspension, sprung body and unsprung masses -------------------------------------
        zs = state[S_Z]
        pitch = state[S_PITCH]
        roll = state[S_ROLL]
        w = state[S_W]
        pr = state[S_P]
        qr = state[S_Q]
        f_heave = -ms * G
        support = 0.0
        if t < p[P_LOWER_T]:
            support = 1.0 - t / p[P_LOWER_T]
        m_roll = 0.0
        m_pitch = 0.0
        for i in range(4):
            xi = p[P_CX + i]
            yi = p[P_CY + i]
            z_att = zs - xi * pitch + yi * roll
            w_att = w - xi * qr + yi * pr
            zw = state[S_ZW + i]
            wz = state[S_WZ + i]
            comp = h0 - (z_att - zw)
            comp_rate = wz - w_att
            k = p[P_KS + i]
            c = p[P_CB + i] if comp_rate > 0.0 else p[P_CR + i]
            fs = p[P_F0 + i] + k * comp + c * comp_rate
            k_eff = k
            over = abs(comp) - p[P_TRAVEL]
            if over > 0.0:
                fs += p[P_KSTOP] * over * (1.0 if comp > 0.0 else -1.0)
                k_eff += p[P_KSTOP]
            f_heave += fs
            # Horizontal forces reach the body at the wheel centre, less what accelerates the
            # unsprung mass; drive/brake torques and overturning moments react on the body.
            cd = wdiag[i, W_COS]
            sd = wdiag[i, W_SIN]
            ftx = contact[i, C_FL] * cd - contact[i, C_FA] * sd - mu_ * ax
            fty = contact[i, C_FL] * sd + contact[i, C_FA] * cd - mu_ * ay
            rz = zw - zs
            torque = wdiag[i, W_TORQUE]
            m_roll += yi * fs - rz * fty + contact[i, C_ML] * cd + torque * sd
            m_pitch += rz * ftx - xi * fs + contact[i, C_ML] * sd - torque * cd
            # Unsprung vertical motion, linearly implicit in contact + suspension.
            f_net = contact[i, C_FZ] - fs - mu_ * G + support * (p[P_F0 + i] + mu_ * G)
            k_tot = contact[i, C_KZ] + k_eff
            c_tot = contact[i, C_CZ] + c
            dwz = dt * (f_net - dt * k_tot * wz) / (mu_ + dt * c_tot + dt * dt * k_tot)
            state[S_WZ + i] = wz + dwz
            state[S_ZW + i] = zw + dt * state[S_WZ + i]
        state[S_W] = w + dt * f_heave / ms
        state[S_P] = pr + dt * m_roll / p[P_IXX]
        state[S_Q] = qr + dt * m_pitch / p[P_IYY]
        state[S_Z] = zs + dt * state[S_W]
        state[S_ROLL] = roll + dt * state[S_P]
        state[S_PITCH] = pitch + dt * state[S_Q]

        # --- planar pose, steering, time -----------------------------------------------------
        state[S_U] = u_new
        state[S_V] = v_new
        state[S_R] = r_new
        state[S_X] += dt * (u_new * cy - v_new * sy)
        state[S_Y] += dt * (u_new * sy + v_new * cy)
        state[S_YAW] = yaw + dt * r_new
        rate = steer_rate
        if rate > p[P_SRATE]:
            rate = p[P_SRATE]
        elif rate < -p[P_SRATE]:
            rate = -p[P_SRATE]
        ds = delta + dt * rate
        if ds > p[P_SMAX]:
            ds = p[P_SMAX]
        elif ds < -p[P_SMAX]:
            ds = -p[P_SMAX]
        state[S_STEER] = ds
        state[S_TIME] = t + dt
        if not (math.isfinite(u_new) and math.isfinite(state[S_Z])
                and math.isfinite(state[S_ENGINE]) and math.isfinite(state[S_OMEGA])
                and math.isfinite(state[S_OMEGA + 2]) and math.isfinite(state[S_ZW])
                and math.isfinite(state[S_ZW + 3]) and math.isfinite(r_new)):
            return STATUS_DIVERGED, step + 1
    return 0, n_steps
