"""The numba passes of divergence-free SPH (sphcli.schemes.dfsph): full neighbour lists
with the kernel values and gradients of each pair stored once per step, the densities and
the DFSPH factor, and the Jacobi sweeps of the two pressure solves.

Every pass is a gather: each particle writes only its own entries (the lists hold both
directions of every pair), so the results do not depend on the number of threads; the
sums over particles (the solves' mean errors) are taken in fixed chunks, in order, for the
same reason.

Notation (Bender & Koschier 2017, with kappa = p / rho^2 instead of their p / rho):
  a fluid particle's pressure acceleration   a_i = -sum_j m (k_i + k_j) grad W_ij
                                                   - sum_b psi_b k_i grad W_ib,
  D_i = |sum_j m grad W_ij + sum_b psi_b grad W_ib|^2 + sum_j |m grad W_ij|^2
  (fluid j only in the second sum), so that a change dk_i of particle i's own kappa
  changes its predicted density by -dt^2 dk_i D_i (the Jacobi approximation).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_par = nb.njit(cache=True, parallel=True, error_model="numpy")
_jit = nb.njit(cache=True, error_model="numpy")
_inline = nb.njit(cache=True, inline="always", error_model="numpy")

# --- copies of sphcli.kernels' shapes and sphcli.grid's stencil rows ---------------------------
# numba's cache of a cache=True function tracks its own file only: a jitted module calling
# another sphcli module's jitted functions would keep stale code after an edit there
# (tests/test_compile.py). The copies are checked against the originals by
# tests/test_dfsph.py (the kernel values, and the lists against grid.pairs_full).

@_inline
def gaussian_f(q):
    return math.exp(-9.0 * q * q) if q < 1.0 else 0.0


@_inline
def gaussian_dfq(q):
    return -18.0 * math.exp(-9.0 * q * q) if q < 1.0 else 0.0


@_inline
def lucy_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return (1.0 + 3.0 * q) * u * u * u


@_inline
def lucy_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -12.0 * u * u


@_inline
def spiky_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return u * u * u


@_inline
def spiky_dfq(q):
    # The gradient does not vanish at q -> 0 (that is the point of spiky); coincident
    # particles (x_ij = 0) get zero force instead of 0 * inf.
    if q >= 1.0 or q <= 0.0:
        return 0.0
    u = 1.0 - q
    return -3.0 * u * u / q


@_inline
def poly6_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q * q
    return u * u * u


@_inline
def poly6_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q * q
    return -6.0 * u * u


@_inline
def cubic_spline_f(q):
    s = 2.0 * q
    if s >= 2.0:
        return 0.0
    a = 2.0 - s
    w = 0.25 * a * a * a
    if s < 1.0:
        b = 1.0 - s
        w -= b * b * b
    return w


@_inline
def cubic_spline_dfq(q):
    # f'(q)/q = 2 d/ds / q = 4 (d/ds) / s; for s < 1, d/ds = -3 s + 9/4 s^2.
    s = 2.0 * q
    if s >= 2.0:
        return 0.0
    if s < 1.0:
        return 4.0 * (-3.0 + 2.25 * s)
    a = 2.0 - s
    return 4.0 * (-0.75 * a * a) / s


@_inline
def wendland_c2_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return u2 * u2 * (1.0 + 4.0 * q)


@_inline
def wendland_c2_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -20.0 * u * u * u


@_inline
def wendland_c4_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return u2 * u2 * u2 * (1.0 + 6.0 * q + 35.0 / 3.0 * q * q)


@_inline
def wendland_c4_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return -56.0 / 3.0 * (1.0 + 5.0 * q) * u2 * u2 * u


@_inline
def min_image(d, periodic, L, invL):
    """Minimum-image separation along one axis (identity when not periodic)."""
    if periodic:
        return d - L * np.floor(d * invL + 0.5)
    return d


@_inline
def _row(cell_start, ix, row_base, nx, px, spans, k):
    """Add the spans of cells ix-1 .. ix+1 of the row starting at cell row_base to
    spans[k:]: one span, or two when the row wraps around a periodic x axis."""
    lo = ix - 1
    hi = ix + 1
    if px:
        if lo < 0:
            spans[k, 0] = cell_start[row_base + nx - 1]
            spans[k, 1] = cell_start[row_base + nx]
            k += 1
            lo = 0
        if hi >= nx:
            spans[k, 0] = cell_start[row_base]
            spans[k, 1] = cell_start[row_base + 1]
            k += 1
            hi = nx - 1
    else:
        lo = max(lo, 0)
        hi = min(hi, nx - 1)
    spans[k, 0] = cell_start[row_base + lo]
    spans[k, 1] = cell_start[row_base + hi + 1]
    return k + 1


@_inline
def _wrap(j, n, p):
    """Neighbour row/slab index j along an axis of n cells: wrapped if periodic, -1 if it
    falls outside a closed axis."""
    if j < 0:
        return n - 1 if p else -1
    if j >= n:
        return 0 if p else -1
    return j


@_inline
def _cell_coords(c, dims):
    ix = c % dims[0]
    t = c // dims[0]
    return ix, t % dims[1], t // dims[1]


MAX_FULL_SPANS = 18


# Kernel ids of the pair table builder (numba cannot cache a function taking another as an
# argument, so the kernel is picked by number here; tests check the table covers KERNELS).
KERNEL_IDS = {name: i for i, name in enumerate(
    ("gaussian", "lucy", "spiky", "poly6", "cubic_spline", "wendland_c2", "wendland_c4"))}


@_inline
def _f(kid, q):
    if kid == 0:
        return gaussian_f(q)
    if kid == 1:
        return lucy_f(q)
    if kid == 2:
        return spiky_f(q)
    if kid == 3:
        return poly6_f(q)
    if kid == 4:
        return cubic_spline_f(q)
    if kid == 5:
        return wendland_c2_f(q)
    return wendland_c4_f(q)


@_inline
def _dfq(kid, q):
    if kid == 0:
        return gaussian_dfq(q)
    if kid == 1:
        return lucy_dfq(q)
    if kid == 2:
        return spiky_dfq(q)
    if kid == 3:
        return poly6_dfq(q)
    if kid == 4:
        return cubic_spline_dfq(q)
    if kid == 5:
        return wendland_c2_dfq(q)
    return wendland_c4_dfq(q)


@_jit
def kernel_values(kid, q):
    """f(q) and f'(q)/q of kernel kid (tests)."""
    return _f(kid, q), _dfq(kid, q)


