"""The numbers a run derives from its case, computed once at setup (and shown by `check`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphcli.bodies import resolve_bodies
from sphcli.case.schema import Case
from sphcli.compile import Combination
from sphcli.containers import container_box
from sphcli.geometry import region_box
from sphcli.grid import GridSpec, make_grid
from sphcli.initial_pressure import Hydrostatics
from sphcli.kernels import get_kernel
from sphcli.physics.capillary import NORMAL_THRESHOLD, SURFACE_TENSION_MODELS, capillary_dt
from sphcli.physics.density import DENSITY_FORMS
from sphcli.physics.eos import eos_function, eos_inverse, eos_params
from sphcli.physics.layout import EOSParams, PassParams
from sphcli.physics.pressure import GRADIENT_FORMS

DEFAULT_G = 9.81
# Surface tension's curvature is validated at H = 3 dx; at 2 and 2.6 dx a square does not
# relax into a circle (aspect 1.048, 1.094: postprocess/surface_tension_study.py).
MIN_H_OVER_DX_SURFACE_TENSION = 3.0


class ModelError(ValueError):
    """A case that parses but cannot be run as given (a key and what is wrong)."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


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
    eos_params: EOSParams
    params: PassParams  # what the passes read (sphcli.physics.layout)
    nu_eff: float  # kinematic viscosity the viscous dt limit sees
    dissipation: float  # kappa of v <- v (1 - kappa dt)
    radial_gain: float
    shifting: float  # Skillen's A (0: off)
    transport: bool  # transport-velocity formulation; its p_b is params.p_b
    bodies: tuple  # sphcli.bodies.BodySpec: the [container] box first, then [[bodies]]
    grid: GridSpec
    search: str
    combination: Combination
    lattice_neighbours: float  # neighbours per particle (r < H) in the initial lattice
    dt_max: float  # the largest step the run can take (fixed dt, or the CFL limit at rest)
    # Surface tension coefficient sigma (N/m; 0: off) and what its pass multiplies
    # kappa n / rho by: sigma times the lattice normalisation (sphcli.physics.capillary).
    surface_tension: float = 0.0
    surface_tension_coeff: float = 0.0
    surface_tension_model: str = "csf"  # a name in SURFACE_TENSION_MODELS
    surface_tension_eps: float = 0.0  # csf's filter: |n| > eps (NORMAL_THRESHOLD / h)

    @property
    def planes(self) -> np.ndarray:
        """The [container] box's planes (none if it is disabled)."""
        for b in self.bodies:
            if b.name == "container":
                return b.planes
        return np.zeros((0, self.dim + 1))

    @property
    def hydrostatics(self) -> Hydrostatics:
        """Gravity, rho0 and the inverse equation of state (p -> rho, p a gauge pressure),
        for a block's hydrostatic initial state (sphcli.initial_pressure)."""
        inv = eos_inverse(self.combination.eos_func)
        ep = self.eos_params

        def density_of(p):
            p = np.asarray(p, dtype=np.float64)
            return np.array([inv(float(v) + ep.background, ep) for v in p.ravel()]
                            ).reshape(p.shape)

        return Hydrostatics(self.gravity, self.rho0, density_of)

    @property
    def mach(self) -> float:
        return self.v_ref / self.c0

    @property
    def alpha(self) -> float:
        return float(self.params.alpha_c0_h / (self.c0 * self.h))


def lattice_offsets(dim: int, kappa: float) -> np.ndarray:
    """q = r / H of the sites of a unit lattice (spacing 1, H = kappa) inside the support,
    the centre site (q = 0) first."""
    n = int(math.ceil(kappa)) + 1
    axes = [np.arange(-n, n + 1, dtype=np.float64)] * dim
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    q = np.sort(np.sqrt((pts**2).sum(axis=1)) / kappa)
    return q[q < 1.0]


