"""Surface tension models (a registry) and the numbers they derive at setup.

One model so far, ``csf``: the continuum surface force of Brackbill, Kothe & Zemach (1992)
in the SPH form of Morris (2000), for a liquid with a free surface (no second phase):

    n_i     = sum_j V_j grad_i W_ij                  (the colour gradient: c = 1 in the
                                                      liquid; n is the surface's deficit,
                                                      pointing into the liquid),
    kappa_i = -sum_j V_j (n_hat_j - n_hat_i) . grad_i W_ij / sum_j V_j W_ij,
    a_i     = s sigma kappa_i n_i / rho_i,

V_j = m / rho_j, n_hat = n / |n|. The curvature sums run over the pairs whose normals are
both reliable, |n| h > NORMAL_THRESHOLD (deeper in the liquid n is small and its direction
noise), and its denominator is Morris's correction for the truncated support (the self
term included). For a circle of radius R, kappa = 1 / R > 0 and the force points inwards.

Calibration (``csf_normalisation``, s above). With the liquid alone, n integrates across
the surface to about 1/2 instead of 1: the colour falls from 1 to 1/2 within the liquid
and the other half of its fall lies where there are no particles. s = 1 / sum_k |n_k| dx,
summed over the layers k of the case's own lattice (kernel, H / dx, particle volume) below
a flat free surface that pass the filter, makes the force integrate to sigma kappa per unit
area of surface. s is about 2 (the continuum's value) for every kernel and H / dx; the
Laplace jump of a drop is then sigma / R (tests/test_surface_tension.py).

Momentum: the force is per particle, not pairwise equal and opposite; its sum, zero for a
closed surface in the continuum, is not zero in the sums, and an oscillating drop drifts
(8 % of its radius in 0.5 s in tests/test_surface_tension.py's set-up). ``remove_net``
(sphcli/physics/terms/surface_tension.py)
takes the net force off the particles that carry the force, in proportion to |n|, so that
the total linear momentum is conserved (angular momentum is not exactly). The stress form
f = div(sigma (|n| I - n n / |n|)) (Lafaurie et al. 1994), pairwise antisymmetric, was
tried and dropped: its
tangential tension along the surface layer is the tensile instability's (particles
ejected from a resting drop within 0.1 s at R = 12.5 dx, even with the velocity damped).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphcli.kernels import get_kernel

# csf's filter: a normal is reliable where |n| h > NORMAL_THRESHOLD, h = H / 2 (Morris
# 2000's epsilon / h; |n| is about 1 / H at the surface, 0 inside).
NORMAL_THRESHOLD = 0.1


@dataclass(frozen=True)
class SurfaceTensionModel:
    name: str
    doc: str
    source: str
    pass_name: str  # its pair pass in the generated module (sphcli.physics.drivers)
    normalisation: Callable  # (kernel, dim, h_over_dx, dx, volume) -> factor on sigma


def _flat_normals(kernel: str, dim: int, h_over_dx: float, dx: float,
                  volume: float) -> list[float]:
    """|n_k| of the layers k below a flat free surface (a lattice of spacing dx and
    particle volume V, layer 0 at dx / 2 below it, down to H and beyond)."""
    k = get_kernel(kernel)
    H = h_over_dx * dx
    g_norm = k.sigma[dim] / H ** (dim + 2)
    reach = int(math.ceil(h_over_dx)) + 1
    lateral = np.arange(-reach, reach + 1, dtype=np.float64) * dx
    zs = -(np.arange(2 * reach + 1, dtype=np.float64) + 0.5) * dx
    grids = np.meshgrid(*([lateral] * (dim - 1)), zs, indexing="ij")
    sites = np.stack([g.ravel() for g in grids], axis=1)  # (m, dim), z last
    out = []
    for zk in zs[:reach + 1]:  # the layers within H of the surface (deeper: n = 0)
        x = -sites  # x_k - x_j for the site k = (0, .., 0, zk)
        x[:, -1] += zk
        r = np.sqrt((x * x).sum(axis=1))
        gw = g_norm * np.array([k.dfq(float(q)) for q in r / H])  # grad W = gw x
        out.append(abs(float((volume * gw * x[:, -1]).sum())))
    return out


def csf_normalisation(kernel: str, dim: int, h_over_dx: float, dx: float,
                      volume: float) -> float:
    """1 / sum_k |n_k| dx over the layers with a reliable normal below a flat free surface:
    the colour gradient then integrates to 1 across the surface (about 2: the liquid holds
    half of the colour's fall)."""
    h = 0.5 * h_over_dx * dx
    total = sum(n * dx for n in _flat_normals(kernel, dim, h_over_dx, dx, volume)
                if n * h > NORMAL_THRESHOLD)
    if total <= 0.0:
        raise ValueError(f"kernel {kernel!r} with H = {h_over_dx:g} dx gives no reliable "
                         f"surface normal on a lattice")
    return 1.0 / total


SURFACE_TENSION_MODELS: dict[str, SurfaceTensionModel] = {
    m.name: m
    for m in (
        SurfaceTensionModel(
            "csf", "continuum surface force f = sigma kappa n, n the colour gradient, "
            "kappa = -div(n / |n|) over the reliable normals with Morris's normalisation",
            "Brackbill, Kothe & Zemach 1992; Morris 2000", "curvature", csf_normalisation),
    )
}


def capillary_dt(rho0: float, h: float, sigma: float) -> float:
    """Brackbill et al.'s (1992) capillary time-step limit sqrt(rho h^3 / (2 pi sigma)):
    the step must resolve the fastest capillary wave the resolution carries."""
    return math.sqrt(rho0 * h ** 3 / (2.0 * math.pi * sigma)) if sigma > 0.0 else math.inf