CHUNK = 256  # particles per piece of work (the span buffer is allocated once per piece)
SPREAD = 16  # pieces_order's stride


def pieces_order(pieces: int) -> np.ndarray:
    """The order in which a pass's parallel loop takes its pieces: 0, 16, 32, ..., 1, 17, ...
    numba's prange gives each thread one contiguous stretch of the iteration space, and the
    particles are in cell order: the fluid (the work) sits in a few stretches of it (the
    column, later the floor), which one thread would get while the other had the walls.
    Taken with a stride, each thread's stretch of pieces spreads over the whole domain.
    Every piece writes only its own particles (and its own partial sums): the results do
    not depend on the order or the number of threads."""
    return np.concatenate([np.arange(s, pieces, SPREAD, dtype=np.int64)
                           for s in range(min(SPREAD, pieces))]) if pieces else \
        np.zeros(0, dtype=np.int64)


@_inline
def _store(i, j, k, cap, r2, dxv, dyv, dzv, dim, inv_h, dkid, gkid, w_norm, g_norm,
           nl, w, gw):
    if k < cap:
        q = math.sqrt(r2) * inv_h
        nl[i, k] = j
        w[i, k] = w_norm * _f(dkid, q)
        gs = g_norm * _dfq(gkid, q)
        gw[i, k, 0] = gs * dxv
        gw[i, k, 1] = gs * dyv
        if dim == 3:
            gw[i, k, 2] = gs * dzv


@_par
def sort_cells_by_x(pos, order, cell_start):
    """Order each cell's particles by x (an insertion sort of its stretch of order, stable:
    the same on any number of threads). The cells of a row of the grid are contiguous and
    in x order, so a row's particles are then sorted by x, and build_pairs reads only the
    stretch within H of a particle along x."""
    for c in nb.prange(cell_start.size - 1):
        a = cell_start[c]
        b = cell_start[c + 1]
        for k in range(a + 1, b):
            o = order[k]
            x = pos[0, o]
            m = k - 1
            while m >= a and pos[0, order[m]] > x:
                order[m + 1] = order[m]
                m -= 1
            order[m + 1] = o