def lattice_sum(kernel_name: str, dim: int, kappa: float) -> tuple[float, int]:
    """Sum of f(q) over the lattice around one site (itself included), and the number of
    other sites within H."""
    k = get_kernel(kernel_name)
    q = lattice_offsets(dim, kappa)
    return float(sum(k.f(float(x)) for x in q)), int(q.size - 1)


def fluid_height(case: Case, gravity: np.ndarray) -> float:
    """Extent of the fluid blocks along gravity (for the reference speed)."""
    gnorm = float(np.linalg.norm(gravity))
    blocks = [b for b in case.blocks if b.kind == "fluid"]
    if gnorm == 0.0 or not blocks:
        return 0.0
    e = gravity / gnorm
    # Projection of a box onto e: sum over axes of the lower/upper end along e (a shaped
    # block's: its bounding box's).
    boxes = [region_box(b, case.domain.dimension) for b in blocks]
    lo = min(float(np.minimum(b_lo * e, b_hi * e).sum()) for b_lo, b_hi in boxes)
    hi = max(float(np.maximum(b_lo * e, b_hi * e).sum()) for b_lo, b_hi in boxes)
    return hi - lo


def grid_box(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """The box the neighbour grid tiles: the domain, grown by the [container]'s boundary
    layers (they lie outside its walls; the loader refuses them with periodic axes)."""
    lo = np.asarray(case.domain.lower, dtype=np.float64)
    hi = np.asarray(case.domain.upper, dtype=np.float64)
    c = case.container
    if c.enabled and c.boundary_layers:
        pad = c.boundary_layers * case.particles.dx
        c_lo, c_hi = (np.asarray(x, dtype=np.float64) for x in container_box(case))
        lo, hi = np.minimum(lo, c_lo - pad), np.maximum(hi, c_hi + pad)
    return lo, hi


def derive(case: Case) -> Model:
    dim = case.domain.dimension
    p = case.particles
    dens_kernel = p.density_kernel or p.kernel
    grad_kernel = p.gradient_kernel or p.kernel
    H = p.h_over_dx * p.dx
    h = 0.5 * H
    if case.forces.gravity is None:
        g = np.zeros(dim)
        g[-1] = -DEFAULT_G
    else:
        g = np.asarray(case.forces.gravity, dtype=np.float64)
    f = case.fluid
    v_ref = f.v_ref if f.v_ref is not None else math.sqrt(
        2.0 * float(np.linalg.norm(g)) * fluid_height(case, g))
    if f.c0 is not None:
        c0 = f.c0
    elif v_ref > 0.0:
        c0 = v_ref / f.mach
    else:
        raise ModelError("fluid.c0", "needed when there is no gravity (or fluid.v_ref) to "
                         "derive it from")
    # Calibrate the mass so the unperturbed lattice has density rho0 exactly: a lattice sum
    # of W is only approximately 1/dx^d, and the difference would start as a pressure jolt.
    s, nb_lattice = lattice_sum(dens_kernel, dim, p.h_over_dx)
    w_norm = get_kernel(dens_kernel).norm(dim, H)
    mass = f.rho0 / (w_norm * s)

    v = case.viscosity
    t = case.time
    st = case.surface_tension
    sigma = st.sigma if st.enabled else 0.0
    if sigma > 0.0 and p.h_over_dx < MIN_H_OVER_DX_SURFACE_TENSION:
        raise ModelError("surface_tension.enabled", f"true with particles.h_over_dx = "
                         f"{p.h_over_dx:g}: the curvature of the surface normals needs "
                         f"particles.h_over_dx >= {MIN_H_OVER_DX_SURFACE_TENSION:g} (with "
                         f"fewer neighbours a square of liquid does not round into a circle; "
                         f"docs/physics.md)")
    dt_max = t.dt if t.dt is not None else min(t.cfl * h / c0,
                                               capillary_dt(f.rho0, h, sigma))
    for key, rate in (("viscosity.pse.nu_d", v.pse.nu_d),
                      ("viscosity.dissipation.rate", v.dissipation.rate)):
        if rate * dt_max > 1.0:
            raise ModelError(key, f"{rate:g} 1/s times the largest time step {dt_max:.3g} s "
                             f"is {rate * dt_max:.3g}: the article's constraint rate dt <= 1 "
                             f"(so that the velocity never reverses) is broken (allowed: "
                             f"<= {1.0 / dt_max:.4g} 1/s)")
    near = case.near_pressure
    d0 = near.d0
    if near.enabled and d0 is None:
        q = lattice_offsets(dim, p.h_over_dx)[1:]
        d0 = float(((1.0 - q) ** 2).sum())

    tv = case.transport
    dd = case.density_diffusion  # the loader refused it with a summed density
    params = PassParams.make(
        mass=mass, inv_h=1.0 / H, h2=H * H, w_norm=w_norm,
        g_norm=get_kernel(grad_kernel).sigma[dim] / H ** (dim + 2),
        alpha_c0_h=v.monaghan.alpha * c0 * h, eta2=0.01 * h * h, nu2=2.0 * v.laminar.nu,
        nu_d=v.pse.nu_d, k_near=near.k, k_nn=near.k_near, d0=d0 or 0.0,
        rho_amb=case.forces.ambient_density, gain=v.radial_averaging.gain,
        p_b=(tv.background_pressure if tv.background_pressure is not None
             else f.rho0 * c0 * c0) if tv.enabled else 0.0,
        # density diffusion: 2 delta h c0, the 2 of psi_ij (sphcli.physics.diffusion)
        diffusion=2.0 * dd.delta * h * c0 if dd.enabled else 0.0)

    periodic = tuple(case.domain.periodic or (False,) * dim)
    try:
        grid = make_grid(*grid_box(case), H, periodic)
    except ValueError as e:
        raise ModelError("domain.periodic", str(e)) from None
    try:
        bodies = resolve_bodies(case, periodic)  # a periodic axis has no container walls
    except ValueError as e:
        raise ModelError("bodies", str(e)) from None

    combo = Combination(
        dim=dim, density_kernel=dens_kernel, gradient_kernel=grad_kernel,
        eos_func=eos_function(f.eos, f.gamma).__name__,
        gradient=GRADIENT_FORMS[p.gradient].name,
        monaghan=v.monaghan.alpha > 0.0, laminar=v.laminar.nu > 0.0, pse=v.pse.nu_d > 0.0,
        near=near.enabled, buoyancy=case.forces.ambient_density > 0.0,
        continuity=DENSITY_FORMS[p.density].continuity,
        diffusion=dd.form if dd.enabled else None,
        periodic=tuple(bool(x) for x in (periodic + (False,) * 3)[:3]))
    # Monaghan's term acts like nu = alpha h c0 / (2 (d + 2)) (Monaghan 2005); the viscous
    # dt limit sees the largest physical or effective viscosity.
    nu_eff = max(v.monaghan.alpha * h * c0 / (2.0 * (dim + 2)), v.laminar.nu)
    return Model(
        dim=dim, dx=p.dx, H=H, h=h, mass=mass, rho0=f.rho0, c0=c0, v_ref=v_ref, gravity=g,
        eos_params=eos_params(f.eos, f.rho0, c0, f.gamma, f.clamp_negative_pressure,
                              f.background_pressure),
        params=params, nu_eff=nu_eff, dissipation=v.dissipation.rate,
        radial_gain=v.radial_averaging.gain,
        shifting=case.shifting.coefficient if case.shifting.enabled else 0.0,
        transport=tv.enabled, bodies=bodies,
        grid=grid, search=p.search, combination=combo,
        lattice_neighbours=float(nb_lattice), dt_max=dt_max, surface_tension=sigma,
        surface_tension_coeff=sigma * SURFACE_TENSION_MODELS[st.model].normalisation(
            grad_kernel, dim, p.h_over_dx, p.dx, mass / f.rho0) if sigma > 0.0 else 0.0,
        surface_tension_model=st.model, surface_tension_eps=NORMAL_THRESHOLD / h)
