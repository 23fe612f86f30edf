"""What the compiled passes share with Python: the named parameters of the passes and of
the equation of state (built by sphcli.model), and the rows of the per-particle aux array
(filled by eos_pass).

The parameters are NamedTuples of floats: numba passes them by value and resolves each
field at compile time (``params.mass`` costs what ``params[0]`` did), and a test or a
caller can build one by name (``PassParams.make(mass=1.0, inv_h=2.0)``) instead of by
position. The aux rows stay plain integers, imported by the template, so numba freezes
them as constants."""
from __future__ import annotations

from typing import NamedTuple


class PassParams(NamedTuple):
    """The numbers every pair pass may read (all float64; unused ones 0)."""

    mass: float = 0.0  # particle mass m
    inv_h: float = 0.0  # 1 / H, H the kernel support radius
    h2: float = 0.0  # H^2 (the neighbour cut-off, squared)
    w_norm: float = 0.0  # density kernel normalisation: W(r) = w_norm f(r / H)
    g_norm: float = 0.0  # gradient kernel: grad W = g_norm f'(q) x, sigma / H^(d+2)
    alpha_c0_h: float = 0.0  # Monaghan's alpha c0 h
    eta2: float = 0.0  # 0.01 h^2, the singularity guard of the viscous terms
    nu2: float = 0.0  # 2 nu, laminar viscosity
    nu_d: float = 0.0  # PSE damping rate
    k_near: float = 0.0  # near-pressure stiffness
    k_nn: float = 0.0  # near-near stiffness
    d0: float = 0.0  # rest near-density
    rho_amb: float = 0.0  # ambient density of buoyancy
    gain: float = 0.0  # radial averaging gain
    p_b: float = 0.0  # transport velocity background pressure
    diffusion: float = 0.0  # 2 delta h c0: density diffusion (the 2 is psi_ij's)

    @classmethod
    def make(cls, **fields: float) -> PassParams:
        """Named fields as float64 (the others 0): one numba type whatever the caller
        passes (an int would otherwise compile a second specialisation)."""
        return cls(**{k: float(v) for k, v in fields.items()})


class EOSParams(NamedTuple):
    """An equation of state's numbers (sphcli.physics.eos)."""

    rho0: float  # reference density
    stiffness: float  # B = rho0 c0^2 / gamma (Tait), c0^2 (linear)
    gamma: float  # Tait's exponent
    clamp: float  # 1: negative pressures are set to 0 (a float: one numba type)
    background: float  # added to every pressure


# Rows of the per-particle aux array filled by eos_pass.
AUX_PR2, AUX_P, AUX_INV_RHO, AUX_PNEAR, AUX_PNN, AUX_DRHO = range(6)
N_AUX = 6