@_inline
def _face_gap(d, v, lo, size, i):
    """Distance along one axis from coordinate v to the cells d = -1 / +1 away from its
    cell i (whose lower face is lo + i size); 0 for its own cell (d = 0)."""
    if d < 0:
        g = v - (lo + i * size)
    elif d > 0:
        g = lo + (i + 1) * size - v
    else:
        g = 0.0
    return g if g > 0.0 else 0.0


@_inline
def _first_above(pos, a, b, x):
    """The first index in [a, b) whose pos[0] > x (pos[0, a:b] sorted ascending)."""
    while a < b:
        m = (a + b) >> 1
        if pos[0, m] > x:
            b = m
        else:
            a = m + 1
    return a


@_par
def build_pairs(pos, kind, cells, cell_start, dims, per, box, H, dkid, gkid, w_norm, g_norm,
                nl, cnt, w, gw, bsum, fluid_before, akinci, lower, cell, mass, w0, rho0, rho,
                inv_d, d_floor, order, keep_w, ve, eta2):
    """Full neighbour lists (j != i, r < H) in cell order, with W_ij (density kernel) and
    grad_i W_ij (gradient kernel). cells: each sorted particle's cell; each cell's particles
    sorted by x (sort_cells_by_x); fluid_before[j]: the number of fluid particles before
    sorted index j. A boundary particle's row holds its fluid neighbours only (nothing else
    reads the others), and, with Akinci's volumes (akinci), bsum the sum of W over its
    boundary neighbours. A boundary particle with no fluid in its stencil is no fluid
    particle's neighbour: its row is left empty without a search (the walls away from the
    fluid cost nothing). Rows longer than the lists hold are counted in cnt but not stored:
    the caller grows the lists and repeats.

    Without Akinci's volumes every particle has the fluid's mass: the rows then take the
    mass-weighted gradients m grad W_ij at once, W_ij is kept in the boundary rows only
    (their extrapolation's weights; in every row with keep_w: surface tension's sums), and
    each fluid particle's density and 1 / D_i are summed here (what densities does with
    Akinci's volumes).

    The candidates: of each row of 3 cells along x (lower, cell: the grid's origin and cell
    sizes), a row whose cells are farther than H from the particle across y and z is
    skipped; in the others, only the stretch within sqrt(H^2 - gap^2) of it along x is read
    (a bisection on the row's x order), unless x is periodic (the row then wraps: read
    whole). About half the candidates of the whole 3 x 3 x 3 cells.

    ve (fluid rows, when ve has the lists' shape: a viscosity is on): the viscous pass's
    scalar of each pair, 1 / (c_ij (r^2 + eta2)) with grad W_ij's stored vector c_ij x_ij,
    so that x_ij . v_ij / (r^2 + eta2) = ve (gw . v_ij) and m x_ij . grad W_ij / (r^2 +
    eta2) = ve |gw|^2 without positions (viscous_forces); 0 where c_ij (r^2 + eta2) is
    below 1e-20 of its scale (a pair at the kernel's edge, whose gw is then ~0)."""
    dim = pos.shape[0]
    n = pos.shape[1]
    cap = nl.shape[1]
    H2 = H * H
    inv_h = 1.0 / H
    nx = dims[0]
    ny = dims[1]
    nz = dims[2]
    px = per[0] != 0 and nx > 1
    py = per[1]
    pz = per[2] if dim == 3 else False
    fold = not akinci
    gm = g_norm * mass if fold else g_norm
    with_ve = ve.shape[0] == n and n > 0
    ve_floor = 1e-20 * abs(gm) * H2
    for q in nb.prange(order.size):  # order: pieces_order of the CHUNK pieces
        piece = order[q]
        spans = np.empty((MAX_FULL_SPANS, 2), dtype=np.int64)
        lim = np.empty(MAX_FULL_SPANS)
        for i in range(piece * CHUNK, min(n, (piece + 1) * CHUNK)):
            ix, iy, iz = _cell_coords(cells[i], dims)
            boundary = kind[i] != 0
            xi = pos[0, i]
            yi = pos[1, i]
            zi = pos[2, i] if dim == 3 else 0.0
            cnt[i] = 0
            bsum[i] = 0.0
            ns = 0
            fluid_near = False
            for dz in range(-1, 2):
                if nz > 1:
                    jz = _wrap(iz + dz, nz, per[2])
                    gz = _face_gap(dz, zi, lower[2], cell[2], iz)
                else:
                    jz = 0 if dz == 0 else -1
                    gz = 0.0
                if jz < 0:
                    continue
                for dy in range(-1, 2):
                    jy = _wrap(iy + dy, ny, per[1]) if ny > 1 else (0 if dy == 0 else -1)
                    if jy < 0:
                        continue
                    gy = _face_gap(dy, yi, lower[1], cell[1], iy) if ny > 1 else 0.0
                    # (margins of 1e-9 H: a pair at r = H on the lattice, rounded to just
                    # inside, is a neighbour as grid.pairs_full finds it)
                    e2 = gy * gy + gz * gz
                    if e2 >= H2 * (1.0 - 1e-9):
                        continue
                    k0 = ns
                    ns = _row(cell_start, ix, (jy + ny * jz) * nx, nx, px, spans, ns)
                    for s in range(k0, ns):
                        lim[s] = math.sqrt(H2 - e2) + 1e-9 * H
                        if fluid_before[spans[s, 1]] > fluid_before[spans[s, 0]]:
                            fluid_near = True
            if boundary:
                rho[i] = rho0
                inv_d[i] = 0.0
                if not fluid_near:
                    continue
            k = 0
            bs = 0.0
            ws = 0.0  # fold: sum W, sum m grad W, sum over fluid j of |m grad W|^2
            sx = 0.0
            sy = 0.0
            sz = 0.0
            sq = 0.0
            for s in range(ns):
                a = spans[s, 0]
                b = spans[s, 1]
                if boundary and not akinci and fluid_before[b] == fluid_before[a]:
                    continue
                if not px:  # the row's stretch within the reach along x
                    a = _first_above(pos, a, b, xi - lim[s])
                    hi = xi + lim[s]
                else:
                    hi = math.inf
                for j in range(a, b):
                    if pos[0, j] >= hi:
                        break
                    dxv = min_image(xi - pos[0, j], px, box[0], box[3])
                    dyv = min_image(yi - pos[1, j], py, box[1], box[4])
                    r2 = dxv * dxv + dyv * dyv
                    dzv = 0.0
                    if dim == 3:
                        dzv = min_image(zi - pos[2, j], pz, box[2], box[5])
                        r2 += dzv * dzv
                    if r2 >= H2 or j == i:
                        continue
                    if boundary and kind[j] != 0:
                        if akinci:  # (bsum is Akinci's volumes' only)
                            bs += w_norm * _f(dkid, math.sqrt(r2) * inv_h)
                        continue
                    if k < cap:
                        q = math.sqrt(r2) * inv_h
                        nl[i, k] = j
                        wk = w_norm * _f(dkid, q)
                        if boundary or keep_w or not fold:
                            w[i, k] = wk
                        gs = gm * _dfq(gkid, q)
                        gx = np.float32(gs * dxv)
                        gy = np.float32(gs * dyv)
                        gw[i, k, 0] = gx
                        gw[i, k, 1] = gy
                        gz = np.float32(0.0)
                        if dim == 3:
                            gz = np.float32(gs * dzv)
                            gw[i, k, 2] = gz
                        if with_ve and not boundary:
                            den = gs * (r2 + eta2)
                            ve[i, k] = np.float32(1.0 / den) if abs(den) > ve_floor else \
                                np.float32(0.0)
                        if fold and not boundary:
                            ws += wk
                            sx += gx
                            sy += gy
                            sz += gz
                            if kind[j] == 0:
                                sq += (np.float64(gx) * gx + np.float64(gy) * gy
                                       + np.float64(gz) * gz)
                    k += 1
            cnt[i] = k
            bsum[i] = bs
            if fold and not boundary and k <= cap:
                rho[i] = mass * (w0 + ws)
                dd = sx * sx + sy * sy + sz * sz + sq
                inv_d[i] = 1.0 / dd if dd > d_floor else 0.0


