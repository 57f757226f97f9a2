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

Departures from Chrono, numerical rather than physical:

* the shear direction is the slip direction regularised over ``SLIP_SPEED_EPS`` (Chrono divides
  by |v_t| exactly, which makes the force jump at zero slip);
* besides the forces the kernel returns their secant sensitivities (the shear force is
  ``-c_k v_k`` with ``c_k = A tau / |v_k|``), so that the vehicle can integrate wheel spin and
  chassis velocities linearly implicitly at the 3 ms step instead of chattering;
* b comes from the patch of the previous step (one 3 ms step late), so that every node is
  visited once; with K_c = 0 (b has no effect) only nodes below the initial surface, the only
  ones that can carry load, are visited, and a node above its plastic surface is rejected
  before its ray is tested (the hit count then covers the loaded nodes only);
* s^n and 1 - exp(-x) come from fine lookup tables (error below 1e-5, see below).

Departures from Chrono, physical:

* soil carries no tension: where the damping term ``-R v_n`` would make a node's pressure
  negative (the rear of the patch of a wheel that spins, whose surface rises out of the
  soil), the node carries nothing, neither pressure nor shear. Chrono does not clamp it and
  still applies its shear ``(c + sigma tan phi)``, negative there; the revision before this
  one kept the negative pressure but gave the node no shear, which let a wheel spinning in
  place pull more than Mohr-Coulomb allows (drawbar pull / load 0.727 against tan phi =
  0.577 on terrain-1 at slip 1 and 8 m/s rim speed, and the vehicle held on a 60% grade
  there); now 0.577 (``tests/soil``).
