"""The SPH pair passes, as a template compiled once per model combination.

The block between the ``bindings`` markers names the chosen kernel functions, dimension and
switches as module globals. numba freezes globals at compile time, so a switch that is off
is dead code and the pair loop carries no branch on model names. ``sphcli.compile`` writes
a copy of this file with other bindings for each combination a case selects; numba's
on-disk cache then serves it to later runs. Imported as it is, this module is the default
combination in 2D.

Passes (spec sections 2-5):
  density  rho_i = m sum_j W_ij (j includes i), summation density;
  eos      p_i from rho_i, and p_i / rho_i^2 for the symmetric gradient;
  forces   dv_i/dt = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij + g,
           Pi_ij the Monaghan (1992) artificial viscosity for approaching pairs.
Every pair term is a * x_ij + b * v_ij with scalar a, b, so one accumulation serves all.
"""
import numba as nb
import numpy as np

from sphcli.grid import full_spans, half_spans, own_span_end

# --- bindings ---
from sphcli.kernels import wendland_c2_f as W_F, wendland_c2_dfq as G_F  # noqa: E402
from sphcli.physics.eos import tait as EOS  # noqa: E402
DIM = 2
MONAGHAN = True
# --- end bindings ---

# error_model="numpy": numba's default Python error model guards every division with a
# ZeroDivisionError branch, which stops LLVM from vectorising the pair loops (measured
# 1.6-1.8x on the force span). Pair loops are written branch-free (selects) for the same
# reason.
_inline = nb.njit(cache=True, inline="always", fastmath=True, error_model="numpy")
_par = nb.njit(cache=True, parallel=True, fastmath=True, error_model="numpy")

# Indices into the params array handed to the force pass.
P_MASS, P_INV_H, P_H2, P_GNORM, P_ALPHA_C0_H, P_ETA2 = range(6)
N_PARAMS = 6


@_inline
def _xyz(a, i):
    return a[0, i], a[1, i], (a[2, i] if DIM == 3 else 0.0)


@_inline
def _density_span(pos, xi, yi, zi, a, b, invH, rho, scatter):
    """Sum of W shapes over the span [a, b); with scatter, also adds them to each j.
    Span loops run over unsigned indices: with signed ones numba's negative-index
    wraparound makes LLVM emit gathers (measured 2x slower in 3D)."""
    s = 0.0
    for j in range(np.uint64(a), np.uint64(b)):
        dx = xi - pos[0, j]
        dy = yi - pos[1, j]
        r2 = dx * dx + dy * dy
        if DIM == 3:
            dz = zi - pos[2, j]
            r2 += dz * dz
        w = W_F(np.sqrt(r2) * invH)  # zero beyond the support: no branch needed
        s += w
        if scatter:
            rho[j] += w
    return s


@_inline
def _cell_xyz(c, nx, ny):
    t = c // nx
    return c % nx, t % ny, t // ny


@_par
def density_half(pos, cell_start, dims, groups, H, w_norm, mass, rho):
    """Summation density, each pair once; even slabs then odd slabs in parallel, thread g
    taking the slabs groups[phase, g] .. groups[phase, g + 1] of that parity."""
    invH = 1.0 / H
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    rho[:] = 0.0
    spans = np.empty((nthreads, 4, 2), dtype=np.int64)
    for phase in range(2):
        for g in nb.prange(nthreads):
            sp = spans[g]
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for c in range(c0, c0 + per_slab):
                    ix, iy, iz = _cell_xyz(c, nx, ny)
                    ns = half_spans(cell_start, c, ix, iy, iz, dims, sp)
                    e0 = own_span_end(cell_start, c, ix, nx)
                    for i in range(cell_start[c], cell_start[c + 1]):
                        xi, yi, zi = _xyz(pos, i)
                        s = _density_span(pos, xi, yi, zi, i + 1, e0, invH, rho, True)
                        for q in range(ns):
                            s += _density_span(pos, xi, yi, zi, sp[q, 0], sp[q, 1], invH,
                                               rho, True)
                        rho[i] += s
    w0 = W_F(0.0)
    wmass = w_norm * mass
    for i in nb.prange(rho.size):
        rho[i] = (rho[i] + w0) * wmass


@_par
def density_full(pos, cell_start, dims, groups, H, w_norm, mass, rho):
    """Summation density, gathered: thread g takes cells groups[g] .. groups[g + 1] and
    writes only their particles."""
    invH = 1.0 / H
    nx = dims[0]
    ny = dims[1]
    wmass = w_norm * mass
    nthreads = groups.size - 1
    spans = np.empty((nthreads, 9, 2), dtype=np.int64)
    for g in nb.prange(nthreads):
        sp = spans[g]
        for c in range(groups[g], groups[g + 1]):
            ix, iy, iz = _cell_xyz(c, nx, ny)
            ns = full_spans(cell_start, ix, iy, iz, dims, sp)
            for i in range(cell_start[c], cell_start[c + 1]):
                xi, yi, zi = _xyz(pos, i)
                s = 0.0
                for q in range(ns):
                    s += _density_span(pos, xi, yi, zi, sp[q, 0], sp[q, 1], invH, rho,
                                       False)
                rho[i] = s * wmass  # the spans include i itself: the self term


@_par
def eos_pass(rho, eos_params, p, pr2):
    """Pressure from the equation of state, and p / rho^2 for the symmetric gradient."""
    for i in nb.prange(rho.size):
        pi = EOS(rho[i], eos_params)
        p[i] = pi
        pr2[i] = pi / (rho[i] * rho[i])