@_par
def densities(kind, bsum, nl, cnt, w, gw, mass, w0, rho0, psi, rho, inv_d, d_floor, ve):
    """With Akinci's volumes (build_pairs sums the rest itself): the boundary volumes psi_b
    (Akinci et al. 2012: rho0 / sum_k W_bk over the boundary neighbours and itself), then
    each fluid particle's density rho_i = m W_0 + sum_j m W_ij +
    sum_b psi_b W_ib and its 1 / D_i (0 where D_i <= d_floor: a particle without
    neighbours), D_i = |sum_j m_j grad W_ij|^2 + sum_j |m grad W_ij|^2 (fluid j in the
    second sum). Boundary particles read rho0.

    gw is scaled in place to the mass-weighted gradients the sweeps read: m_j grad W_ij
    in a fluid row (m_j = psi_j for a boundary neighbour), psi_b grad W_bj in a boundary
    row (whose neighbours are fluid); no sweep then looks up a neighbour's kind or mass.
    ve (when it has the lists' shape) is divided by m_j alike (build_pairs: ve's gradient
    is gw's)."""
    dim = gw.shape[2]
    n = kind.size
    with_ve = ve.shape[0] == n and n > 0
    for i in nb.prange(n):
        if kind[i] != 0:
            psi[i] = rho0 / (w0 + bsum[i])
    for i in nb.prange(n):
        if kind[i] != 0:
            rho[i] = rho0
            inv_d[i] = 0.0
            for k in range(cnt[i]):
                for a in range(dim):
                    gw[i, k, a] *= psi[i]
            continue
        r = mass * w0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sq = 0.0
        for k in range(cnt[i]):
            j = nl[i, k]
            mj = mass if kind[j] == 0 else psi[j]
            r += mj * w[i, k]
            for a in range(dim):
                gw[i, k, a] *= mj
            if with_ve:
                ve[i, k] /= mj
            gx = gw[i, k, 0]
            gy = gw[i, k, 1]
            gz = gw[i, k, dim - 1] if dim == 3 else 0.0
            sx += gx
            sy += gy
            sz += gz
            if kind[j] == 0:
                sq += gx * gx + gy * gy + gz * gz
        rho[i] = r
        dd = sx * sx + sy * sy + sz * sz + sq
        inv_d[i] = 1.0 / dd if dd > d_floor else 0.0


