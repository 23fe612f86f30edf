"""Transport velocity (Adami, Hu & Adams 2013): background push and correction.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.layout import AUX_INV_RHO
from sphcli.physics.terms.base import DIM, G_F, _inline, _sep, _xyz


# --- term ---
# ---- transport velocity (Adami, Hu & Adams 2013) ---------------------------------------------
@_inline
def _transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, scatter):
    """Two sums over the pair gradients grad_i W_ij = gw x_ij, in the symmetric form:
    accb, the background pressure's push -p_b sum m (1/rho_i^2 + 1/rho_j^2) grad W, which
    makes the transport velocity v + dvt carry particles towards an even spread; and on
    acc the correction for moving with it, (1/rho) div A, A = rho v (x) dvt, as
    sum m (A_i/rho_i^2 + A_j/rho_j^2) . grad W, where (A . grad W) = rho v (dvt . grad W)."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    ti, si, ri = _xyz(dvt, i)
    m = params.mass
    pb = params.p_b
    inv_i = aux[AUX_INV_RHO, i]
    bx = 0.0
    by = 0.0
    bz = 0.0
    ax = 0.0
    ay = 0.0
    az = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h
        gw = params.g_norm * G_F(q)
        inv_j = aux[AUX_INV_RHO, j]
        cb = -pb * m * (inv_i * inv_i + inv_j * inv_j) * gw
        # (dvt . x_ij) / rho for both ends
        di = (ti * dx + si * dy) * inv_i
        dj = (dvt[0, j] * dx + dvt[1, j] * dy) * inv_j
        if DIM == 3:
            di += ri * dz * inv_i
            dj += dvt[2, j] * dz * inv_j
        di *= m * gw
        dj *= m * gw
        fx = ui * di + vel[0, j] * dj
        fy = vi * di + vel[1, j] * dj
        bx += cb * dx
        by += cb * dy
        ax += fx
        ay += fy
        if scatter:
            accb[0, j] -= cb * dx
            accb[1, j] -= cb * dy
            acc[0, j] -= fx
            acc[1, j] -= fy
        if DIM == 3:
            fz = wi * di + vel[2, j] * dj
            bz += cb * dz
            az += fz
            if scatter:
                accb[2, j] -= cb * dz
                acc[2, j] -= fz
    accb[0, i] += bx
    accb[1, i] += by
    acc[0, i] += ax
    acc[1, i] += ay
    if DIM == 3:
        accb[2, i] += bz
        acc[2, i] += az
