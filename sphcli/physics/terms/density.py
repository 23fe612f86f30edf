"""Summation density and the neighbour lists: the grid visitation of the density pass.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numba as nb
import numpy as np

from sphcli.grid import MAX_FULL_SPANS, MAX_HALF_SPANS, full_spans, half_spans, own_span_end
from sphcli.physics.layout import P_H2, P_INV_H, P_MASS, P_WNORM
from sphcli.physics.terms.base import (
    CONTINUITY,
    DIM,
    NEAR,
    W_F,
    _cell_xyz,
    _inline,
    _par,
    _sep,
    _xyz,
)


# --- term ---
# ---- density: grid visitation, neighbour lists -------------------------------------------
@_inline
def _collect(pos, xi, yi, zi, a, b, box, H2, nl, i, k, cap):
    """Append to i's neighbour list the j in [a, b) with r < H (branch-free: the slot is
    written always, the count advances only for neighbours); returns the new count."""
    for j in range(np.uint64(a), np.uint64(b)):
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        r2 = dx * dx + dy * dy + dz * dz
        nl[i, min(k, cap - 1)] = j
        k += 1 if r2 < H2 else 0
    return k


@_inline
def _reported(m, cap):
    """The list length a pass reports: a list that reached the capacity may have had its
    last slot overwritten by later candidates (see _collect), so it counts as overflow."""
    return m if m < cap else m + 1


@_inline
def _density_i(pos, i, cnt, nl, box, params, rho, near, scatter):
    """Kernel sums over i's listed neighbours; with scatter (half lists) each pair's share
    is also added to j."""
    xi, yi, zi = _xyz(pos, i)
    invH = params[P_INV_H]
    s = 0.0
    d1 = 0.0
    d2 = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * invH
        if not CONTINUITY:
            w = W_F(q)
            s += w
            if scatter:
                rho[j] += w
        if NEAR:
            u = 1.0 - q
            u2 = u * u
            d1 += u2
            d2 += u2 * u
            if scatter:
                near[0, j] += u2
                near[1, j] += u2 * u
    if not CONTINUITY:
        rho[i] += s
    if NEAR:
        near[0, i] += d1
        near[1, i] += d2


@_par
def density_half(pos, cell_start, dims, per, box, groups, params, rho, near, nl, cnt):
    """Summation density and half neighbour lists: each pair once, listed at the particle
    that visits it; even slabs then odd slabs in parallel, thread g taking the slabs
    groups[phase, g] .. groups[phase, g + 1] of that parity. Returns the longest list
    (the caller grows nl and repeats if it exceeds nl's capacity)."""
    H2 = params[P_H2]
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    cap = nl.shape[1]
    if not CONTINUITY:
        rho[:] = 0.0
    if NEAR:
        near[:] = 0.0
    spans = np.empty((nthreads, MAX_HALF_SPANS, 2), dtype=np.int64)
    longest = np.zeros(nthreads, dtype=np.int64)
    for phase in range(2):
        for g in nb.prange(nthreads):
            sp = spans[g]
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for c in range(c0, c0 + per_slab):
                    ix, iy, iz = _cell_xyz(c, nx, ny)
                    ns = half_spans(cell_start, c, ix, iy, iz, dims, per, sp)
                    e0 = own_span_end(cell_start, c, ix, nx)
                    for i in range(cell_start[c], cell_start[c + 1]):
                        xi, yi, zi = _xyz(pos, i)
                        m = _collect(pos, xi, yi, zi, i + 1, e0, box, H2, nl, i, 0, cap)
                        for q in range(ns):
                            m = _collect(pos, xi, yi, zi, sp[q, 0], sp[q, 1], box, H2, nl, i,
                                         m, cap)
                        longest[g] = max(longest[g], _reported(m, cap))
                        cnt[i] = min(m, cap)
                        _density_i(pos, i, cnt, nl, box, params, rho, near, True)
    if not CONTINUITY:
        w0 = W_F(0.0)  # the self term
        wm = params[P_WNORM] * params[P_MASS]
        for i in nb.prange(rho.size):
            rho[i] = (rho[i] + w0) * wm
    return longest.max()


@_par
def density_full(pos, cell_start, dims, per, box, groups, params, rho, near, nl, cnt):
    """Summation density and full neighbour lists, gathered: thread g takes the cells
    groups[g] .. groups[g + 1] and writes only their particles."""
    H2 = params[P_H2]
    nx = dims[0]
    ny = dims[1]
    nthreads = groups.size - 1
    cap = nl.shape[1]
    spans = np.empty((nthreads, MAX_FULL_SPANS, 2), dtype=np.int64)
    longest = np.zeros(nthreads, dtype=np.int64)
    for g in nb.prange(nthreads):
        sp = spans[g]
        for c in range(groups[g], groups[g + 1]):
            ix, iy, iz = _cell_xyz(c, nx, ny)
            ns = full_spans(cell_start, ix, iy, iz, dims, per, sp)
            for i in range(cell_start[c], cell_start[c + 1]):
                xi, yi, zi = _xyz(pos, i)
                m = 0
                for q in range(ns):
                    # Split the span around i itself: the list holds neighbours only.
                    a = sp[q, 0]
                    b = sp[q, 1]
                    if a <= i < b:
                        m = _collect(pos, xi, yi, zi, a, i, box, H2, nl, i, m, cap)
                        m = _collect(pos, xi, yi, zi, i + 1, b, box, H2, nl, i, m, cap)
                    else:
                        m = _collect(pos, xi, yi, zi, a, b, box, H2, nl, i, m, cap)
                longest[g] = max(longest[g], _reported(m, cap))
                cnt[i] = min(m, cap)
                if not CONTINUITY:
                    rho[i] = 0.0
                if NEAR:
                    near[0, i] = 0.0
                    near[1, i] = 0.0
                _density_i(pos, i, cnt, nl, box, params, rho, near, False)
    if not CONTINUITY:
        w0 = W_F(0.0)  # the self term
        wm = params[P_WNORM] * params[P_MASS]
        for i in nb.prange(rho.size):
            rho[i] = (rho[i] + w0) * wm
    return longest.max()