STAT_CHUNK = 1024  # particles per partial sum of the solves' statistics (fixed: thread-independent)


@_par
def rate_update(vel, kind, nl, cnt, mgw, rho, inv_d, kappa, dk, dt, rho0, scale, share,
                part, order):
    """One Jacobi iteration's pass over the fluid. Each fluid particle's density rate
    D rho_i / Dt = sum_j m_j (v_i - v_j) . grad W_ij from the current velocities (mgw: the
    mass-weighted gradients; boundary particles move with their prescribed velocity), and
    its update of kappa >= 0: density solve (share > 0): s_i = share (rho_i - rho0) + dt
    rate_i, share the part of the present density error this step removes (1; less for a
    step cut short to hit an output time: removing all of it within a tiny dt would kick
    the particles at (rho - rho0) / dt); divergence solve (share = 0): s_i = dt rate_i;
    kappa_i += scale s_i / (dt^2 D_i), scale the relaxation, clamped at 0 (no tension: a
    warm start that pushes too hard relaxes, a free surface stays free). dk: the change
    (0 for boundary particles). The residual of the complementarity problem kappa >= 0,
    s <= 0, kappa s = 0 is |s_i| / rho0 where kappa_i > 0 (a pressed particle must sit at
    rho0: an over-pressure, from a warm start, counts), else the compression max(s_i, 0) /
    rho0. Per chunk of STAT_CHUNK particles c, part[c] = (sum of the residuals, fluid
    particles, sum of the compressions, largest compression), before the update
    (reduce_parts adds them in order: the same on any number of threads)."""
    dim = vel.shape[0]
    n = kind.size
    inv_dt2 = 1.0 / (dt * dt)
    for q in nb.prange(order.size):  # order: pieces_order of the STAT_CHUNK chunks
        c = order[q]
        es = 0.0
        cs = 0.0
        cm = 0.0
        nf = 0
        for i in range(c * STAT_CHUNK, min(n, (c + 1) * STAT_CHUNK)):
            if kind[i] != 0:
                dk[i] = 0.0
                continue
            r = 0.0
            vx = vel[0, i]
            vy = vel[1, i]
            if dim == 3:
                vz = vel[2, i]
                for k in range(cnt[i]):
                    j = nl[i, k]
                    r += ((vx - vel[0, j]) * mgw[i, k, 0] + (vy - vel[1, j]) * mgw[i, k, 1]
                          + (vz - vel[2, j]) * mgw[i, k, 2])
            else:
                for k in range(cnt[i]):
                    j = nl[i, k]
                    r += (vx - vel[0, j]) * mgw[i, k, 0] + (vy - vel[1, j]) * mgw[i, k, 1]
            s = dt * r + share * (rho[i] - rho0)
            comp = s / rho0 if s > 0.0 else 0.0
            err = abs(s) / rho0 if kappa[i] > 0.0 else comp
            k_new = kappa[i] + scale * s * inv_d[i] * inv_dt2
            if k_new < 0.0:
                k_new = 0.0
            dk[i] = k_new - kappa[i]
            kappa[i] = k_new
            es += err
            cs += comp
            if comp > cm:
                cm = comp
            nf += 1
        part[c, 0] = es
        part[c, 1] = nf
        part[c, 2] = cs
        part[c, 3] = cm


