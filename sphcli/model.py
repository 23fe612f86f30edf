"""The numbers a run derives from its case, computed once at setup (and shown by `check`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphcli.case.schema import Case
from sphcli.compile import Combination
from sphcli.containers import box_planes
from sphcli.grid import GridSpec, make_grid
from sphcli.kernels import get_kernel
from sphcli.physics.eos import eos_function, eos_params

DEFAULT_G = 9.81


@dataclass(frozen=True)
class Model:
    dim: int
    dx: float
    H: float  # kernel support radius
    h: float  # smoothing length H / 2 (what the literature's constants refer to)
    mass: float
    rho0: float
    c0: float
    v_ref: float
    gravity: np.ndarray
    eos_params: np.ndarray
    w_norm: float  # sigma_d / H^d
    g_norm: float  # sigma_d / H^(d+2): grad W = g_norm dfq(q) x_ij
    alpha: float
    nu_eff: float  # kinematic viscosity the viscous dt limit sees
    planes: np.ndarray
    elasticity: float
    grid: GridSpec
    search: str
    combination: Combination
    lattice_neighbours: float  # neighbours per particle (excluding itself) in the lattice

    @property
    def mach(self) -> float:
        return self.v_ref / self.c0


def lattice_sum(kernel_name: str, dim: int, kappa: float) -> tuple[float, int]:
    """Sum of f(q) over an infinite lattice of unit spacing around one site (itself
    included), H = kappa, and the number of other sites within H."""
    k = get_kernel(kernel_name)
    n = int(math.ceil(kappa)) + 1
    axes = [np.arange(-n, n + 1, dtype=np.float64)] * dim
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    q = np.sqrt((pts**2).sum(axis=1)) / kappa
    q = q[q < 1.0]
    return float(sum(k.f(float(x)) for x in q)), int(q.size - 1)


def fluid_height(case: Case, gravity: np.ndarray) -> float:
    """Extent of the fluid blocks along gravity (for the reference speed)."""
    gnorm = np.linalg.norm(gravity)
    if gnorm == 0.0:
        return 0.0
    e = gravity / gnorm
    lo = min(float(np.dot(np.minimum(np.asarray(b.lower) * e, np.asarray(b.upper) * e),
                          np.ones_like(e))) for b in case.blocks)
    hi = max(float(np.dot(np.maximum(np.asarray(b.lower) * e, np.asarray(b.upper) * e),
                          np.ones_like(e))) for b in case.blocks)
    return hi - lo


def derive(case: Case) -> Model:
    dim = case.domain.dimension
    p = case.particles
    kernel = get_kernel(p.kernel)
    H = p.h_over_dx * p.dx
    if case.forces.gravity is None:
        g = np.zeros(dim)
        g[-1] = -DEFAULT_G
    else:
        g = np.asarray(case.forces.gravity, dtype=np.float64)
    f = case.fluid
    if f.v_ref is not None:
        v_ref = f.v_ref
    else:
        v_ref = math.sqrt(2.0 * float(np.linalg.norm(g)) * fluid_height(case, g))
    if f.c0 is not None:
        c0 = f.c0
    elif v_ref > 0.0:
        c0 = v_ref / f.mach
    else:
        raise ValueError("fluid.c0 is needed when there is no gravity to derive it from")
    # Calibrate the mass so the unperturbed lattice has density rho0 exactly: a lattice sum
    # of W is only approximately 1/dx^d, and the difference would start as a pressure jolt.
    s, nb_lattice = lattice_sum(p.kernel, dim, p.h_over_dx)
    w_norm = kernel.norm(dim, H)
    mass = f.rho0 / (w_norm * s)
    alpha = case.viscosity.monaghan.alpha
    h = 0.5 * H
    c = case.container
    lower = c.lower if c.lower is not None else case.domain.lower
    upper = c.upper if c.upper is not None else case.domain.upper
    combo = Combination(dim=dim, density_kernel=p.kernel, gradient_kernel=p.kernel,
                        eos_func=eos_function(f.eos, f.gamma).__name__, monaghan=alpha > 0.0)
    return Model(
        dim=dim, dx=p.dx, H=H, h=h, mass=mass, rho0=f.rho0, c0=c0, v_ref=v_ref,
        gravity=g, eos_params=eos_params(f.eos, f.rho0, c0, f.gamma, f.clamp_negative_pressure),
        w_norm=w_norm, g_norm=kernel.sigma[dim] / H ** (dim + 2), alpha=alpha,
        # Monaghan's term acts like nu = alpha h c0 / (2 (d + 2)) (Monaghan 2005).
        nu_eff=alpha * h * c0 / (2.0 * (dim + 2)),
        planes=box_planes(lower, upper), elasticity=c.elasticity,
        grid=make_grid(case.domain.lower, case.domain.upper, H), search=p.search,
        combination=combo, lattice_neighbours=float(nb_lattice),
    )
