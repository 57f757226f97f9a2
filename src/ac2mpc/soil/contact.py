"""SCM contact of a rigid cylindrical wheel with the node grid (a numba kernel).

This follows Chrono's SCM (``SCMTerrain::ComputeInternalForces``) node by node:

* a node is *hit* when the wheel's lower surface lies within [level - 0.4, level + 0.1] m of
  the node's current level (Chrono's vertical ray, test offsets 0.4 m down, 0.1 m up);
* hit nodes form the contact patch, whose convex hull gives the Bekker size
  ``1/b = perimeter / (2 area)``;
* for each hit node: sinkage s = initial level - wheel surface level; elastic trial
  ``sigma = K_e (s - s_plastic)``; ``sigma < 0``: no contact (the wheel is above the plastic
  surface); ``sigma`` above the yield pressure: plastic loading on the Bekker curve
  ``(K_c/b + K_phi) s^n``, which becomes the yield pressure, and ``s_plastic = s - sigma/K_e``;
  otherwise the node is on its elastic unload/reload line;
* damping ``sigma -= R v_n``; Janosi shear with the node's accumulated slip distance j:
  ``tau = (c + sigma tan phi)(1 - exp(-j/K))``;
* node force ``A sigma`` along the terrain normal (vertical) and ``A tau`` against the slip
  velocity of the wheel surface at the node, applied at the node at its old level;
  the node's level follows the wheel (ruts persist).

Two deliberate departures from Chrono, both numerical rather than physical:

* the shear direction is the slip direction regularised over ``SLIP_SPEED_EPS`` (Chrono divides
  by |v_t| exactly, which makes the force jump at zero slip); and a node in tension (possible
  through the undamped-and-unclamped damping term, as in Chrono) carries no shear;
* besides the forces the kernel returns their secant sensitivities (the shear force is
  ``-c_k v_k`` with ``c_k = A tau / |v_k|``), so that the vehicle can integrate wheel spin and
  chassis velocities linearly implicitly at the 3 ms step instead of chattering.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ac2mpc.soil.grid import (
    META_TOUCHED,
    N_KSHEAR,
    N_LEVEL,
    N_SPLASTIC,
    N_SYIELD,
    N_TOUCHED,
    STATUS_GRID_FULL,
    STATUS_OK,
    TILE_BITS,
    TILE_MASK,
    find_or_add_tile,
    find_tile,
    tile_key,
)
from ac2mpc.soil.params import SoilParams

RAY_UP = 0.1  # [m] Chrono's test height above the node level
RAY_DOWN = 0.4  # [m] the ray starts this far below the node level
SLIP_SPEED_EPS = 0.01  # [m/s] regularisation of the shear direction

# Packed soil parameters (see pack_soil).
S_KPHI, S_KC, S_N, S_COH, S_TANPHI, S_KJ, S_KE, S_DAMP = range(8)
SOIL_PARAM_SIZE = 8

# Results of one wheel contact, in the wheel frame (l: heading, a: spin axis, z: up).
C_FL, C_FA, C_FZ = 0, 1, 2  # force on the wheel [N]
C_ML, C_MA, C_MZ = 3, 4, 5  # moment about the wheel centre [N m]; C_MA about the spin axis
C_S0, C_S1, C_S2 = 6, 7, 8  # secant shear sums: sum c, sum c h, sum c h^2 (h: depth below centre)
C_SPIN_DAMP = 9  # d(-M_a)/d(omega) of the damping term [N m s]
C_KZ, C_CZ = 10, 11  # vertical stiffness [N/m] and damping [N s/m] of the contact
C_HITS = 12  # hit nodes
C_LOADED = 13  # nodes carrying load
C_INV_B = 14  # 1/b of the patch [1/m]
C_WORK = 15  # work of the normal forces on the soil this step [J]
C_SINK_CENTRE = 16  # node sinkage under the wheel centre [m] (Chrono's sink_scm)
C_AREA = 17  # loaded area [m^2]
CONTACT_SIZE = 18

HIT_FIELDS = 6  # slot, local index, d, l, wheel surface level, old level


def pack_soil(soil: SoilParams) -> np.ndarray:
    p = np.zeros(SOIL_PARAM_SIZE)
    p[S_KPHI] = soil.bekker_kphi
    p[S_KC] = soil.bekker_kc
    p[S_N] = soil.bekker_n
    p[S_COH] = soil.mohr_cohesion
    p[S_TANPHI] = soil.tan_friction
    p[S_KJ] = soil.janosi_shear
    p[S_KE] = soil.effective_elastic_stiffness
    p[S_DAMP] = soil.damping
    return p


def contact_buffers(radius: float, width: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Scratch space for one wheel: hits (the bounding box's node count) and patch rows."""
    side = int(math.ceil((2.0 * radius + width) / spacing)) + 3
    return np.zeros((side * side, HIT_FIELDS)), np.zeros((4 * side, 4))