@_jit
def reduce_parts(part):
    """(mean residual, mean compression, largest compression) over the fluid from
    rate_update's partial sums, added in chunk order."""
    es = 0.0
    cs = 0.0
    cm = 0.0
    nf = 0.0
    for c in range(part.shape[0]):
        es += part[c, 0]
        nf += part[c, 1]
        cs += part[c, 2]
        if part[c, 3] > cm:
            cm = part[c, 3]
    if nf == 0.0:
        return 0.0, 0.0, 0.0
    return es / nf, cs / nf, cm


@_par
def boundary_weights(pos, kind, nl, cnt, w, active, gravity, rho0, per, box, inv_den, hydro):
    """Once per step, for the boundary particles with fluid neighbours (active): 1 / sum_f
    W_bf and the hydrostatic part of their extrapolated kappa, sum_f g . (x_b - x_f) W_bf /
    (rho0 sum_f W_bf) (boundary_kappa)."""
    dim = pos.shape[0]
    for m in nb.prange(active.size):
        b = active[m]
        den = 0.0
        gs = 0.0
        for k in range(cnt[b]):
            f = nl[b, k]
            gx = 0.0
            for a in range(dim):
                gx += gravity[a] * min_image(pos[a, b] - pos[a, f], per[a], box[a],
                                             box[3 + a])
            gs += gx * w[b, k]
            den += w[b, k]
        inv_den[m] = 1.0 / den if den > 0.0 else 0.0
        hydro[m] = gs * inv_den[m] / rho0


@_par
def boundary_kappa(active, nl, cnt, w, kappa, dk, inv_den, hydro, with_hydro):
    """The kappa of each boundary particle with fluid neighbours (active), extrapolated from
    the fluid's (Adami, Hu & Adams 2012) with boundary_weights' factors: kappa_b =
    max(sum_f kappa_f W_bf / sum_f W_bf (+ the hydrostatic part: with_hydro), 0); dk_b its
    change."""
    for m in nb.prange(active.size):
        b = active[m]
        num = 0.0
        for k in range(cnt[b]):
            num += kappa[nl[b, k]] * w[b, k]
        kb = num * inv_den[m]
        if with_hydro:
            kb += hydro[m]
        if kb < 0.0:
            kb = 0.0
        dk[b] = kb - kappa[b]
        kappa[b] = kb


@_par
def apply_kappa(vel, kind, nl, cnt, mgw, dk, dt, dvp, order):
    """v_i -= dt sum_j m_j (dk_i + dk_j) grad W_ij for the fluid (mgw: the mass-weighted
    gradients, m_j = psi_j for a boundary neighbour, whose dk is 0 with Akinci's mirrored
    pressure, else the change of its extrapolated kappa: boundary_kappa); dvp += the
    change. The pair terms are antisymmetric: momentum is kept to round-off. A boundary
    particle b gathers the reaction on it, dt m psi_b sum_i (dk_i + dk_b) grad_i W_ib,
    divided by m (what a free body's load sums; its velocity is left as prescribed): its
    row's mgw is psi_b grad_b W_bi = -psi_b grad_i W_ib."""
    dim = vel.shape[0]
    n = kind.size
    for q in nb.prange(order.size):  # order: pieces_order of the CHUNK pieces
        piece = order[q]
        for i in range(piece * CHUNK, min(n, (piece + 1) * CHUNK)):
            _apply_one(vel, kind, nl, cnt, mgw, dk, dt, dvp, dim, i)


