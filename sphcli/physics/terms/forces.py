"""Pair accelerations: pressure gradient forms, viscosities, near-pressure, body force.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.layout import (
    AUX_INV_RHO,
    AUX_P,
    AUX_PNEAR,
    AUX_PNN,
    AUX_PR2,
)
from sphcli.physics.pressure import DIFFERENCE, SYMMETRIC
from sphcli.physics.terms.base import (
    BUOYANCY,
    DIM,
    G_F,
    GRADIENT,
    LAMINAR,
    MONAGHAN,
    NEAR,
    PSE,
    W_F,
    _inline,
    _sep,
    _xyz,
)


# --- term ---
# ---- forces --------------------------------------------------------------------------------
@_inline
def _pair_coeffs(r2, xv, aux, i, j, params):
    """(a_i, a_j, b, gw): the pair's acceleration is a_i x_ij + b v_ij on i and
    -(a_j x_ij + b v_ij) on j; grad_i W_ij = gw x_ij."""
    m = params.mass
    r = np.sqrt(r2)
    q = r * params.inv_h
    gw = params.g_norm * G_F(q)  # grad_i W_ij = gw x_ij
    # Pressure gradient (spec 3): -(1/rho_i) grad p_i.
    if GRADIENT == SYMMETRIC:  # equal and opposite
        ai = -m * (aux[AUX_PR2, i] + aux[AUX_PR2, j]) * gw
        aj = ai
    elif GRADIENT == DIFFERENCE:  # grad p_i = (1/rho_i) sum m (p_j - p_i) grad W
        dp = aux[AUX_P, j] - aux[AUX_P, i]
        ai = -m * dp * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, i] * gw
        aj = m * dp * aux[AUX_INV_RHO, j] * aux[AUX_INV_RHO, j] * gw
    else:  # CANONICAL: grad p_i = sum (m / rho_j) p_j grad W
        f = -m * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, j] * gw
        ai = f * aux[AUX_P, j]
        aj = f * aux[AUX_P, i]
    b = 0.0
    inv_rho_bar = 2.0 * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, j] / (
        aux[AUX_INV_RHO, i] + aux[AUX_INV_RHO, j])
    if MONAGHAN or LAMINAR:
        inv_r2e = 1.0 / (r2 + params.eta2)
    if MONAGHAN:
        # Pi_ij = -alpha c0 mu_ij / rho_bar, mu_ij = h v.x / (r^2 + eta^2), approaching only
        xn = xv if xv < 0.0 else 0.0
        v = m * params.alpha_c0_h * xn * inv_r2e * inv_rho_bar * gw
        ai += v
        aj += v
    if LAMINAR:
        # Morris et al. (1997): m 2 nu (x . grad W) / (rho_bar (r^2 + eta^2)) v_ij
        b += m * params.nu2 * gw * r2 * inv_rho_bar * inv_r2e
    if PSE:
        # Shear diffusion: nu_d (m / rho) (v_j - v_i) W_ij, rho the pair mean (symmetric)
        b -= params.nu_d * m * params.w_norm * W_F(q) * inv_rho_bar
    if NEAR:
        u = 1.0 - q if q < 1.0 else 0.0
        mag = 0.5 * ((aux[AUX_PNEAR, i] + aux[AUX_PNEAR, j]) * u
                     + (aux[AUX_PNN, i] + aux[AUX_PNN, j]) * u * u)
        c = mag / r if r2 > 0.0 else 0.0
        ai += c
        aj += c
    return ai, aj, b, gw


@_inline
def _body_force(acc, i, gravity, aux, params):
    """Gravity, with buoyancy against an ambient density: g (rho - rho_amb) / rho."""
    f = 1.0
    if BUOYANCY:
        f = 1.0 - params.rho_amb * aux[AUX_INV_RHO, i]
    for k in range(DIM):
        acc[k, i] = gravity[k] * f


@_inline
def _forces_i(pos, vel, aux, i, cnt, nl, box, params, acc, scatter):
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    ax = 0.0
    ay = 0.0
    az = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        du = ui - vel[0, j]
        dv = vi - vel[1, j]
        dw = (wi - vel[2, j]) if DIM == 3 else 0.0
        r2 = dx * dx + dy * dy + dz * dz
        xv = dx * du + dy * dv + dz * dw
        ai, aj, b, gw = _pair_coeffs(r2, xv, aux, i, j, params)
        ax += ai * dx + b * du
        ay += ai * dy + b * dv
        if scatter:
            acc[0, j] -= aj * dx + b * du
            acc[1, j] -= aj * dy + b * dv
        if DIM == 3:
            az += ai * dz + b * dw
            if scatter:
                acc[2, j] -= aj * dz + b * dw
    acc[0, i] += ax
    acc[1, i] += ay
    if DIM == 3:
        acc[2, i] += az