@njit(cache=True)
def _hull_inv_b(rows_lo, rows_hi, j0, nrows, hull, spacing) -> float:
    """1/b = perimeter / (2 area) of the convex hull of the hit nodes.

    The hit set is given per grid row j (j0 + k) by its lowest and highest i; the hull of
    those extreme points equals the hull of all hits. Points are ordered by (j, i), which is
    the order monotone-chain needs.
    """
    npts = 0
    for k in range(nrows):
        if rows_lo[k] > rows_hi[k]:
            continue
        hull[npts, 0] = j0 + k
        hull[npts, 1] = rows_lo[k]
        npts += 1
        if rows_hi[k] != rows_lo[k]:
            hull[npts, 0] = j0 + k
            hull[npts, 1] = rows_hi[k]
            npts += 1
    if npts < 3:
        return 0.0
    # Andrew's monotone chain; hull points go to the second half of the buffer.
    base = npts
    m = 0
    for p in range(npts):
        while m >= 2:
            ax = hull[base + m - 2, 0]
            ay = hull[base + m - 2, 1]
            bx = hull[base + m - 1, 0]
            by = hull[base + m - 1, 1]
            cross = (bx - ax) * (hull[p, 1] - ay) - (by - ay) * (hull[p, 0] - ax)
            if cross > 0.0:
                break
            m -= 1
        hull[base + m, 0] = hull[p, 0]
        hull[base + m, 1] = hull[p, 1]
        m += 1
    lower = m + 1
    for p in range(npts - 2, -1, -1):
        while m >= lower:
            ax = hull[base + m - 2, 0]
            ay = hull[base + m - 2, 1]
            bx = hull[base + m - 1, 0]
            by = hull[base + m - 1, 1]
            cross = (bx - ax) * (hull[p, 1] - ay) - (by - ay) * (hull[p, 0] - ax)
            if cross > 0.0:
                break
            m -= 1
        hull[base + m, 0] = hull[p, 0]
        hull[base + m, 1] = hull[p, 1]
        m += 1
    m -= 1  # the last point repeats the first
    area2 = 0.0
    perim = 0.0
    for q in range(m):
        x0 = hull[base + q, 0]
        y0 = hull[base + q, 1]
        x1 = hull[base + (q + 1) % m, 0]
        y1 = hull[base + (q + 1) % m, 1]
        area2 += x0 * y1 - x1 * y0
        perim += math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
    area = 0.5 * abs(area2) * spacing * spacing
    if area < 1e-6:
        return 0.0
    return perim * spacing / (2.0 * area)


