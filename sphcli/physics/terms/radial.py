"""Radial-velocity averaging, the article's viscosity (a velocity change, not a force).

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.terms.base import DIM, _inline, _sep, _xyz


# --- term ---
# ---- radial-velocity averaging (the article's viscosity) -------------------------------------
@_inline
def _radial_i(pos, vel, i, cnt, nl, box, params, dvel, scatter):
    """For each approaching pair, move both radial velocities toward their mean by
    gain (1 - r/H): dv_i = -gain (1 - q) (v_ij . x_ij) x_ij / (2 r^2), dv_j = -dv_i."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    gain = params.gain
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        r2 = dx * dx + dy * dy + dz * dz
        xv = dx * (ui - vel[0, j]) + dy * (vi - vel[1, j])
        if DIM == 3:
            xv += dz * (wi - vel[2, j])
        q = np.sqrt(r2) * params.inv_h
        c = -0.5 * gain * (1.0 - q) * xv / r2 if (xv < 0.0 and r2 > 0.0) else 0.0
        dvel[0, i] += c * dx
        dvel[1, i] += c * dy
        if scatter:
            dvel[0, j] -= c * dx
            dvel[1, j] -= c * dy
        if DIM == 3:
            dvel[2, i] += c * dz
            if scatter:
                dvel[2, j] -= c * dz
