"""Walls of boundary particles (Adami, Hu & Adams 2012): their velocity and pressure.

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numpy as np

from sphcli.physics.layout import AUX_INV_RHO, AUX_P, AUX_PR2
from sphcli.physics.terms.base import DIM, W_F, _inline, _sep, _xyz


# --- term ---
# ---- walls of boundary particles (Adami, Hu & Adams 2012) ------------------------------------
@_inline
def _wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params, vsum, psum, wsum,
                 scatter):
    """Kernel-weighted sums over the fluid neighbours of boundary particles: velocity, and
    pressure extrapolated hydrostatically to the wall particle, p_f + rho_f g . (x_w - x_f)."""
    xi, yi, zi = _xyz(pos, i)
    for t in range(cnt[i]):
        j = nl[i, t]
        if kind[i] == kind[j]:
            continue
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        w = W_F(np.sqrt(dx * dx + dy * dy + dz * dz) * params.inv_h)
        gr = gravity[0] * dx + gravity[1] * dy  # g . (x_i - x_j)
        if DIM == 3:
            gr += gravity[2] * dz
        if kind[i] != 0:  # i wall, j fluid: r_wf = x_i - x_j
            wsum[i] += w
            psum[i] += w * (aux[AUX_P, j] + rho[j] * gr)
            for k in range(DIM):
                vsum[k, i] += w * vel[k, j]
        elif scatter:  # i fluid, j wall: r_wf = x_j - x_i
            wsum[j] += w
            psum[j] += w * (aux[AUX_P, i] - rho[i] * gr)
            for k in range(DIM):
                vsum[k, j] += w * vel[k, i]


@_inline
def _wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, normals, vv, i):
    """What a particle shows the fluid: its own velocity if fluid; for a wall particle next
    to fluid, a ghost velocity, and the pressure of the fluid extrapolated to it, which
    holds the fluid up without the summation deficit of the outer wall layers.

    The density a wall particle shows with that pressure is rho0, the rest density of its
    lattice (the mass is calibrated so that m / rho0 is a lattice site's volume): in the
    pair terms m p_j / rho_j^2 and m / rho_j, m / rho_j is the wall particle's volume, and
    the wall's lattice never compresses. Where the fluid next to it is compressed by a
    factor 1 + e (number density and density alike), the wall's fewer particles per volume
    then push by (1 / rho_i^2 + 1 / rho0^2) ~ (1 + e) 2 / rho_i^2 each, as the fluid they
    stand in for would; with the density of the extrapolated pressure (rho_j ~ rho_i) they
    would push e too little, a force e p / (rho dx) towards the wall that grows with the
    absolute pressure (at rest at the floor of a tank with c0 = 10 sqrt(g H), e = 1 %:
    0.35 g on the first layer of fluid, measured; docs/physics.md).

    No slip (normals[:, i] = 0): the ghost velocity 2 v_wall - <v_fluid>, which puts the
    no-slip condition on the wall surface rather than half a spacing inside it.
    Free slip (normals[:, i] = n, the unit wall normal into the fluid): the ghost keeps the
    fluid's tangential velocity <v_fluid> and mirrors its normal velocity relative to the
    wall, v_g = <v_f> - 2 ((<v_f> - v_wall) . n) n. A fluid particle moving with its
    neighbours then differs from the ghost by a normal velocity only: the viscous terms
    (Monaghan's, which acts on v_ij . x_ij < 0, and the laminar one, along v_ij) damp its
    approach to the wall as with no slip, but exert no shear on its motion along the wall
    (the slip condition du_t/dn = 0); the pressure, untouched, holds the fluid as before."""
    wall = kind[i] != 0 and wsum[i] > 0.0
    if wall:
        vn = 0.0
        nn = 0.0
        for k in range(DIM):
            vn += (vsum[k, i] / wsum[i] - vel[k, i]) * normals[k, i]
            nn += normals[k, i] * normals[k, i]
        for k in range(DIM):
            vf = vsum[k, i] / wsum[i]
            vv[k, i] = vf - 2.0 * vn * normals[k, i] if nn > 0.0 else 2.0 * vel[k, i] - vf
        p = psum[i] / wsum[i]
        inv = 1.0 / eos_params.rho0
        aux[AUX_P, i] = p
        aux[AUX_INV_RHO, i] = inv
        aux[AUX_PR2, i] = p * inv * inv
    else:
        for k in range(DIM):
            vv[k, i] = vel[k, i]