@njit(cache=True, nogil=True)
def scm_wheel_contact(
    keys, slots, data, meta, soil, spacing,
    xc, yc, zc, cos_h, sin_h, radius, width,
    v_l, v_a, v_z, omega, yaw_rate, dt,
    hits, rows, out,
):
    """Contact of one rigid wheel with the soil over one integration step.

    (xc, yc, zc): wheel centre [m]; (cos_h, sin_h): heading of the wheel plane; (v_l, v_a, v_z):
    centre velocity in the wheel frame [m/s]; omega: spin [rad/s], positive rolling forward;
    yaw_rate [rad/s]. Updates the touched nodes and writes the results into ``out`` (indices
    ``C_*``). Returns STATUS_GRID_FULL, having changed nothing, if a tile could not be allocated.
    """
    out[:] = 0.0
    if zc - radius > RAY_UP:
        return STATUS_OK  # levels never rise above the initial surface z = 0
    top = zc - RAY_UP
    half_len = radius if top <= 0.0 else math.sqrt(max(radius * radius - top * top, 0.0))
    half_w = 0.5 * width
    ext_x = half_len * abs(cos_h) + half_w * abs(sin_h)
    ext_y = half_len * abs(sin_h) + half_w * abs(cos_h)
    inv_d = 1.0 / spacing
    i0 = int(math.ceil((xc - ext_x) * inv_d))
    i1 = int(math.floor((xc + ext_x) * inv_d))
    j0 = int(math.ceil((yc - ext_y) * inv_d))
    j1 = int(math.floor((yc + ext_y) * inv_d))
    nrows = j1 - j0 + 1
    if nrows <= 0 or i1 < i0:
        return STATUS_OK
    if 4 * nrows > rows.shape[0]:
        nrows = rows.shape[0] // 4
    rows_lo = rows[:, 0]
    rows_hi = rows[:, 1]
    for k in range(nrows):
        rows_lo[k] = 1 << 40
        rows_hi[k] = -(1 << 40)
    r2 = radius * radius

    # Pass 1: cast the rays, allocate tiles for hit nodes, collect the patch.
    nhit = 0
    last_key = np.int64(-1) << np.int64(62)
    last_slot = -1
    for i in range(i0, i1 + 1):
        dx = i * spacing - xc
        ti = i >> TILE_BITS
        for j in range(j0, j0 + nrows):
            dy = j * spacing - yc
            d = dx * cos_h + dy * sin_h
            lat = -dx * sin_h + dy * cos_h
            if abs(lat) > half_w or abs(d) >= radius:
                continue
            zs = zc - math.sqrt(r2 - d * d)
            key = tile_key(ti, j >> TILE_BITS)
            if key != last_key:
                last_slot = find_tile(keys, slots, key)
                last_key = key
            local = ((i & TILE_MASK) << TILE_BITS) | (j & TILE_MASK)
            level = data[last_slot, local, N_LEVEL] if last_slot >= 0 else 0.0
            if zs > level + RAY_UP or zs < level - RAY_DOWN:
                continue
            if last_slot < 0:
                last_slot = find_or_add_tile(keys, slots, data, meta, key)
                if last_slot < 0:
                    return STATUS_GRID_FULL
            if nhit >= hits.shape[0]:
                break
            hits[nhit, 0] = last_slot
            hits[nhit, 1] = local
            hits[nhit, 2] = d
            hits[nhit, 3] = lat
            hits[nhit, 4] = zs
            hits[nhit, 5] = level
            nhit += 1
            k = j - j0
            if i < rows_lo[k]:
                rows_lo[k] = i
            if i > rows_hi[k]:
                rows_hi[k] = i
    out[C_HITS] = nhit
    if nhit == 0:
        return STATUS_OK
    inv_b = _hull_inv_b(rows_lo, rows_hi, j0, nrows, rows[:, 2:4], spacing)
    out[C_INV_B] = inv_b

    kphi = soil[S_KPHI]
    kb = soil[S_KC] * inv_b + kphi
    n_exp = soil[S_N]
    coh = soil[S_COH]
    tanphi = soil[S_TANPHI]
    inv_kj = 1.0 / soil[S_KJ]
    ke = soil[S_KE]
    damp = soil[S_DAMP]
    area = spacing * spacing
    eps2 = SLIP_SPEED_EPS * SLIP_SPEED_EPS

    fl = 0.0
    fa = 0.0
    fz = 0.0
    ml = 0.0
    ma = 0.0
    mz = 0.0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    spin_damp = 0.0
    kz = 0.0
    cz = 0.0
    work = 0.0
    loaded = 0
    best_d = 1e30
    sink_centre = 0.0
    new_touched = 0

    # Pass 2: SCM update of each hit node.
    for q in range(nhit):
        slot = int(hits[q, 0])
        local = int(hits[q, 1])
        d = hits[q, 2]
        lat = hits[q, 3]
        zs = hits[q, 4]
        level_old = hits[q, 5]
        node = data[slot, local]
        sinkage = -zs
        sigma = ke * (sinkage - node[N_SPLASTIC])
        if sigma < 0.0:
            continue
        loaded += 1
        if node[N_TOUCHED] == 0.0:
            node[N_TOUCHED] = 1.0
            new_touched += 1
        # The force acts at the node at its old level; its lever arm below the centre:
        h = zc - level_old
        vl = v_l - omega * h - yaw_rate * lat
        va = v_a + yaw_rate * d
        vn = v_z - omega * d
        vt = math.sqrt(vl * vl + va * va)
        node[N_KSHEAR] += vt * dt
        if sigma > node[N_SYIELD]:
            sigma = kb * sinkage**n_exp
            node[N_SYIELD] = sigma
            node[N_SPLASTIC] = sinkage - sigma / ke
            stiff = n_exp * kb * sinkage ** (n_exp - 1.0) if sinkage > 0.0 else kb
            if stiff > ke:
                stiff = ke
        else:
            stiff = ke
        sigma -= damp * vn
        tau_max = coh + sigma * tanphi
        tau = 0.0
        if tau_max > 0.0:
            x = node[N_KSHEAR] * inv_kj
            tau = tau_max if x > 36.0 else tau_max * (1.0 - math.exp(-x))
        c = area * tau / math.sqrt(vt * vt + eps2)
        f_l = -c * vl
        f_a = -c * va
        f_z = area * sigma
        fl += f_l
        fa += f_a
        fz += f_z
        ml += lat * f_z + h * f_a
        ma += -h * f_l - d * f_z
        mz += d * f_a - lat * f_l
        s0 += c
        s1 += c * h
        s2 += c * h * h
        spin_damp += area * damp * d * d
        kz += area * stiff
        cz += area * damp
        work += f_z * (level_old - zs)
        node[N_LEVEL] = zs
        if abs(d) + abs(lat) < best_d:
            best_d = abs(d) + abs(lat)
            sink_centre = sinkage
    meta[META_TOUCHED] += new_touched
    out[C_FL] = fl
    out[C_FA] = fa
    out[C_FZ] = fz
    out[C_ML] = ml
    out[C_MA] = ma
    out[C_MZ] = mz
    out[C_S0] = s0
    out[C_S1] = s1
    out[C_S2] = s2
    out[C_SPIN_DAMP] = spin_damp
    out[C_KZ] = kz
    out[C_CZ] = cz
    out[C_LOADED] = loaded
    out[C_WORK] = work
    out[C_SINK_CENTRE] = sink_centre
    out[C_AREA] = loaded * area
    return STATUS_OK
