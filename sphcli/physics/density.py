"""Density estimates (spec section 2).

  mass    rho_i = sum_j m_j W_ij (default)
  number  n_i = sum_j W_ij, rho_i = m_i n_i (the article's form)
sphcli's particles all have the mass rho0 dx^d (calibrated to the lattice), so the two
are the same to round-off here; they differ once particles of different masses meet.
Both are summations: particles at a free surface or a wall read a low density.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DensityForm:
    name: str
    doc: str


DENSITY_FORMS = {
    d.name: d
    for d in (
        DensityForm("mass", "rho_i = sum_j m_j W_ij"),
        DensityForm("number", "n_i = sum_j W_ij, rho_i = m_i n_i"),
    )
}