@_inline
def _pair_coeffs(r2, xv, pr2_i, pr2_j, rho_i, rho_j, params):
    """Scalar coefficients (a, b) of the pair acceleration a x_ij + b v_ij on particle i."""
    q = np.sqrt(r2) * params[P_INV_H]
    gw = params[P_GNORM] * G_F(q)  # grad_i W_ij = gw * x_ij
    c = pr2_i + pr2_j
    if MONAGHAN:
        # Pi_ij = -alpha c0 mu_ij / rho_bar, mu_ij = h v.x / (r^2 + eta^2), approaching only
        xn = xv if xv < 0.0 else 0.0
        c -= params[P_ALPHA_C0_H] * xn / ((r2 + params[P_ETA2]) * 0.5 * (rho_i + rho_j))
    return -params[P_MASS] * c * gw, 0.0


@_inline
def _force_span(pos, vel, rho, pr2, i, a, b, params, acc, scatter, nbuf):
    """Pair accelerations of the span [a, b) on i, returned as (ax, ay, az); with scatter,
    the opposite is added to each j.

    Two stages: the span's candidates (about 7 per true neighbour with cells of side H) are
    first filtered by distance into nbuf, branch-free; the force is then computed for the
    true neighbours only."""
    H2 = params[P_H2]
    xi, yi, zi = _xyz(pos, i)
    k = 0
    for j in range(np.uint64(a), np.uint64(b)):
        dx = xi - pos[0, j]
        dy = yi - pos[1, j]
        r2 = dx * dx + dy * dy
        if DIM == 3:
            dz = zi - pos[2, j]
            r2 += dz * dz
        nbuf[k] = j
        k += 1 if r2 < H2 else 0
    ui, vi, wi = _xyz(vel, i)
    pr2_i = pr2[i]
    rho_i = rho[i]
    ax = 0.0
    ay = 0.0
    az = 0.0
    for t in range(k):
        j = nbuf[t]
        dx = xi - pos[0, j]
        dy = yi - pos[1, j]
        du = ui - vel[0, j]
        dv = vi - vel[1, j]
        r2 = dx * dx + dy * dy
        xv = dx * du + dy * dv
        if DIM == 3:
            dz = zi - pos[2, j]
            dw = wi - vel[2, j]
            r2 += dz * dz
            xv += dz * dw
        ca, cb = _pair_coeffs(r2, xv, pr2_i, pr2[j], rho_i, rho[j], params)
        fx = ca * dx + cb * du
        fy = ca * dy + cb * dv
        ax += fx
        ay += fy
        if scatter:
            acc[0, j] -= fx
            acc[1, j] -= fy
        if DIM == 3:
            fz = ca * dz + cb * dw
            az += fz
            if scatter:
                acc[2, j] -= fz
    return ax, ay, az


@_inline
def _max_occupancy(cell_start):
    m = 0
    for c in range(cell_start.size - 1):
        m = max(m, cell_start[c + 1] - cell_start[c])
    return m


@_inline
def _add(acc, i, ax, ay, az):
    acc[0, i] += ax
    acc[1, i] += ay
    if DIM == 3:
        acc[2, i] += az


@_par
def forces_half(pos, vel, rho, pr2, cell_start, dims, groups, params, gravity, acc):
    """Pair accelerations, each pair once (equal and opposite), plus the body force."""
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    for i in nb.prange(rho.size):
        for k in range(DIM):
            acc[k, i] = gravity[k]
    spans = np.empty((nthreads, 4, 2), dtype=np.int64)
    nbufs = np.empty((nthreads, 3 * _max_occupancy(cell_start)), dtype=np.uint64)
    for phase in range(2):
        for g in nb.prange(nthreads):
            sp = spans[g]
            nbuf = nbufs[g]
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for c in range(c0, c0 + per_slab):
                    ix, iy, iz = _cell_xyz(c, nx, ny)
                    ns = half_spans(cell_start, c, ix, iy, iz, dims, sp)
                    e0 = own_span_end(cell_start, c, ix, nx)
                    for i in range(cell_start[c], cell_start[c + 1]):
                        ax, ay, az = _force_span(pos, vel, rho, pr2, i, i + 1, e0, params,
                                                 acc, True, nbuf)
                        _add(acc, i, ax, ay, az)
                        for q in range(ns):
                            ax, ay, az = _force_span(pos, vel, rho, pr2, i, sp[q, 0],
                                                     sp[q, 1], params, acc, True, nbuf)
                            _add(acc, i, ax, ay, az)


@_par
def forces_full(pos, vel, rho, pr2, cell_start, dims, groups, params, gravity, acc):
    """Pair accelerations gathered per particle (each pair computed from both ends)."""
    nx = dims[0]
    ny = dims[1]
    nthreads = groups.size - 1
    spans = np.empty((nthreads, 9, 2), dtype=np.int64)
    nbufs = np.empty((nthreads, 3 * _max_occupancy(cell_start)), dtype=np.uint64)
    for g in nb.prange(nthreads):
        sp = spans[g]
        nbuf = nbufs[g]
        for c in range(groups[g], groups[g + 1]):
            ix, iy, iz = _cell_xyz(c, nx, ny)
            ns = full_spans(cell_start, ix, iy, iz, dims, sp)
            for i in range(cell_start[c], cell_start[c + 1]):
                for k in range(DIM):
                    acc[k, i] = gravity[k]
                for q in range(ns):
                    ax, ay, az = _force_span(pos, vel, rho, pr2, i, sp[q, 0], sp[q, 1],
                                             params, acc, False, nbuf)
                    _add(acc, i, ax, ay, az)
