"""Density estimates (spec section 2).

  mass        rho_i = sum_j m_j W_ij (default)
  number      n_i = sum_j W_ij, rho_i = m_i n_i (the article's form)
  continuity  d rho_i / dt = sum_j m_j v_ij . grad_i W_ij, integrated from rho0
              (Monaghan 1992; beyond the spec's summations, for strongly strained flows)
sphcli's particles all have the mass rho0 dx^d (calibrated to the lattice), so mass and
number density are the same to round-off here; they differ once particles of different
masses meet. Both are summations: particles at a free surface or a wall read a low
density, and a strongly strained lattice reads a high one (a lattice stretched 2:1 at
constant area sums 9-15 % above its rest value at H = 2.6 dx, measured), which is why the
Taylor-Green vortex needs the continuity form.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DensityForm:
    name: str
    doc: str
    continuity: bool = False  # density is integrated state rather than a sum


DENSITY_FORMS = {
    d.name: d
    for d in (
        DensityForm("mass", "rho_i = sum_j m_j W_ij"),
        DensityForm("number", "n_i = sum_j W_ij, rho_i = m_i n_i"),
        DensityForm("continuity", "d rho_i/dt = sum_j m_j v_ij . grad W_ij", True),
    )
}
