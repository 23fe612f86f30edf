"""Density diffusion (delta-SPH) in the continuity equation, registered by form.

Molteni & Colagrossi (2009) add to continuity's d rho_i/dt the diffusive term

    D_i = delta h c0 sum_j psi_ij . grad_i W_ij V_j,
    psi_ij = 2 (rho_j - rho_i) (x_j - x_i) / |x_ij|^2,  V_j = m_j / rho_j,

which damps the high-frequency density (and so pressure) noise of weakly compressible SPH.
With grad_i W_ij = gw x_ij (gw < 0), psi_ij . grad_i W_ij = -2 (rho_j - rho_i) gw: a
discrete Laplacian of the density, summed pair by pair, each pair's share on j the
opposite of its share on i with V_i in place of V_j, so that sum_i V_i D_i = 0.

Under gravity a fluid at rest is not of uniform density: rho grows with depth, and where
the kernel is cut off (the free surface, a wall whose particles take no part) the term
reads that gradient as noise and diffuses it: the known drift of the unmodified form
near the floor. Fourtakas et al. (2019, Computers & Fluids 190: 209-222; DualSPHysics'
"DDT type 2") subtract the hydrostatic density difference of the pair,

    rho_j - rho_i  ->  (rho_j - rho_i) - rho^H_ji,
    rho^H_ji = rho(p_b + Delta p_ji) - rho0,   Delta p_ji = rho0 g . (x_j - x_i),

rho(p) the inverse of the equation of state (p_b its background pressure):
rho0 [(1 + rho0 |g| (z_i - z_j) / B)^(1/gamma) - 1] for Tait, z against gravity, which is
Fourtakas's expression (the pressure at rest grows along g: p_j - p_i = rho0 g . (x_j - x_i)
when j lies deeper than i, and the density with it). sphcli takes the odd part of it,
rho^H_ji = (rho(p_b + Delta p_ji) - rho(p_b - Delta p_ji)) / 2: the same to first order
in Delta p / B (the even part is (1 - 1/gamma) Delta p / (2 B) of the correction: 0.2 %
in cases/hydrostatic_2d.toml, where Delta p / B <= gamma |g| H / c0^2 = 0.005), and
rho^H_ij = -rho^H_ji exactly, so the corrected term keeps sum_i V_i D_i = 0 and each pair
is evaluated alike from both ends (the half and the full neighbour search agree). With the
linear equation of state it is the exact hydrostatic difference, and the correction makes
the term vanish at hydrostatic rest exactly.

The term acts between fluid particles only (see sphcli/physics/terms/divergence.py).

The compiled passes are built for one form: the template's ``DIFFUSION`` is bound to one
of the constants below, so the others' branches are dead code.
"""
from __future__ import annotations

from dataclasses import dataclass

# The forms' names in the compiled template (distinct constants; their values mean nothing).
NO_DIFFUSION, MOLTENI, FOURTAKAS = range(3)


@dataclass(frozen=True)
class DiffusionForm:
    name: str
    constant: str  # its name in the template, e.g. "FOURTAKAS"
    doc: str


DIFFUSION_FORMS = {
    f.name: f
    for f in (
        DiffusionForm("fourtakas", "FOURTAKAS",
                      "Molteni & Colagrossi's term less the pair's hydrostatic density "
                      "difference (Fourtakas et al. 2019): zero for a fluid at rest"),
        DiffusionForm("molteni", "MOLTENI",
                      "Molteni & Colagrossi (2009), uncorrected: drifts near the floor of a "
                      "fluid at rest under gravity"),
    )
}

# The constant of the passes compiled without the term.
NONE_CONSTANT = "NO_DIFFUSION"
