"""Summation density and the neighbour lists: the density pass's per-particle parts (its
drivers, which visit the grid, are generated: sphcli/physics/drivers.py).

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.terms.base import (
    CONTINUITY,
    NEAR,
    W_F,
    _inline,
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
    invH = params.inv_h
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


@_inline
def _list_half(pos, i, e0, sp, ns, box, H2, nl, cap):
    """i's half list: the later particles of its own cell (up to e0, the end of its own
    span) and the ns spans sp of the half stencil. Returns the count (see _reported)."""
    xi, yi, zi = _xyz(pos, i)
    m = _collect(pos, xi, yi, zi, i + 1, e0, box, H2, nl, i, 0, cap)
    for q in range(ns):
        m = _collect(pos, xi, yi, zi, sp[q, 0], sp[q, 1], box, H2, nl, i, m, cap)
    return m


@_inline
def _list_full(pos, i, sp, ns, box, H2, nl, cap):
    """i's full list: every particle of the ns spans sp of the full stencil but i."""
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
    return m


@_inline
def _density_end(rho, w0, wm, i):
    """The self term w0 = f(0) and the mass: rho_i = wm (f(0) + sum_j f(q_ij)), with
    wm = w_norm m."""
    rho[i] = (rho[i] + w0) * wm
