"""Continuity density (Monaghan 1992): d rho/dt, with density diffusion (delta-SPH).

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.diffusion import FOURTAKAS, NO_DIFFUSION
from sphcli.physics.terms.base import DIFFUSION, DIM, EOS_ODD, G_F, _inline, _sep, _xyz


# --- term ---
# ---- continuity density (Monaghan 1992), density diffusion (sphcli.physics.diffusion) -------
@_inline
def _hydrostatic_drho(dx, dy, dz, gravity, eos_params):
    """rho^H_ji, the density difference rho_j - rho_i of a fluid at rest (Fourtakas et al.
    2019), in its odd part: (rho(p_b + dp) - rho(p_b - dp)) / 2 with dp = rho0 g . (x_j - x_i)
    = -rho0 g . x_ij, rho(p) the inverse equation of state (see sphcli.physics.diffusion):
    EOS_ODD, its odd part as a series (sphcli.physics.eos), two pows a pair fewer."""
    gx = gravity[0] * dx + gravity[1] * dy
    if DIM == 3:
        gx += gravity[2] * dz
    return EOS_ODD(-eos_params.rho0 * gx, eos_params)


@_inline
def _divergence_i(pos, vel, rho, kind, gravity, eos_params, i, cnt, nl, box, params, drho,
                  scatter):
    """d rho_i / dt = sum_j m v_ij . grad_i W_ij; each pair adds the same to j.

    With DIFFUSION, plus Molteni & Colagrossi's D_i = sum_j 2 delta h c0 (rho_j - rho_i
    [- rho^H_ji]) (-gw) m / rho_j, grad_i W_ij = gw x_ij, over fluid neighbours j of a fluid
    particle i; the pair's share on j is the opposite with m / rho_i. Boundary particles
    take no part (a wall shows the fluid the pressure and density the wall pass extrapolates
    from the fluid itself, so a flux to it would only feed the fluid's own field back; left
    out, no density diffuses through the wall, as no mass flows through it), nor do the
    particles of bodies, which are boundary particles too."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    rho_i = rho[i]
    fluid_i = kind[i] == 0
    s = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        xv = dx * (ui - vel[0, j]) + dy * (vi - vel[1, j])
        if DIM == 3:
            xv += dz * (wi - vel[2, j])
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h
        mgw = params.mass * params.g_norm * G_F(q)  # m gw
        d = mgw * xv
        s += d
        if scatter:
            drho[j] += d
        if DIFFUSION != NO_DIFFUSION:
            dr = rho[j] - rho_i
            if DIFFUSION == FOURTAKAS:
                dr -= _hydrostatic_drho(dx, dy, dz, gravity, eos_params)
            # 2 delta h c0 (rho_j - rho_i) (-m gw), fluid pairs only (branch-free select)
            f = -params.diffusion * mgw * dr if (fluid_i and kind[j] == 0) else 0.0
            s += f / rho[j]
            if scatter:
                drho[j] -= f / rho_i
    drho[i] += s
