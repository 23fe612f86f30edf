"""Pressure and the per-particle factors of the pair terms (the eos pass).

A term of the compiled passes (see sphcli/physics/terms/__init__.py): the text below the
marker goes into the generated module; the imports above it name what it uses.
"""
import numba as nb

from sphcli.physics.layout import (
    AUX_INV_RHO,
    AUX_P,
    AUX_PNEAR,
    AUX_PNN,
    AUX_PR2,
)
from sphcli.physics.terms.base import EOS, NEAR, _par


# --- term ---
# ---- equation of state ---------------------------------------------------------------------
@_par
def eos_pass(rho, near, eos_params, params, aux):
    """Pressure from the equation of state and the per-particle factors of the pair terms;
    near-pressure P_i = k (D_i - D_0), P_near_i = k_near D_near_i (Clavet et al. 2005)."""
    for i in nb.prange(rho.size):
        r = rho[i]
        p = EOS(r, eos_params)
        inv = 1.0 / r
        aux[AUX_P, i] = p
        aux[AUX_INV_RHO, i] = inv
        aux[AUX_PR2, i] = p * inv * inv
        if NEAR:
            aux[AUX_PNEAR, i] = params.k_near * (near[0, i] - params.d0)
            aux[AUX_PNN, i] = params.k_nn * near[1, i]
