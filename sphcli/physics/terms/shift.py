"""Particle shifting (Skillen et al. 2013): the concentration gradient.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.layout import AUX_INV_RHO
from sphcli.physics.terms.base import DIM, G_F, _inline, _sep, _xyz


# --- term ---
# ---- particle shifting (Skillen et al. 2013), for confined flows ------------------------------
@_inline
def _concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, scatter):
    """grad C_i = sum_j (m / rho_j) grad_i W_ij, the gradient of the particle concentration:
    it points to where particles are crowded, so shifting along -grad C evens them out."""
    xi, yi, zi = _xyz(pos, i)
    m = params.mass
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h
        gw = params.g_norm * G_F(q)
        ci = m * aux[AUX_INV_RHO, j] * gw
        grad[0, i] += ci * dx
        grad[1, i] += ci * dy
        if DIM == 3:
            grad[2, i] += ci * dz
        if scatter:
            cj = m * aux[AUX_INV_RHO, i] * gw  # grad_j W_ji = -gw x_ij
            grad[0, j] -= cj * dx
            grad[1, j] -= cj * dy
            if DIM == 3:
                grad[2, j] -= cj * dz
