"""Continuity density (Monaghan 1992): d rho/dt.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.terms.base import DIM, G_F, _inline, _sep, _xyz


# --- term ---
# ---- continuity density (Monaghan 1992) ------------------------------------------------------
@_inline
def _divergence_i(pos, vel, i, cnt, nl, box, params, drho, scatter):
    """d rho_i / dt = sum_j m v_ij . grad_i W_ij; each pair adds the same to j."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    s = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        xv = dx * (ui - vel[0, j]) + dy * (vi - vel[1, j])
        if DIM == 3:
            xv += dz * (wi - vel[2, j])
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h
        d = params.mass * params.g_norm * G_F(q) * xv
        s += d
        if scatter:
            drho[j] += d
    drho[i] += s