@_inline
def _apply_one(vel, kind, nl, cnt, mgw, dk, dt, dvp, dim, i):
    if cnt[i] > 0:
        ki = dk[i]
        dx = 0.0
        dy = 0.0
        dz = 0.0
        for k in range(cnt[i]):
            f = ki + dk[nl[i, k]]
            dx -= f * mgw[i, k, 0]
            dy -= f * mgw[i, k, 1]
            if dim == 3:
                dz -= f * mgw[i, k, 2]
        dvp[0, i] += dt * dx
        dvp[1, i] += dt * dy
        if dim == 3:
            dvp[2, i] += dt * dz
        if kind[i] == 0:
            vel[0, i] += dt * dx
            vel[1, i] += dt * dy
            if dim == 3:
                vel[2, i] += dt * dz


@_par
def viscous_forces(vel, rho, kind, nl, cnt, mgw, ve, gravity, nu, ac0h, acc, order):
    """The non-pressure accelerations of the fluid: gravity, laminar viscosity (Morris,
    Fox & Zhu 1997: sum_j m_j nu (rho_i + rho_j) / (rho_i rho_j) x_ij . grad W_ij /
    (r^2 + eta^2) v_ij) and Monaghan's (1992) artificial viscosity (approaching pairs:
    -sum_j m_j Pi_ij grad W_ij, Pi = -alpha c0 h mu_ij / rho_bar, mu = v_ij . x_ij /
    (r^2 + eta^2)). x_ij is read off the stored gradient, parallel to it: x_ij . v_ij /
    (r^2 + eta^2) = ve_ij (mgw_ij . v_ij), m_j x_ij . grad W_ij / (r^2 + eta^2) = ve_ij
    |mgw_ij|^2 (build_pairs), so the pass reads no positions. Boundary particles take part
    with mass psi_b (in mgw), density rho0 (their rho) and their prescribed velocity (no
    slip). 0 for boundary particles."""
    dim = vel.shape[0]
    three = dim == 3
    n = kind.size
    for q in nb.prange(order.size):  # order: pieces_order of the CHUNK pieces
        piece = order[q]
        for i in range(piece * CHUNK, min(n, (piece + 1) * CHUNK)):
            if kind[i] != 0:
                for c in range(dim):
                    acc[c, i] = 0.0
                continue
            ax = 0.0
            ay = 0.0
            az = 0.0
            ui = vel[0, i]
            vi = vel[1, i]
            wi = vel[2, i] if three else 0.0
            ri = rho[i]
            for k in range(cnt[i]):
                j = nl[i, k]
                rj = rho[j]
                du = ui - vel[0, j]
                dv = vi - vel[1, j]
                gx = np.float64(mgw[i, k, 0])
                gy = np.float64(mgw[i, k, 1])
                if three:
                    dw = wi - vel[2, j]
                    gz = np.float64(mgw[i, k, 2])
                else:
                    dw = 0.0
                    gz = 0.0
                e = np.float64(ve[i, k])
                if nu > 0.0:
                    lap = nu * (ri + rj) / (ri * rj) * e * (gx * gx + gy * gy + gz * gz)
                    ax += lap * du
                    ay += lap * dv
                    az += lap * dw
                if ac0h > 0.0:
                    # x_ij . v_ij / (r^2 + eta^2), approaching pairs only (branch-free)
                    mu = min(e * (gx * du + gy * dv + gz * dw), 0.0)
                    coef = 2.0 * ac0h * mu / (ri + rj)
                    ax += coef * gx
                    ay += coef * gy
                    az += coef * gz
            acc[0, i] = ax + gravity[0]
            acc[1, i] = ay + gravity[1]
            if three:
                acc[2, i] = az + gravity[2]


@_par
def kick_fluid(vel, acc, kind, dt):
    dim = vel.shape[0]
    for i in nb.prange(kind.size):
        if kind[i] == 0:
            for a in range(dim):
                vel[a, i] += dt * acc[a, i]


@_par
def total_acc(acc, dvp, kind, dt, gravity):
    """acc <- a_nonpressure + dvp / dt for the fluid; g + dvp / dt for the boundary
    particles (their load m (a - g) is the pressure reaction)."""
    dim = acc.shape[0]
    inv = 1.0 / dt
    for i in nb.prange(kind.size):
        for a in range(dim):
            if kind[i] == 0:
                acc[a, i] += dvp[a, i] * inv
            else:
                acc[a, i] = gravity[a] + dvp[a, i] * inv


