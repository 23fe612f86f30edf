"""Gradient forms for the pressure term (spec section 3, the article's Table 2).

The pair loop is compiled for one form: the template's ``GRADIENT`` is bound to one of the
names below (``SYMMETRIC`` ...), integer constants that numba freezes, so the other forms'
branches are dead code:
  canonical   grad p_i = sum_j (m_j / rho_j) p_j grad_i W_ij
  difference  grad p_i = (1 / rho_i) sum_j m_j (p_j - p_i) grad_i W_ij
  symmetric   grad p_i = rho_i sum_j m_j (p_i / rho_i^2 + p_j / rho_j^2) grad_i W_ij
Only the symmetric form gives equal and opposite pair forces and so conserves linear
momentum; the difference form gives exactly zero for a constant pressure, the canonical
form does not (its error is p times the gradient of the kernel sum, large at free surfaces).
"""
from __future__ import annotations

from dataclasses import dataclass

# The forms' names in the compiled template (distinct constants; their values mean nothing).
SYMMETRIC, DIFFERENCE, CANONICAL = range(3)


@dataclass(frozen=True)
class GradientForm:
    name: str
    constant: str  # its name in the template, e.g. "SYMMETRIC"
    doc: str
    conserves_momentum: bool


GRADIENT_FORMS = {
    g.name: g
    for g in (
        GradientForm("symmetric", "SYMMETRIC",
                     "rho_i sum m (p_i/rho_i^2 + p_j/rho_j^2) grad W", True),
        GradientForm("difference", "DIFFERENCE", "(1/rho_i) sum m (p_j - p_i) grad W", False),
        GradientForm("canonical", "CANONICAL", "sum (m/rho_j) p_j grad W", False),
    )
}