* where the Bekker curve lies above the elastic trial (wherever its tangent is steeper than
  K_e: near s = 0 when n < 1, whose s^n is steeper there than any K_e; at depth for n > 1
  with a small K_e; everywhere for n = 1 when K_c/b + K_phi exceeds K_e, which Chrono's
  rule raises to K_phi only), Chrono still sets sigma to the curve and so ``s_plastic =
  s - sigma/K_e < 0``: the node then pushes on a wheel above the initial surface, lifts the
  surface above z = 0 and returns more energy on unloading than its loading took (Wong's
  heavy clay, n = 0.13: a wheel riding 0.1-0.9 mm *above* the surface, a negative
  compaction resistance). Here the node stays on its elastic line until that meets the
  curve (the yield pressure is the trial's), so ``s_plastic >= 0`` always. Of the study's
  three terrains only terrain-3 (n = 0.7) has such a range, below 0.1 mm of sinkage.
"""

from __future__ import annotations

import math

import numpy as np

from ac2mpc.jit import inline_kernel, kernel, layout
from ac2mpc.soil.grid import (
    META,
    STATUS_GRID_FULL,
    STATUS_OK,
    TILE,
    TILE_BITS,
    TILE_MASK,
    TILE_NODES,
    N,
    find_or_add_tile,
    find_tile,
    tile_key,
)
from ac2mpc.soil.params import SoilParams

RAY_UP = 0.1  # [m] Chrono's test height above the node level
RAY_DOWN = 0.4  # [m] the ray starts this far below the node level
SLIP_SPEED_EPS = 0.01  # [m/s] regularisation of the shear direction

# Packed soil parameters (see pack_soil), followed by three lookup tables (their steps are the
# module constants below; the pack holds their sizes and offsets).
SOIL = layout("SoilPack", "KPHI", "KC", "N", "COH", "TANPHI", "KJ", "KE", "DAMP",
              "POW_N", "JAN_N", "POW0", "JAN0", "FINE0",  # table sizes and offsets
              "INV_KJ", "INV_KE")  # reciprocals, so that the kernel multiplies
# s^n and 1 - exp(-x) are tabulated and interpolated linearly: a transcendental call per node
# costs more than the rest of the node's update. s^n has a fine table below 1 cm and a coarse
# one up to 1 m; the error is below 1e-5 relative for sinkage above 0.1 mm, that of
# 1 - exp(-x) below 4e-6 absolute (checked in tests/soil/test_contact.py).
FINE_TABLE_STEP = 1e-6  # [m]
FINE_TABLE_MAX = 0.01  # [m]
POW_TABLE_STEP = 1e-4  # [m]
POW_TABLE_MAX = 1.0  # [m]; the kernel holds s^n constant beyond (deeper than any wheel)
JANOSI_TABLE_STEP = 0.005
JANOSI_TABLE_MAX = 36.0  # beyond, 1 - exp(-x) = 1 to double precision

# Results of one wheel contact, in the wheel frame (l: heading, a: spin axis, z: up).
C = layout("ContactResult",
           "FL", "FA", "FZ",  # force on the wheel [N]
           "ML", "MA", "MZ",  # moment about the wheel centre [N m]; MA about the spin axis
           "S0", "S1", "S2",  # secant shear sums: sum c, sum c h, sum c h^2 (h: depth below centre)
           "SPIN_DAMP",  # d(-M_a)/d(omega) of the damping term [N m s]
           "KZ", "CZ",  # vertical stiffness [N/m] and damping [N s/m] of the contact
           "HITS",  # hit nodes (with K_c = 0, where the patch does not matter: the loaded ones)
           "LOADED",  # nodes carrying load
           "INV_B",  # 1/b of the patch [1/m]
           "WORK",  # work of the normal forces on the soil this step [J]
           "SINK_CENTRE",  # node sinkage under the wheel centre [m] (Chrono's sink_scm)
           "AREA")  # loaded area [m^2]



def pack_soil(soil: SoilParams) -> np.ndarray:
    """Soil parameters and the kernel's lookup tables in one flat array."""
    n_pow = int(round(POW_TABLE_MAX / POW_TABLE_STEP)) + 1
    n_jan = int(round(JANOSI_TABLE_MAX / JANOSI_TABLE_STEP)) + 1
    n_fine = int(round(FINE_TABLE_MAX / FINE_TABLE_STEP)) + 1
    p = np.zeros(SOIL.SIZE + n_pow + n_jan + n_fine)
    p[SOIL.POW_N] = n_pow
    p[SOIL.JAN_N] = n_jan
    p[SOIL.POW0] = SOIL.SIZE
    p[SOIL.JAN0] = SOIL.SIZE + n_pow
    p[SOIL.SIZE:SOIL.SIZE + n_pow] = (
        np.arange(n_pow) * POW_TABLE_STEP) ** soil.bekker_n
    p[SOIL.SIZE + n_pow:SOIL.SIZE + n_pow + n_jan] = -np.expm1(
        -np.arange(n_jan) * JANOSI_TABLE_STEP)
    p[SOIL.FINE0] = SOIL.SIZE + n_pow + n_jan
    p[SOIL.SIZE + n_pow + n_jan:] = (np.arange(n_fine) * FINE_TABLE_STEP) ** soil.bekker_n
    p[SOIL.KPHI] = soil.bekker_kphi
    p[SOIL.KC] = soil.bekker_kc
    p[SOIL.N] = soil.bekker_n
    p[SOIL.COH] = soil.mohr_cohesion
    p[SOIL.TANPHI] = soil.tan_friction
    p[SOIL.KJ] = soil.janosi_shear
    p[SOIL.KE] = soil.effective_elastic_stiffness
    p[SOIL.DAMP] = soil.damping
    p[SOIL.INV_KJ] = 1.0 / soil.janosi_shear
    p[SOIL.INV_KE] = 1.0 / soil.effective_elastic_stiffness
    return p


# Rows of the per-wheel scratch array holding the loaded nodes (structure of arrays).
# WK.SLOT: slot * TILE_NODES + local; WK.TILES: the pool slots of the tiles of the wheel's
# bounding box (tile (ti0 + a, tj0 + b) at column a * ntj + b; fewer tiles than nodes).
# WK.INV_VT, WK.BEKKER, WK.JAN: intermediate results of the node update (phase B).
WK = layout("ContactScratch", "SLOT", "D", "LAT", "H", "S", "SY", "SP", "KSH", "INV_VT",
            "BEKKER", "JAN", "TILES")


def tiles_per_wheel(radius: float, width: float, spacing: float) -> int:
    """The most grid tiles one wheel's bounding box can span (whatever its heading): the
    tiles :func:`scm_wheel_contact` may allocate in one call. The box's side is at most
    2 radius + width; a length L spans at most ceil(L / tile) + 1 tiles. 9 at the default
    0.05 m spacing; 256 at 0.005 m."""
    side = int(math.ceil((2.0 * radius + width) / (TILE * spacing))) + 1
    return side * side


def contact_buffers(radius: float, width: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Scratch space for one wheel: patch rows (extreme hits per grid row, then the hull) and
    the loaded nodes (as many as the wheel's bounding box holds)."""
    side = int(math.ceil((2.0 * radius + width) / spacing)) + 3
    return np.zeros((4 * side, 4)), np.zeros((WK.SIZE, side * side))


@inline_kernel
def _extend_row(rows, k, i):
    if i < rows[k, 0]:
        rows[k, 0] = i
    if i > rows[k, 1]:
        rows[k, 1] = i


@inline_kernel
def _table(soil, start, n, step, x):
    """Linear interpolation in the table soil[start:start+n] sampled at k*step (x < (n-1) step)."""
    f = x / step
    k = int(f)
    f -= k
    a = soil[start + k]
    return a + f * (soil[start + k + 1] - a)


@kernel
def sinkage_power(soil, s):
    """s^n for the packed soil (tabulated below POW_TABLE_MAX)."""
    if s <= 0.0:
        return 0.0
    if s < FINE_TABLE_MAX:
        return _table(soil, int(soil[SOIL.FINE0]), 0, FINE_TABLE_STEP, s)
    if s < POW_TABLE_MAX - POW_TABLE_STEP:
        return _table(soil, int(soil[SOIL.POW0]), int(soil[SOIL.POW_N]), POW_TABLE_STEP, s)
    return math.exp(soil[SOIL.N] * math.log(s))


@kernel
def janosi_factor(soil, x):
    """1 - exp(-x) (tabulated; 1 beyond JANOSI_TABLE_MAX)."""
    if x >= JANOSI_TABLE_MAX - JANOSI_TABLE_STEP:
        return 1.0
    return _table(soil, int(soil[SOIL.JAN0]), int(soil[SOIL.JAN_N]), JANOSI_TABLE_STEP, x)


@inline_kernel
def _node(ii, jl, spacing, xc, dy, cos_h, sin_h, r2):
    """Node ii of the grid row with local index jl, relative to the wheel: (dx, d, R^2,
    local index in its tile), d along the heading and R^2 = r^2 - d^2 (the wheel surface
    above the node is at zc - R)."""
    dx = ii * spacing - xc
    d = dx * cos_h + dy * sin_h
    return dx, d, r2 - d * d, ((ii & TILE_MASK) << TILE_BITS) | jl


@inline_kernel
def _below_plastic_surface(zc, s_p, rr):
    """The wheel reaches the node's plastic surface: sinkage = R - zc >= s_p, i.e.
    R >= zc + s_p (R^2 = rr; branch-free)."""
    surface = zc + s_p
    return (surface <= 0.0) | (surface * surface <= rr)


@inline_kernel
def _ray_hit(above, below, rr):
    """Chrono's ray test on squared distances: the wheel surface zs = zc - R (R^2 = rr) lies
    within [level - RAY_DOWN, level + RAY_UP], i.e. R >= above = zc - RAY_UP - level and
    R <= below = zc + RAY_DOWN - level (branch-free)."""
    return ((above <= 0.0) | (above * above <= rr)) & (below >= 0.0) & (rr <= below * below)


@inline_kernel
def _gather(work, n, slot, local, data, dx, d, dy, sin_h, cos_h, zc, level_old, rr, s_p):
    """Column n of `work`: a loaded node's geometry and state."""
    work[WK.SLOT, n] = slot * TILE_NODES + local
    work[WK.D, n] = d
    work[WK.LAT, n] = -dx * sin_h + dy * cos_h
    work[WK.H, n] = zc - level_old  # the force acts at the node at its old level
    work[WK.S, n] = rr  # R^2 for now; phase B takes the root
    work[WK.SY, n] = data[slot, local, N.SYIELD]
    work[WK.SP, n] = s_p
    work[WK.KSH, n] = data[slot, local, N.KSHEAR]


@inline_kernel
def _hull_inv_b(rows, j0, nrows, spacing) -> float:
    """1/b = perimeter / (2 area) of the convex hull of the hit nodes.

    The hit set is given per grid row j (j0 + k) by its lowest and highest i; the hull of
    those extreme points equals the hull of all hits. Points are ordered by (j, i), which is
    the order monotone-chain needs.
    """
    npts = 0
    for k in range(nrows):
        if rows[k, 0] > rows[k, 1]:
            continue
        rows[npts, 2] = j0 + k
        rows[npts, 3] = rows[k, 0]
        npts += 1
        if rows[k, 1] != rows[k, 0]:
            rows[npts, 2] = j0 + k
            rows[npts, 3] = rows[k, 1]
            npts += 1
    if npts < 3:
        return 0.0
    # Andrew's monotone chain; hull points go to the second half of the buffer.
    base = npts
    m = 0
    for p in range(npts):
        while m >= 2:
            ax = rows[base + m - 2, 2]
            ay = rows[base + m - 2, 3]
            bx = rows[base + m - 1, 2]
            by = rows[base + m - 1, 3]
            cross = (bx - ax) * (rows[p, 3] - ay) - (by - ay) * (rows[p, 2] - ax)
            if cross > 0.0:
                break
            m -= 1
        rows[base + m, 2] = rows[p, 2]
        rows[base + m, 3] = rows[p, 3]
        m += 1
    lower = m + 1
    for p in range(npts - 2, -1, -1):
        while m >= lower:
            ax = rows[base + m - 2, 2]
            ay = rows[base + m - 2, 3]
            bx = rows[base + m - 1, 2]
            by = rows[base + m - 1, 3]
            cross = (bx - ax) * (rows[p, 3] - ay) - (by - ay) * (rows[p, 2] - ax)
            if cross > 0.0:
                break
            m -= 1
        rows[base + m, 2] = rows[p, 2]
        rows[base + m, 3] = rows[p, 3]
        m += 1
    m -= 1  # the last point repeats the first
    area2 = 0.0
    perim = 0.0
    for q in range(m):
        x0 = rows[base + q, 2]
        y0 = rows[base + q, 3]
        x1 = rows[base + (q + 1) % m, 2]
        y1 = rows[base + (q + 1) % m, 3]
        area2 += x0 * y1 - x1 * y0
        perim += math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
    area = 0.5 * abs(area2) * spacing * spacing
    if area < 1e-6:
        return 0.0
    return perim * spacing / (2.0 * area)


@inline_kernel
def _scan(data, rows, work, need_patch, i0, i1, j0, nrows, ti0, tj0, ntj, spacing, inv_d, xc,
          yc, zc, cos_h, sin_h, radius, half_len, half_w):
    """Phase A: the nodes under the wheel's footprint whose ray hits it (extending the
    patch rows where the patch matters), and the loaded ones' state gathered into ``work``.
    Returns (loaded nodes, hit nodes)."""
    r2 = radius * radius
    # Phase A (scan): find the loaded nodes and gather their state into `work`.
    cap = work.shape[1]
    n = 0
    nhit = 0
    # Row by row (grid j), over exactly the columns inside the wheel's rotated footprint
    # |lat| <= half_w, |d| <= half_len; within a row, tile by tile so that the tile slot is
    # fixed in the inner loop.
    lim = min(half_len, radius * (1.0 - 1e-12))
    # the row bounds below divide by sin_h and cos_h where they are not ~0
    inv_sin = 1.0 / sin_h if abs(sin_h) > 1e-12 else 0.0
    inv_cos = 1.0 / cos_h if abs(cos_h) > 1e-12 else 0.0
    zc_up = zc - RAY_UP
    zc_down = zc + RAY_DOWN
    for j in range(j0, j0 + nrows):
        dy = j * spacing - yc
        lo = -1e30
        hi = 1e30
        # lat = -dx sin_h + dy cos_h within [-half_w, half_w]
        if abs(sin_h) > 1e-12:
            e0 = (dy * cos_h - half_w) * inv_sin
            e1 = (dy * cos_h + half_w) * inv_sin
            lo = max(lo, min(e0, e1))
            hi = min(hi, max(e0, e1))
        elif abs(dy * cos_h) > half_w:
            continue
        # d = dx cos_h + dy sin_h within [-lim, lim]
        if abs(cos_h) > 1e-12:
            e0 = (-lim - dy * sin_h) * inv_cos
            e1 = (lim - dy * sin_h) * inv_cos
            lo = max(lo, min(e0, e1))
            hi = min(hi, max(e0, e1))
        elif abs(dy * sin_h) > lim:
            continue
        ia = max(i0, int(math.ceil((xc + lo) * inv_d)))
        ib = min(i1, int(math.floor((xc + hi) * inv_d)))
        if ia > ib:
            continue
        tb = (j >> TILE_BITS) - tj0
        jl = j & TILE_MASK
        krow = j - j0
        i = ia
        while i <= ib:
            ta = (i >> TILE_BITS) - ti0
            seg_end = min(ib, (((i >> TILE_BITS) + 1) << TILE_BITS) - 1)
            slot = int(work[WK.TILES, ntj * ta + tb])
            # The wheel surface above node ii is at zs = zc - R, R = sqrt(r^2 - d^2); the tests
            # compare R^2 instead, and only loaded nodes (phase B) take the root.
            if slot < 0:
                # No tile: the wheel is above the initial surface here (a hit only if it is
                # within RAY_UP of it: zs <= RAY_UP), and the node carries nothing.
                for ii in range(i, seg_end + 1):
                    d = (ii * spacing - xc) * cos_h + dy * sin_h
                    if zc_up <= 0.0 or zc_up * zc_up <= r2 - d * d:
                        nhit += 1
                        if need_patch:
                            _extend_row(rows, krow, ii)
                i = seg_end + 1
                continue
            # Only a loaded node is gathered into `work` (a branch that mispredicts about
            # once per row, cheaper than writing every node). The box holds at most `cap`
            # nodes; the bound is a guard.
            seg_end = min(seg_end, i + cap - n - 1)
            if need_patch:
                # Every hit counts for the patch: branch-free ray tests first.
                for ii in range(i, seg_end + 1):
                    dx, d, rr, local = _node(ii, jl, spacing, xc, dy, cos_h, sin_h, r2)
                    level_old = data[slot, local, N.LEVEL]
                    hit = _ray_hit(zc_up - level_old, zc_down - level_old, rr)
                    s_p = data[slot, local, N.SPLASTIC]
                    loaded = hit & _below_plastic_surface(zc, s_p, rr)
                    nhit += hit
                    if hit:
                        _extend_row(rows, krow, ii)
                    if loaded:
                        _gather(work, n, slot, local, data, dx, d, dy, sin_h, cos_h, zc,
                                level_old, rr, s_p)
                        n += 1
            else:
                # Without the patch, a node above its plastic surface (most of the rut
                # behind the wheel) is rejected before its ray is tested; hits are then
                # only counted among the nodes that carry load.
                for ii in range(i, seg_end + 1):
                    dx, d, rr, local = _node(ii, jl, spacing, xc, dy, cos_h, sin_h, r2)
                    s_p = data[slot, local, N.SPLASTIC]
                    if not _below_plastic_surface(zc, s_p, rr):
                        continue
                    level_old = data[slot, local, N.LEVEL]
                    if _ray_hit(zc_up - level_old, zc_down - level_old, rr):
                        nhit += 1
                        _gather(work, n, slot, local, data, dx, d, dy, sin_h, cos_h, zc,
                                level_old, rr, s_p)
                        n += 1
            i = seg_end + 1
    return n, nhit


@inline_kernel
def _update_nodes(work, soil, q0, n, zc, v_l, v_a, v_z, omega, yaw_rate, dt, kb, area, eps2):
    """Phase B: the SCM update of the loaded nodes ``q0 .. n-1`` in ``work`` (sinkage, shear
    displacement, elastic/plastic pressure, damping, Mohr-Coulomb-Janosi shear), all on the
    soil ``soil``, and the sums over them. Returns (f_l, f_a, f_z, m_l, m_a, m_z, s0, s1, s2,
    spin damping sum, stiffness sum, work sum, nodes in compression)."""
    n_exp = soil[SOIL.N]
    coh = soil[SOIL.COH]
    tanphi = soil[SOIL.TANPHI]
    inv_kj = soil[SOIL.INV_KJ]
    ke = soil[SOIL.KE]
    inv_ke = soil[SOIL.INV_KE]
    damp = soil[SOIL.DAMP]
    # Phase B: SCM update and forces of the loaded nodes, in three loops so that the two
    # arithmetic ones vectorise and the table look-ups (gathers) between them stay short.
    # B1: slip velocity of the wheel surface at the node, shear displacement, table positions.
    inv_pow_step = 1.0 / POW_TABLE_STEP
    pow_last = soil[SOIL.POW_N] - 2.0
    inv_fine_step = 1.0 / FINE_TABLE_STEP
    inv_jan_step = 1.0 / JANOSI_TABLE_STEP
    jan_last = soil[SOIL.JAN_N] - 2.0
    for q in range(q0, n):
        d = work[WK.D, q]
        lat = work[WK.LAT, q]
        h = work[WK.H, q]
        sinkage = math.sqrt(work[WK.S, q]) - zc
        work[WK.S, q] = sinkage
        vl = v_l - omega * h - yaw_rate * lat
        va = v_a + yaw_rate * d
        vt2 = vl * vl + va * va
        ksh = work[WK.KSH, q] + math.sqrt(vt2) * dt
        work[WK.KSH, q] = ksh
        work[WK.INV_VT, q] = 1.0 / math.sqrt(vt2 + eps2)
        fine = sinkage < FINE_TABLE_MAX
        work[WK.BEKKER, q] = sinkage * inv_fine_step if fine else min(
            sinkage * inv_pow_step, pow_last)
        work[WK.JAN, q] = min(ksh * inv_kj * inv_jan_step, jan_last)
    # B2: s^n and 1 - exp(-j/K) from their tables.
    pow0 = int(soil[SOIL.POW0])
    fine0 = int(soil[SOIL.FINE0])
    jan0 = int(soil[SOIL.JAN0])
    for q in range(q0, n):
        f = work[WK.BEKKER, q]
        k = int(f)
        f -= k
        k += fine0 if work[WK.S, q] < FINE_TABLE_MAX else pow0
        a = soil[k]
        work[WK.BEKKER, q] = kb * (a + f * (soil[k + 1] - a))
        g = work[WK.JAN, q]
        k = int(g)
        g -= k
        a = soil[jan0 + k]
        work[WK.JAN, q] = a + g * (soil[jan0 + k + 1] - a)
    # B3: elastic/plastic update, pressure, shear, and the sums over the patch.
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
    wk = 0.0
    nc = 0.0
    for q in range(q0, n):
        d = work[WK.D, q]
        lat = work[WK.LAT, q]
        h = work[WK.H, q]
        sinkage = work[WK.S, q]
        bekker = work[WK.BEKKER, q]
        vl = v_l - omega * h - yaw_rate * lat
        va = v_a + yaw_rate * d
        vn = v_z - omega * d
        trial = ke * (sinkage - work[WK.SP, q])  # the elastic trial pressure (>= 0 here)
        plastic = trial > work[WK.SY, q]
        # Beyond the yield pressure the node loads on the Bekker curve, or on its elastic line
        # where that lies below the curve (s^n with n < 1 is steeper than K_e near s = 0):
        # the plastic sinkage never falls below 0 (module docstring).
        on_curve = plastic & (bekker <= trial)
        sigma = bekker if on_curve else trial
        tangent = min(n_exp * bekker / max(sinkage, 1e-9), ke)
        work[WK.SY, q] = sigma if plastic else work[WK.SY, q]
        work[WK.SP, q] = sinkage - bekker * inv_ke if on_curve else work[WK.SP, q]
        sigma -= damp * vn
        # soil carries no tension (module docstring): a node the damping term would pull
        # carries nothing, neither pressure nor shear, and adds no stiffness or damping
        pressed = sigma > 0.0
        sigma = sigma if pressed else 0.0
        kz += (tangent if on_curve else ke) if pressed else 0.0
        nc += 1.0 if pressed else 0.0
        tau_max = coh + sigma * tanphi if pressed else 0.0
        c = area * tau_max * work[WK.JAN, q] * work[WK.INV_VT, q]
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
        spin_damp += d * d if pressed else 0.0
        wk += f_z * (zc - h + sinkage)  # times the node's descent: old level - new level
    return fl, fa, fz, ml, ma, mz, s0, s1, s2, spin_damp, kz, wk, nc


@inline_kernel
def _scatter(data, work, n):
    """Phase C: the loaded nodes' new state back into the grid. Returns the nodes touched
    for the first time."""
    new_touched = 0
    # Phase C: scatter the new node state; the node level follows the wheel.
    for q in range(n):
        flat = int(work[WK.SLOT, q])
        slot = flat >> (2 * TILE_BITS)
        local = flat & (TILE_NODES - 1)
        data[slot, local, N.LEVEL] = -work[WK.S, q]
        data[slot, local, N.SPLASTIC] = work[WK.SP, q]
        data[slot, local, N.SYIELD] = work[WK.SY, q]
        data[slot, local, N.KSHEAR] = work[WK.KSH, q]
        if data[slot, local, N.TOUCHED] == 0.0:
            data[slot, local, N.TOUCHED] = 1.0
            new_touched += 1
    return new_touched


@inline_kernel
def _partition(work, n, xc, cos_h, sin_h, boundary):
    """Reorder the loaded nodes 0..n-1 of ``work`` so that those whose grid x lies below
    ``boundary`` come first; returns their count."""
    lo = 0
    hi = n - 1
    while lo <= hi:
        x_lo = xc + work[WK.D, lo] * cos_h - work[WK.LAT, lo] * sin_h
        if x_lo < boundary:
            lo += 1
            continue
        x_hi = xc + work[WK.D, hi] * cos_h - work[WK.LAT, hi] * sin_h
        if x_hi >= boundary:
            hi -= 1
            continue
        for row in range(work.shape[0]):
            tmp = work[row, lo]
            work[row, lo] = work[row, hi]
            work[row, hi] = tmp
        lo += 1
        hi -= 1
    return lo


@inline_kernel
def scm_wheel_contact(
    keys, slots, data, meta, soil, spacing,
    xc, yc, zc, cos_h, sin_h, radius, width,
    v_l, v_a, v_z, omega, yaw_rate, dt, inv_b,
    rows, work, out, wi,
):
    """:func:`scm_wheel_contact_mixed` on one soil."""
    return scm_wheel_contact_mixed(keys, slots, data, meta, soil, soil, math.inf, spacing,
                                   xc, yc, zc, cos_h, sin_h, radius, width, v_l, v_a, v_z,
                                   omega, yaw_rate, dt, inv_b, rows, work, out, wi)


@inline_kernel
def scm_wheel_contact_mixed(
    keys, slots, data, meta, soil, soil_hi, boundary, spacing,
    xc, yc, zc, cos_h, sin_h, radius, width,
    v_l, v_a, v_z, omega, yaw_rate, dt, inv_b,
    rows, work, out, wi,
):
    """Contact of one rigid wheel with the soil over one integration step.

    (xc, yc, zc): wheel centre [m]; (cos_h, sin_h): heading of the wheel plane; (v_l, v_a, v_z):
    centre velocity in the wheel frame [m/s]; omega: spin [rad/s], positive rolling forward;
    yaw_rate [rad/s]; inv_b: 1/b of this wheel's patch at the previous step [1/m].
    Nodes at grid x below ``boundary`` are on ``soil``, the others on ``soil_hi`` (location-
    dependent soil, node by node as Chrono's; ``boundary`` = inf: one soil; the patch size b
    is the whole patch's). Updates the touched nodes and writes the results into row ``wi`` of
    ``out`` (columns of the layout ``C``; ``C.INV_B`` is this step's patch, for the next
    step). Returns
    STATUS_GRID_FULL, before changing any node, if a tile could not be allocated; the caller
    grows the grid and repeats the call. Phases: :func:`_scan` (which nodes), then
    :func:`_update_nodes` (SCM), then :func:`_scatter` (back into the grid).
    """
    for c in range(C.SIZE):  # a fixed count: stores, not a call to memset
        out[wi, c] = 0.0
    if zc - radius > RAY_UP:
        return STATUS_OK  # levels never rise above the initial surface z = 0
    mixed = boundary < math.inf
    need_patch = soil[SOIL.KC] > 0.0 or (mixed and soil_hi[SOIL.KC] > 0.0)
    # Only nodes whose ray hits the wheel matter: the wheel surface must be within RAY_UP of
    # the node level (<= 0). Without cohesive modulus the patch is irrelevant and only nodes
    # below the initial surface can carry load.
    top = zc - RAY_UP if need_patch else zc
    if top >= radius:
        return STATUS_OK
    half_len = radius if top <= 0.0 else math.sqrt(radius * radius - top * top)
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
    if need_patch:
        for k in range(nrows):
            rows[k, 0] = 1 << 40
            rows[k, 1] = -(1 << 40)
    # The tiles of the bounding box (3 x 3 at most at the default spacing, more on a finer
    # grid): look each up once.
    ti0 = i0 >> TILE_BITS
    tj0 = j0 >> TILE_BITS
    nti = (i1 >> TILE_BITS) - ti0 + 1
    ntj = (j1 >> TILE_BITS) - tj0 + 1
    # A wheel reaching below the initial surface may load nodes anywhere in its box: allocate
    # those tiles first, so that a full pool is reported before any node changes.
    allocate = zc < radius
    for a in range(nti):
        for b in range(ntj):
            key = tile_key(ti0 + a, tj0 + b)
            sl = find_or_add_tile(keys, slots, data, meta, key) if allocate else find_tile(
                keys, slots, key)
            if sl == -2:
                return STATUS_GRID_FULL
            work[WK.TILES, ntj * a + b] = sl  # pool slot of tile (ti0 + a, tj0 + b), -1: none

    kphi = soil[SOIL.KPHI]
    kb = soil[SOIL.KC] * inv_b + kphi
    damp = soil[SOIL.DAMP]
    area = spacing * spacing
    eps2 = SLIP_SPEED_EPS * SLIP_SPEED_EPS

    n, nhit = _scan(data, rows, work, need_patch, i0, i1, j0, nrows, ti0, tj0, ntj, spacing,
                    inv_d, xc, yc, zc, cos_h, sin_h, radius, half_len, half_w)
    n_lo = _partition(work, n, xc, cos_h, sin_h, boundary) if mixed else n
    (fl, fa, fz, ml, ma, mz, s0, s1, s2, spin_damp, kz, wk, nc) = _update_nodes(
        work, soil, 0, n_lo, zc, v_l, v_a, v_z, omega, yaw_rate, dt, kb, area, eps2)
    spin_hi = 0.0
    cz = area * damp * nc
    if n_lo < n:
        kb_hi = soil_hi[SOIL.KC] * inv_b + soil_hi[SOIL.KPHI]
        (fl2, fa2, fz2, ml2, ma2, mz2, s02, s12, s22, spin2, kz2, wk2, nc2) = _update_nodes(
            work, soil_hi, n_lo, n, zc, v_l, v_a, v_z, omega, yaw_rate, dt, kb_hi, area, eps2)
        fl += fl2
        fa += fa2
        fz += fz2
        ml += ml2
        ma += ma2
        mz += mz2
        s0 += s02
        s1 += s12
        s2 += s22
        spin_hi = area * soil_hi[SOIL.DAMP] * spin2
        kz += kz2
        wk += wk2
        cz += area * soil_hi[SOIL.DAMP] * nc2
    new_touched = _scatter(data, work, n)
    loaded = n
    work_done = wk
    # Chrono's sink_scm: sinkage of the node nearest below the wheel centre.
    ic = int(round(xc * inv_d))
    jc = int(round(yc * inv_d))
    sc = find_tile(keys, slots, tile_key(ic >> TILE_BITS, jc >> TILE_BITS))
    sink_centre = 0.0
    if sc >= 0:
        sink_centre = -data[sc, ((ic & TILE_MASK) << TILE_BITS) | (jc & TILE_MASK), N.LEVEL]
    meta[META.TOUCHED] += new_touched
    out[wi, C.FL] = fl
    out[wi, C.FA] = fa
    out[wi, C.FZ] = fz
    out[wi, C.ML] = ml
    out[wi, C.MA] = ma
    out[wi, C.MZ] = mz
    out[wi, C.S0] = s0
    out[wi, C.S1] = s1
    out[wi, C.S2] = s2
    out[wi, C.SPIN_DAMP] = area * damp * spin_damp + spin_hi
    out[wi, C.KZ] = area * kz
    out[wi, C.CZ] = cz
    out[wi, C.HITS] = nhit
    out[wi, C.LOADED] = loaded
    out[wi, C.WORK] = work_done
    out[wi, C.SINK_CENTRE] = sink_centre
    out[wi, C.AREA] = loaded * area
    if need_patch and nhit > 0:
        out[wi, C.INV_B] = _hull_inv_b(rows, j0, nrows, spacing)
    return STATUS_OK