@_par
def pressure_of(impulse, inv_t, rho, kind, out):
    """p = rho^2 impulse / t: the mean over a time t of both solves' kappa (the
    divergence solve holds part of a fluid at rest up, and the pressure of one step
    swings by the solves' tolerance). Boundary particles: their extrapolated pressure."""
    for i in nb.prange(kind.size):
        out[i] = impulse[i] * inv_t * rho[i] * rho[i]


@_par
def speed_max_fluid(vel, kind):
    """max |v| over the fluid (a max reduction: exact whatever the order)."""
    dim = vel.shape[0]
    n = kind.size
    pieces = (n + 4095) // 4096
    part = np.zeros(pieces)
    for c in nb.prange(pieces):
        m = 0.0
        for i in range(c * 4096, min(n, (c + 1) * 4096)):
            if kind[i] == 0:
                v2 = 0.0
                for a in range(dim):
                    v2 += vel[a, i] * vel[a, i]
                if v2 > m:
                    m = v2
        part[c] = m
    return math.sqrt(part.max()) if pieces else 0.0


# --- surface tension: the continuum surface force (sphcli.physics.capillary's csf) -----------

@_par
def colour_normals(kind, nl, cnt, mgw, scale, normal, order):
    """The colour gradient n_i = sum_j V_j grad_i W_ij of the fluid (boundary particles count
    as liquid), V = m / rho0: scale = 1 / (rho0 c) with c the gradient's lattice calibration
    (mgw: the mass-weighted calibrated gradients; csf's normalisation is the uncalibrated
    kernel's); 0 for boundary particles."""
    dim = normal.shape[0]
    n = kind.size
    for q in nb.prange(order.size):
        piece = order[q]
        for i in range(piece * CHUNK, min(n, (piece + 1) * CHUNK)):
            sx = 0.0
            sy = 0.0
            sz = 0.0
            if kind[i] == 0:
                for k in range(cnt[i]):
                    sx += mgw[i, k, 0]
                    sy += mgw[i, k, 1]
                    if dim == 3:
                        sz += mgw[i, k, 2]
            normal[0, i] = sx * scale
            normal[1, i] = sy * scale
            if dim == 3:
                normal[2, i] = sz * scale


@_inline
def _unit_normal(normal, kind, i, eps, dim):
    """(n_hat, reliable): n / |n| where |n| > eps at a fluid particle, else zero."""
    nx = normal[0, i]
    ny = normal[1, i]
    nz = normal[2, i] if dim == 3 else 0.0
    s = math.sqrt(nx * nx + ny * ny + nz * nz)
    if kind[i] != 0 or s <= eps:
        return 0.0, 0.0, 0.0, 0.0
    return nx / s, ny / s, nz / s, 1.0


@_par
def capillary_acc(kind, nl, cnt, w, mgw, normal, scale, vol, w0, eps, coeff, rho0, fst,
                  order):
    """fst_i = coeff kappa_i n_i / rho0, kappa_i = -sum_j V_j (n_hat_j - n_hat_i) . grad_i
    W_ij / (sum_j V_j W_ij + V_i W_0) over the pairs whose normals are both reliable (Morris
    2000, as sphcli/physics/terms/surface_tension.py; V = vol = m / rho0, V grad W = scale
    mgw); 0 where the normal is not reliable and for boundary particles."""
    dim = normal.shape[0]
    n = kind.size
    for q in nb.prange(order.size):
        piece = order[q]
        for i in range(piece * CHUNK, min(n, (piece + 1) * CHUNK)):
            for a in range(dim):
                fst[a, i] = 0.0
            ex, ey, ez, oi = _unit_normal(normal, kind, i, eps, dim)
            if oi == 0.0:
                continue
            ks = 0.0
            ss = 0.0
            for k in range(cnt[i]):
                j = nl[i, k]
                fx, fy, fz, oj = _unit_normal(normal, kind, j, eps, dim)
                if oj == 0.0:
                    continue
                d = (fx - ex) * mgw[i, k, 0] + (fy - ey) * mgw[i, k, 1]
                if dim == 3:
                    d += (fz - ez) * mgw[i, k, 2]
                ks += scale * d
                ss += vol * w[i, k]
            kappa = -ks / (ss + vol * w0)
            c = coeff * kappa / rho0
            for a in range(dim):
                fst[a, i] = c * normal[a, i]
