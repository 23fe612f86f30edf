"""Surface tension models (a registry) and the numbers they derive at setup.

One model so far, ``css``: the continuum surface force of Brackbill, Kothe & Zemach (1992),
f = sigma kappa n delta_s, written as the divergence of the capillary stress (the
"continuum surface stress" of Lafaurie et al. 1994; in SPH, Hu & Adams 2006):

    f = div T,   T = sigma (|n| I - n n^T / |n|),   n = grad c,

c the colour field (1 in the liquid). For a constant sigma, div T = sigma kappa n delta_s
with kappa = -div(n / |n|): the curvature comes out of the divergence of the tangential
stress, without a second derivative of the normals (the noisiest quantity of CSF in SPH).
In the particle form (sphcli/physics/terms/surface_tension.py)

    n_i = sum_j V_j grad_i W_ij   (the colour deficit of the free surface),
    a_i = sum_j m (T_i + T_j) . grad_i W_ij / (rho_i rho_j),

which is antisymmetric in i and j, so the linear momentum is conserved exactly.

Calibration (``css_normalisation``). With the liquid alone (a free surface, no particles
outside), n_i integrates across the surface to about 1/2 instead of 1 (c falls from 1 to
1/2 within the liquid, the other half of the fall lying where there are no particles), and
the divergence of T at the surface particles sees a truncated support: its tangential
moment M_tt = sum_j V_j x_t^2 (-dW/dr / r) is below 1 there. The force on a surface of
curvature kappa is then sigma kappa times sum_k |n_k| M_tt,k dz, summed across the layers
of the surface. That sum is computed once, on the case's own lattice (kernel, H / dx,
particle volume) under a flat free surface, and sigma is divided by it: the Laplace jump
of a drop is then sigma / R (tests/test_surface_tension.py; docs/physics.md).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphcli.kernels import get_kernel


# csf's filter: a normal is reliable where |n| h > NORMAL_THRESHOLD (Morris 2000's
# epsilon / h; |n| is about 1 / H at the surface, 0 inside).
NORMAL_THRESHOLD = 0.1


@dataclass(frozen=True)
class SurfaceTensionModel:
    name: str
    doc: str
    source: str
    pass_name: str  # its pair pass in the generated module (sphcli.physics.drivers)
    normalisation: Callable  # (kernel, dim, h_over_dx, dx, volume) -> factor on sigma


SURFACE_TENSION_MODELS: dict[str, SurfaceTensionModel] = {
    m.name: m
    for m in (
        SurfaceTensionModel(
            "css", "continuum surface force in stress form: f = div T, T = sigma (|n| I - "
            "n n / |n|), n the colour gradient (momentum-conserving pair form)",
            "Brackbill, Kothe & Zemach 1992; Lafaurie et al. 1994; Hu & Adams 2006",
            "surface_tension", lambda *a: css_normalisation(*a)),
        SurfaceTensionModel(
            "csf", "continuum surface force f = sigma kappa n, kappa = -div(n / |n|) over "
            "the reliable normals, normalised by their Shepard sum (Morris 2000)",
            "Brackbill, Kothe & Zemach 1992; Morris 2000", "curvature",
            lambda *a: csf_normalisation(*a)),
    )
}


def css_normalisation(kernel: str, dim: int, h_over_dx: float, dx: float,
                      volume: float) -> float:
    """1 / sum_k |n_k| M_tt,k dx over the layers k of a lattice (spacing dx, particle
    volume V) below a flat free surface: the factor that makes the stress form's force
    sigma kappa per unit area of surface (see the module's docstring). Dimensionless
    (about 2.5 for Wendland C2 with H = 3 dx in 2D)."""
    return 1.0 / sum(n * m_tt * dx for n, m_tt in _flat_layers(kernel, dim, h_over_dx, dx,
                                                                  volume))


def _flat_layers(kernel: str, dim: int, h_over_dx: float, dx: float, volume: float):
    """Per layer k below a flat free surface (spacing dx, particle volume V, within H of
    it): (|n_k|, M_tt,k), n the colour gradient, M_tt the tangential moment."""
    k = get_kernel(kernel)
    H = h_over_dx * dx
    g_norm = k.sigma[dim] / H ** (dim + 2)
    reach = int(math.ceil(h_over_dx)) + 1
    layers = 2 * reach + 1
    lateral = np.arange(-reach, reach + 1, dtype=np.float64) * dx
    zs = -(np.arange(layers, dtype=np.float64) + 0.5) * dx
    grids = np.meshgrid(*([lateral] * (dim - 1)), zs, indexing="ij")
    sites = np.stack([g.ravel() for g in grids], axis=1)  # (m, dim), z last
    out = []
    for zk in zs[:reach + 1]:  # the layers within H of the surface (deeper: n = 0)
        x = -sites  # x_k - x_j for the site k = (0, .., 0, zk)
        x[:, -1] += zk
        r = np.sqrt((x * x).sum(axis=1))
        gw = g_norm * np.array([k.dfq(float(q)) for q in r / H])  # grad W = gw x
        out.append((abs(float((volume * gw * x[:, -1]).sum())),
                    float((volume * -gw * x[:, 0] ** 2).sum())))
    return out


def csf_normalisation(kernel: str, dim: int, h_over_dx: float, dx: float,
                      volume: float) -> float:
    """1 / sum_k |n_k| dx over the layers with a reliable normal below a flat free surface:
    the colour gradient then integrates to 1 across the surface (about 2: the liquid holds
    half of the colour's fall)."""
    h = 0.5 * h_over_dx * dx
    return 1.0 / sum(n * dx for n, _ in _flat_layers(kernel, dim, h_over_dx, dx, volume)
                     if n * h > NORMAL_THRESHOLD)


def capillary_dt(rho0: float, h: float, sigma: float) -> float:
    """Brackbill et al.'s (1992) capillary time-step limit sqrt(rho h^3 / (2 pi sigma)):
    the step must resolve the fastest capillary wave the resolution carries."""
    return math.sqrt(rho0 * h ** 3 / (2.0 * math.pi * sigma)) if sigma > 0.0 else math.inf
