"""Surface tension, the continuum surface force (sphcli.physics.capillary).

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses. The colour
gradient n_i = sum_j V_j grad_i W_ij comes first, from the shift pass's body
(_concentration_gradient_i, the same sum); this pass then sums the curvature and sets
the acceleration sigma kappa n / rho, which the caller adds to the others after removing
its net force (sphcli.passes).
"""
import numba as nb
import numpy as np

from sphcli.physics.layout import AUX_INV_RHO
from sphcli.physics.terms.base import DIM, G_F, W_F, _inline, _sep, _xyz


# --- term ---
# ---- surface tension, csf: f = sigma kappa n, kappa = -div(n / |n|) (Morris 2000) ------------
@_inline
def _unit_normal(normal, kind, i, eps):
    """(n_hat, reliable): n / |n| where |n| > eps at a fluid particle (Morris 2000's
    filter: deeper in the liquid n is noise), else zero."""
    nx, ny, nz = _xyz(normal, i)
    s = np.sqrt(nx * nx + ny * ny + nz * nz)
    ok = 1.0 if (kind[i] == 0 and s > eps) else 0.0
    inv = ok / s if s > 0.0 else 0.0
    return nx * inv, ny * inv, nz * inv, ok


@_inline
def _curvature_i(pos, normal, kind, aux, i, cnt, nl, box, params, eps, kap, shep, scatter):
    """The sums of kappa_i = -sum_j V_j (n_hat_j - n_hat_i) . grad_i W_ij / sum_j V_j W_ij
    over the pairs whose normals are both reliable (Morris 2000, with his normalisation for
    the truncated support)."""
    xi, yi, zi = _xyz(pos, i)
    ex, ey, ez, oi = _unit_normal(normal, kind, i, eps)
    m = params.mass
    vi = m * aux[AUX_INV_RHO, i]
    ks = 0.0
    ss = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h
        fx, fy, fz, oj = _unit_normal(normal, kind, j, eps)
        both = oi * oj
        d = ((fx - ex) * dx + (fy - ey) * dy + (fz - ez) * dz) * params.g_norm * G_F(q) * both
        w = params.w_norm * W_F(q) * both
        vj = m * aux[AUX_INV_RHO, j]
        ks += vj * d
        ss += vj * w
        if scatter:
            kap[j] += vi * d
            shep[j] += vi * w
    kap[i] += ks
    shep[i] += ss


@_inline
def _capillary_force(fst, normal, kind, aux, kap, shep, coeff, eps, params, w0, i):
    """fst_i = coeff kappa_i n_i / rho_i (coeff: sigma times the lattice normalisation),
    an acceleration; zero where the normal is not reliable."""
    ex, ey, ez, oi = _unit_normal(normal, kind, i, eps)
    sh = shep[i] + params.mass * aux[AUX_INV_RHO, i] * w0 * oi
    kappa = -kap[i] / sh if (oi > 0.0 and sh > 0.0) else 0.0
    c = coeff * kappa * aux[AUX_INV_RHO, i]
    for k in range(DIM):
        fst[k, i] = c * normal[k, i]


# Serial, in a fixed order: the result does not depend on the number of threads.
@nb.njit(cache=True, fastmath=False, error_model="numpy")
def remove_net(fst, normal, acc):
    """acc += fst less its net force, taken off the particles that carry a force (fst != 0)
    in proportion to |n| (equal masses: the net force is m sum fst). The per-particle force
    is not pairwise equal and opposite; its sum over a closed surface, zero in the
    continuum, is not zero in the sums."""
    dim, n = fst.shape
    net = np.zeros(dim)
    wsum = 0.0
    for i in range(n):
        carries = False
        s = 0.0
        for k in range(dim):
            net[k] += fst[k, i]
            carries = carries or fst[k, i] != 0.0
            s += normal[k, i] * normal[k, i]
        if carries:
            wsum += np.sqrt(s)
    scale = 1.0 / wsum if wsum > 0.0 else 0.0
    for i in range(n):
        carries = False
        s = 0.0
        for k in range(dim):
            carries = carries or fst[k, i] != 0.0
            s += normal[k, i] * normal[k, i]
        if carries:
            w = np.sqrt(s) * scale
            for k in range(dim):
                acc[k, i] += fst[k, i] - net[k] * w
