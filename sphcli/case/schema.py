"""The case-file schema: frozen, typed configuration, every default documented once.

Each field carries metadata that the loader uses for validation and that the documentation's
case-file reference is generated from:

- ``doc``: one line for users;  ``unit``: SI unit or "-";
- ``min`` / ``max`` (inclusive) or ``gt`` (exclusive lower bound) for numbers;
- ``choices``: a callable returning the allowed names (a registry), checked at parse time;
- ``length``: "dim" for vectors that must have ``domain.dimension`` components.

Vectors are tuples of floats. Arrays of tables are tuples of dataclasses. A field typed
``float | None`` may be omitted (None means "derive it", as the doc says).
"""
from __future__ import annotations

import types
import typing
from dataclasses import dataclass, field, is_dataclass


def _f(default, doc, unit="-", **kw):
    """A documented field with a default (immutable defaults only)."""
    return field(default=default, metadata={"doc": doc, "unit": unit, **kw})


def _req(doc, unit="-", **kw):
    """A documented required field."""
    return field(metadata={"doc": doc, "unit": unit, "required": True, **kw})


def unwrap_optional(tp):
    """``X | None`` -> ``X``; any other type as it is."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def is_table_array(tp) -> bool:
    """True for an array of tables, ``tuple[SomeTable, ...]``."""
    return (typing.get_origin(tp) is tuple
            and is_dataclass(typing.get_args(tp)[0]))


def _kernel_names():
    from sphcli.kernels import KERNELS

    return sorted(KERNELS)


def _eos_names():
    from sphcli.physics.eos import EOS_MODELS

    return sorted(EOS_MODELS)


def _search_names():
    from sphcli.grid import SEARCH_MODES

    return sorted(SEARCH_MODES)


def _density_names():
    from sphcli.physics.density import DENSITY_FORMS

    return sorted(DENSITY_FORMS)


def _diffusion_names():
    from sphcli.physics.diffusion import DIFFUSION_FORMS

    return sorted(DIFFUSION_FORMS)


def _pressure_field_names():
    from sphcli.initial_pressure import PRESSURE_FIELDS

    return sorted(PRESSURE_FIELDS)


def _gradient_names():
    from sphcli.physics.pressure import GRADIENT_FORMS

    return sorted(GRADIENT_FORMS)


def _field_names():
    from sphcli.velocity_fields import VELOCITY_FIELDS

    return sorted(VELOCITY_FIELDS)


def _probe_kinds():
    from sphcli.probes import PROBE_KINDS

    return sorted(PROBE_KINDS)


def _integrator_names():
    from sphcli.integrate import INTEGRATORS

    return sorted(INTEGRATORS)


def _scheme_names():
    from sphcli.schemes import SCHEMES

    return sorted(SCHEMES)


def _motion_names():
    from sphcli.bodies.motion import MOTIONS

    return sorted(MOTIONS)


def _shape_names():
    from sphcli.bodies import SHAPES

    return sorted(SHAPES)


def _region_shape_names():
    from sphcli.geometry.shapes import REGION_SHAPES

    return list(REGION_SHAPES)


def _fill_modes():
    from sphcli.geometry.fill import FILL_MODES

    return sorted(FILL_MODES)


def _format_names():
    from sphcli.io import WRITERS

    return sorted(WRITERS)


@dataclass(frozen=True)
class Meta:
    name: str = _f("", "Case name recorded in outputs (default: the file's stem).")
    description: str = _f("", "Free text recorded in outputs.")


@dataclass(frozen=True)
class Domain:
    dimension: int = _req("Spatial dimension.", choices=lambda: [2, 3])
    lower: tuple[float, ...] = _req("Lower corner of the simulation box.", "m", length="dim")
    upper: tuple[float, ...] = _req("Upper corner of the simulation box.", "m", length="dim")
    periodic: tuple[bool, ...] | None = _f(
        None, "Periodic axes, e.g. [true, false] (default: none). A periodic axis has no "
        "container walls and needs a box at least 3 H long (4 H along the last axis).",
        length="dim")


@dataclass(frozen=True)
class Fluid:
    rho0: float = _f(1000.0, "Reference (rest) density.", "kg/m^3", gt=0.0)
    c0: float | None = _f(
        None, "Speed of sound. Omitted: c0 = v_ref / mach.", "m/s", gt=0.0)
    mach: float = _f(0.1, "Target Mach number, used when c0 is omitted.", "-", gt=0.0, max=0.5)
    v_ref: float | None = _f(
        None, "Reference speed for mach. Omitted: sqrt(2 |g| h_fluid), h_fluid the height "
        "of the fluid blocks along gravity.", "m/s", gt=0.0)
    eos: str = _f("tait", "Equation of state.", choices=_eos_names)
    gamma: float = _f(7.0, "Tait exponent.", "-", min=1.0, max=10.0)
    clamp_negative_pressure: bool = _f(False, "Clamp negative pressure to zero.")
    background_pressure: float = _f(0.0, "Uniform pressure added after the equation of "
                                    "state (keeps confined flows in compression).", "Pa")


@dataclass(frozen=True)
class Region:
    """A region of space: a block's shape (its keys are the block's) or one it subtracts
    (sphcli.geometry; docs/geometry.md)."""
    shape: str = _f("box", "box (lower, upper); circle (2D: centre, radius); sphere (3D: "
                    "centre, radius); cylinder (3D: axis, radius); polygon (2D: vertices); "
                    "mesh (3D: file, and scale, translate, rotate). Keys of other shapes are "
                    "refused. docs/geometry.md.", choices=_region_shape_names)
    lower: tuple[float, ...] | None = _f(None, "box (required): lower corner.", "m",
                                         length="dim")
    upper: tuple[float, ...] | None = _f(None, "box (required): upper corner.", "m",
                                         length="dim")
    centre: tuple[float, ...] | None = _f(None, "circle / sphere: centre.", "m", length="dim")
    radius: float | None = _f(None, "circle / sphere / cylinder: radius.", "m", gt=0.0)
    axis: tuple[tuple[float, ...], ...] | None = _f(
        None, "cylinder: the two end points of its axis, [[x, y, z], [x, y, z]] (the centres "
        "of its flat ends).", "m", length="dim")
    vertices: tuple[tuple[float, ...], ...] | None = _f(
        None, "polygon: the corners [x, y] in order around it (either way round; a simple "
        "polygon, convex or not).", "m", length="dim")
    file: str | None = _f(None, "mesh: a closed triangle mesh (STL, OBJ, PLY), path relative "
                          "to the case file.")
    scale: float | None = _f(None, "mesh: factor applied to its points first (default 1).",
                             "-", gt=0.0)
    rotate: tuple[float, ...] | None = _f(
        None, "mesh: rotation after scaling, [ax, ay, az] degrees about the x, then the y, "
        "then the z axis (fixed axes, through the origin) (default: none).", "deg")
    translate: tuple[float, ...] | None = _f(
        None, "mesh: displacement applied last (default: none).", "m")


@dataclass(frozen=True)
class Block(Region):
    subtract: tuple[Region, ...] = _f(
        (), "Regions removed from the block: inline tables with the shape keys, e.g. "
        "subtract = [{ shape = \"circle\", centre = [0.5, 0.5], radius = 0.1 }] (or "
        "[[blocks.subtract]] tables).")
    velocity: tuple[float | str, ...] | None = _f(
        None, "Initial velocity (default: at rest); added to velocity_field. Each component "
        "a number or an expression in x, y(, z) (docs/expressions.md), e.g. "
        "[\"-100*x\", \"100*y\"].", "m/s", length="dim", expression="xyz")
    velocity_field: str = _f("none", "A named initial velocity field (taylor_green: "
                             "u = -U cos(2 pi x/L) sin(2 pi y/L), v = U sin cos; "
                             "standing_wave: linear theory's first sloshing mode of the "
                             "block's tank, flat surface rising at x = lower, U its "
                             "surface speed, L twice the tank's length).",
                             choices=_field_names)
    amplitude: float = _f(1.0, "Amplitude U of velocity_field.", "m/s")
    wavelength: float = _f(1.0, "Wavelength L of velocity_field.", "m", gt=0.0)
    kind: str = _f("fluid", "fluid: integrated; boundary: fixed layers that take part in "
                   "the density, pressure and viscous sums but move only with `velocity` "
                   "(DualSPHysics-style dynamic boundary, e.g. walls with no slip).",
                   choices=lambda: ["boundary", "fluid"])
    fill: str | None = _f(
        None, "The lattice of a block that is not a box (docs/geometry.md). volume: its "
        "offset along each axis without a flat face of the region (a box's faces, a polygon's "
        "horizontal or vertical edges, an axis-aligned cylinder's ends, a mesh's axis-aligned "
        "faces) fitted so that particles x dx^dim comes within 0.25 % of the exact volume "
        "(flat faces keep the dx/2 offset of a box's). corner: sites lower + (k + 1/2) dx "
        "from the bounding box's lower corner, as before. Default: volume for a fluid block, "
        "corner for a boundary one (walls stay on the corner lattice; volume is refused).",
        choices=_fill_modes)
    pressure: str = _f("none", "Initial pressure of a fluid block. none: density rho0 on the "
                       "lattice, p = 0 (under gravity the column falls and oscillates about "
                       "its compressed rest state until damped). hydrostatic: at rest from the "
                       "start, p = rho0 |g| times the depth along gravity below the top of the "
                       "block's lattice (the block is its own column), density from the inverse "
                       "equation of state, and the lattice compressed along gravity so that "
                       "each particle's mass fills its volume m / rho (Fourtakas et al. 2019; "
                       "docs/physics.md). With continuity density the start matters most: the "
                       "density keeps the transient's memory. Or an expression in x, y(, z) "
                       "(docs/expressions.md), e.g. \"1000*9.81*(0.5 - y)\": that pressure "
                       "(before fluid.background_pressure) and the density from the inverse "
                       "equation of state on the lattice as placed.",
                       choices=_pressure_field_names, expression="xyz")


@dataclass(frozen=True)
class Particles:
    dx: float = _req("Initial particle spacing (lattice step).", "m", gt=0.0)
    kernel: str = _f("wendland_c2", "Smoothing kernel (density and gradient).",
                     choices=_kernel_names)
    density_kernel: str | None = _f(None, "Kernel of the density sum (default: kernel), e.g. "
                                    "poly6 with a spiky gradient (Mueller et al. 2003).",
                                    choices=_kernel_names)
    gradient_kernel: str | None = _f(None, "Kernel of the pressure gradient and viscous terms "
                                     "(default: kernel).", choices=_kernel_names)
    density: str = _f("mass", "Density summation: mass (sum m W) or number (m sum W).",
                      choices=_density_names)
    gradient: str = _f("symmetric", "Gradient form of the pressure term (spec 3); only "
                       "symmetric conserves momentum.", choices=_gradient_names)
    h_over_dx: float = _f(2.0, "Kernel support radius H in units of dx (kappa).", "-",
                          min=1.0, max=4.0)
    jitter: float = _f(0.0, "Random displacement of the initial lattice sites, as a fraction "
                       "of dx (uniform in each component, seeded: runs are repeatable).", "-",
                       min=0.0, max=0.4)
    seed: int = _f(0, "Seed of the jitter.", "-", min=0)
    search: str = _f("half", "Neighbour visitation: the article's half stencil with even/odd "
                     "phases, or a full-stencil gather.", choices=_search_names)


@dataclass(frozen=True)
class Monaghan:
    alpha: float = _f(0.02, "Artificial-viscosity coefficient alpha.", "-", min=0.0, max=2.0)


@dataclass(frozen=True)
class Laminar:
    nu: float = _f(0.0, "Kinematic viscosity nu (0: off).", "m^2/s", min=0.0)


@dataclass(frozen=True)
class PSE:
    nu_d: float = _f(0.0, "Diffusion rate nu_d (0: off); needs nu_d dt <= 1.", "1/s", min=0.0)


@dataclass(frozen=True)
class RadialAveraging:
    gain: float = _f(0.0, "Fraction of the approach speed removed at r = 0 (0: off).", "-",
                     min=0.0, max=1.0)


@dataclass(frozen=True)
class Dissipation:
    rate: float = _f(0.0, "Rate kappa of v <- v (1 - kappa dt) (0: off); needs kappa dt <= 1.",
                     "1/s", min=0.0)


@dataclass(frozen=True)
class Viscosity:
    monaghan: Monaghan = _f(
        Monaghan(), "Monaghan (1992) artificial viscosity; alpha = 0 switches it off.")
    laminar: Laminar = _f(Laminar(), "Laminar viscosity of Morris, Fox & Zhu (1997).")
    pse: PSE = _f(PSE(), "Shear diffusion by particle strength exchange (the article's).")
    radial_averaging: RadialAveraging = _f(
        RadialAveraging(), "The article's radial-velocity averaging of approaching pairs.")
    dissipation: Dissipation = _f(Dissipation(), "Uniform velocity damping.")


@dataclass(frozen=True)
class NearPressure:
    enabled: bool = _f(False, "Add the near-pressure term of Clavet et al. (2005).")
    k: float = _f(0.0, "Stiffness k of P = k (D - D0), an acceleration.", "m/s^2", min=0.0)
    k_near: float = _f(0.0, "Stiffness k_near of P_near = k_near D_near.", "m/s^2", min=0.0)
    d0: float | None = _f(None, "Rest value D0 of D = sum (1 - q)^2 (default: the lattice "
                          "value).", "-", min=0.0)


@dataclass(frozen=True)
class DensityDiffusion:
    enabled: bool = _f(False, "Add density diffusion (delta-SPH, Molteni & Colagrossi 2009) "
                       "to continuity's d rho/dt: damps the density and pressure noise. "
                       "Needs particles.density = \"continuity\". Acts between fluid "
                       "particles only.")
    form: str = _f("fourtakas", "fourtakas: less the pair's hydrostatic density difference "
                   "(Fourtakas et al. 2019), zero for a fluid at rest; molteni: "
                   "uncorrected, drifts near the floor of a fluid at rest.",
                   choices=_diffusion_names)
    delta: float = _f(0.1, "Coefficient delta of delta h c0 sum_j psi_ij . grad W_ij V_j.",
                      "-", gt=0.0, max=1.0)


@dataclass(frozen=True)
class Shifting:
    enabled: bool = _f(False, "Shift particles along -grad C each step (Skillen et al. 2013), "
                       "which keeps them evenly spread in strongly strained flows. For "
                       "confined flows: there is no free-surface treatment.")
    coefficient: float = _f(2.0, "A in the shift -A h |v| dt grad C.", "-", gt=0.0, max=10.0)


@dataclass(frozen=True)
class Transport:
    enabled: bool = _f(False, "Advect particles with the transport velocity of Adami, Hu & "
                       "Adams (2013): v plus the kick of a constant background pressure, "
                       "which keeps them evenly spread in strongly strained flows, with the "
                       "momentum equation's correction for the difference. For flows "
                       "without a free surface (periodic boxes, closed tanks full of liquid): "
                       "at a free surface the background pressure pulls particles inwards.")
    background_pressure: float | None = _f(
        None, "p_b of the transport kick (default: rho0 c0^2).", "Pa", gt=0.0)


def _surface_tension_names():
    from sphcli.physics.capillary import SURFACE_TENSION_MODELS

    return sorted(SURFACE_TENSION_MODELS)


@dataclass(frozen=True)
class SurfaceTension:
    enabled: bool = _f(False, "Add surface tension at the free surface (WCSPH and DFSPH; "
                       "docs/physics.md#surface-tension). Needs particles.h_over_dx >= 3; "
                       "validated with continuity density without density diffusion "
                       "(WCSPH), with summation density (DFSPH) "
                       "(cases/drop_surface_tension_2d.toml). Adds the capillary time-step "
                       "limit dt <= sqrt(rho0 h^3 / (2 pi sigma)) (Brackbill et al. 1992).")
    model: str = _f("csf", "csf: continuum surface force f = sigma kappa n (Brackbill et "
                    "al. 1992), n the colour-field gradient, kappa = -div(n / |n|) with "
                    "Morris's (2000) correction, calibrated on the case's lattice so that a "
                    "drop's Laplace jump is sigma / R; its net force is removed each step, "
                    "so linear momentum is conserved.",
                    choices=_surface_tension_names)
    sigma: float = _f(0.0728, "Surface tension coefficient sigma (water-air at 20 C: "
                      "0.0728).", "N/m", gt=0.0)


@dataclass(frozen=True)
class Forces:
    gravity: tuple[float, ...] | None = _f(
        None, "Gravitational acceleration (default: -9.81 along the last axis).", "m/s^2",
        length="dim")
    ambient_density: float = _f(0.0, "Buoyancy: the body force is g (rho - rho_amb) / rho "
                                "(0: plain gravity).", "kg/m^3", min=0.0)


@dataclass(frozen=True)
class Container:
    enabled: bool = _f(True, "Keep the fluid in this box (collisions). Off when [[bodies]] "
                       "provide the container.")
    lower: tuple[float, ...] | None = _f(
        None, "Lower corner of the box container (default: domain.lower).", "m", length="dim")
    upper: tuple[float, ...] | None = _f(
        None, "Upper corner of the box container (default: domain.upper).", "m", length="dim")
    elasticity: float = _f(0.01, "Collision elasticity e: normal speed -v_n becomes e v_n.",
                           "-", min=0.0, max=1.0)
    boundary_layers: int = _f(0, "Layers of boundary particles (spacing dx) just outside "
                              "the box's walls, on the domain's particle lattice (the "
                              "neighbour grid grows by as many spacings to hold them): the "
                              "walls then take part in the density, pressure and viscous "
                              "sums (Adami et al. 2012), which collisions alone do not. Give "
                              "at least h_over_dx layers (the kernel's reach). 0: collisions "
                              "only. Not along periodic axes.", "-", min=0, max=8)
    slip: str = _f("no", "The boundary layers' wall condition on the fluid's tangential "
                   "motion, as for [[bodies]]: no (the fluid sticks to the walls) or free (no "
                   "shear). Needs boundary_layers > 0.", choices=lambda: ["free", "no"])


@dataclass(frozen=True)
class Motion:
    kind: str = _f("fixed", "How the body moves.", choices=_motion_names)
    pivot: tuple[float, ...] | None = _f(
        None, "Point the body rotates about, and whose displacement is scheduled "
        "(default: the shape's centroid).", "m", length="dim")
    axis: tuple[float, ...] | None = _f(None, "Rotation axis in 3D (default: z).", "-")
    omega: float = _f(0.0, "rotation: angular velocity.", "rad/s")
    angle_amplitude: float = _f(0.0, "oscillation: angle amplitude A of A sin(2 pi t / T + "
                                "phase) (relative to the start).", "rad")
    translation_amplitude: tuple[float, ...] | None = _f(
        None, "oscillation: displacement amplitude of the pivot.", "m", length="dim")
    period: float = _f(1.0, "oscillation: period T.", "s", gt=0.0)
    phase: float = _f(0.0, "oscillation: phase; rotation: initial angle.", "rad")
    file: str | None = _f(None, "schedule: CSV with columns time, angle (rad) and optionally "
                          "x, y, z (displacement of the pivot), linear in between (path "
                          "relative to the case file).")
    density: float | None = _f(None, "free: density of the body (2D: mass per unit depth "
                               "= density x area).", "kg/m^3", gt=0.0)
    mass: float | None = _f(None, "free: mass, instead of density.", "kg", gt=0.0)
    inertia: tuple[float, ...] | None = _f(
        None, "free: moment of inertia about the centroid (2D: one number; 3D: the 9 "
        "components of the tensor) (default: from the shape and density).", "kg m^2")
    velocity: tuple[float, ...] | None = _f(None, "translation: the velocity; free: the "
                                            "initial velocity.", "m/s", length="dim")
    angular_velocity: tuple[float, ...] | None = _f(
        None, "free: initial angular velocity (2D: one number, about z; 3D: a vector).",
        "rad/s")
    angle: float | str | None = _f(
        None, "expression: rotation angle about axis through pivot, an expression in t "
        "(docs/expressions.md), e.g. \"0.05*sin(2*pi*t/1.2)*(t < 3.6)\"; relative to its "
        "value at t = 0 (the body starts where the case puts it).", "rad", expression="t")
    displacement: tuple[float | str, ...] | None = _f(
        None, "expression: displacement of the pivot, numbers or expressions in t, relative "
        "to the value at t = 0.", "m", length="dim", expression="t")


@dataclass(frozen=True)
class Body:
    name: str = _req("Name (in logs and output files).")
    role: str = _f("container", "container: the fluid stays inside; obstacle: outside.",
                   choices=lambda: ["container", "obstacle"])
    shape: str = _f("box", "Convex, with collision planes and optional boundary layers: box "
                    "(lower, upper); polygon (2D vertices in order); polyhedron (3D vertices, "
                    "their convex hull); planes (rows n_1 .. n_d, d, inside n . x >= d). "
                    "Walls of boundary particles only (boundary_layers >= 1; docs/geometry.md): "
                    "a non-convex polygon; circle, sphere (centre, radius); cylinder (axis, "
                    "radius); mesh (3D: a closed triangle mesh file); and open ones: polyline "
                    "(2D vertices, side) and surface (3D: a triangle surface file, side).",
                    choices=_shape_names)
    lower: tuple[float, ...] | None = _f(None, "box: lower corner.", "m", length="dim")
    upper: tuple[float, ...] | None = _f(None, "box: upper corner.", "m", length="dim")
    vertices: tuple[tuple[float, ...], ...] | None = _f(
        None, "polygon / polyhedron / polyline: the corners, one [x, y(, z)] each.", "m",
        length="dim")
    planes: tuple[tuple[float, ...], ...] | None = _f(
        None, "planes: one [n_1, .., n_d, d] row per face.", "m")
    centre: tuple[float, ...] | None = _f(None, "circle / sphere: centre.", "m", length="dim")
    radius: float | None = _f(None, "circle / sphere / cylinder: radius.", "m", gt=0.0)
    axis: tuple[tuple[float, ...], ...] | None = _f(
        None, "cylinder: the two end points of its axis, [[x, y, z], [x, y, z]].", "m",
        length="dim")
    file: str | None = _f(None, "mesh / surface: a triangle mesh file (STL, OBJ, PLY), path "
                          "relative to the case file (mesh: closed; surface: open or closed, "
                          "consistently oriented).")
    scale: float | None = _f(None, "mesh / surface: factor applied to its points first "
                             "(default 1).", "-", gt=0.0)
    rotate: tuple[float, ...] | None = _f(
        None, "mesh / surface: rotation after scaling, [ax, ay, az] degrees about the x, "
        "then the y, then the z axis (default: none).", "deg")
    translate: tuple[float, ...] | None = _f(
        None, "mesh / surface: displacement applied last (default: none).", "m")
    side: str | None = _f(
        None, "polyline / surface (required): the wall's solid side, where its boundary "
        "layers go: left or right of a polyline's direction of travel (vertex 0 to the "
        "last); front (where a surface's triangle normals point) or back.",
        choices=lambda: ["back", "front", "left", "right"])
    elasticity: float = _f(0.01, "Collision elasticity e: normal speed -v_n becomes e v_n.",
                           "-", min=0.0, max=1.0)
    boundary_layers: int = _f(0, "Layers of boundary particles (spacing dx) filling the "
                              "body's solid side along its faces; they move with the body "
                              "and take part in the density, pressure and viscous sums "
                              "(no slip unless slip = \"free\"). 0: collisions only.", "-",
                              min=0, max=8)
    slip: str = _f("no", "The boundary layers' wall condition on the fluid's tangential "
                   "motion: no (the viscous terms see the ghost velocity 2 v_wall - "
                   "<v_fluid>: the fluid sticks to the wall) or free (the ghost keeps the "
                   "fluid's tangential velocity and mirrors its normal one: no shear, the "
                   "normal approach still damped). Needs boundary_layers > 0.",
                   choices=lambda: ["free", "no"])
    motion: Motion = _f(Motion(), "How the body moves.")


@dataclass(frozen=True)
class Time:
    end: float = _req("Simulated end time.", "s", gt=0.0)
    dt: float | None = _f(
        None, "Fixed time step. Omitted: adaptive. Above the CFL limit C_cfl h / c0 the run "
        "blows up (`sphcli check` warns; the run stops with exit 1).", "s", gt=0.0)
    cfl: float = _f(0.25, "CFL coefficient C_cfl in dt <= C_cfl h / (c0 + |v|max).", "-",
                    gt=0.0, max=1.0)
    force: float = _f(0.25, "Force coefficient C_f in dt <= C_f sqrt(h / |a|max).", "-",
                      gt=0.0, max=1.0)
    viscous: float = _f(0.125, "Viscous coefficient C_v in dt <= C_v h^2 / nu.", "-",
                        gt=0.0, max=1.0)
    integrator: str = _f("symplectic_euler", "Time integrator.", choices=_integrator_names)
    max_steps: int = _f(0, "Stop after this many steps (0: no limit).", "-", min=0)


@dataclass(frozen=True)
class DFSPHSettings:
    density_tolerance: float = _f(0.001, "The density solve stops when the fluid's mean "
                                  "compression rho*/rho0 - 1 (negative values counted as 0) "
                                  "is at most this (0.001: 0.1 %).", "-", gt=0.0, max=0.1)
    divergence_tolerance: float = _f(0.001, "The divergence solve stops when the fluid's "
                                     "mean compression rate dt max(D rho/Dt, 0) / rho0 is at "
                                     "most this.", "-", gt=0.0, max=0.1)
    min_iterations: int = _f(2, "Fewest Jacobi iterations of the density solve.", "-", min=0,
                             max=1000)
    divergence_min_iterations: int = _f(1, "Fewest Jacobi iterations of the divergence "
                                        "solve (as SPlisHSPlasH: it mostly starts within "
                                        "its tolerance, from the last step's warm start).",
                                        "-", min=0, max=1000)
    max_iterations: int = _f(100, "Most Jacobi iterations of either solve (the step goes on "
                             "with the error reached; diagnostics.csv shows it).", "-",
                             min=1, max=10000)
    cfl: float = _f(0.3, "CFL number C on the flow speed: dt <= C h / |v|max (no speed of "
                    "sound; time.force and time.viscous limits apply too).", "-", gt=0.0,
                    max=1.0)
    boundary: str = _f("extrapolated", "How boundary particles take part. extrapolated: "
                       "with the fluid's particle mass (a wall of lattice layers reads like "
                       "fluid at rest) and a pressure extrapolated from the fluid next to "
                       "them, with its hydrostatic part (Adami, Hu & Adams 2012); akinci: "
                       "with the volumes psi_b = rho0 / sum_k W_bk over the boundary "
                       "particles and the fluid particle's own pressure mirrored (Akinci "
                       "et al. 2012, as SPlisHSPlasH: for walls of one layer).",
                       choices=lambda: ["akinci", "extrapolated"])
    initial_pressure: str = _f("hydrostatic", "The first density solve's start: "
                               "hydrostatic, kappa = |g| depth / rho0, the depth below the "
                               "highest fluid particle of each column of cells along gravity "
                               "less dx / 2 (gravity along an axis; the "
                               "solve corrects it; without it a column at rest needs "
                               "hundreds of Jacobi sweeps to build its pressure); none: 0.",
                               choices=lambda: ["hydrostatic", "none"])
    warm_start: bool = _f(True, "Start each solve from half the last step's pressures "
                          "(not a particle with fewer than half a lattice's neighbours: "
                          "spray starts cold).")


@dataclass(frozen=True)
class SolverSettings:
    scheme: str = _f("wcsph", "wcsph: weakly compressible (an equation of state, dt from "
                     "c0); dfsph: divergence-free SPH (Bender & Koschier 2015, 2017), a "
                     "density and a divergence solve per step, dt from the flow speed "
                     "(docs/dfsph.md).", choices=_scheme_names)
    dfsph: DFSPHSettings = _f(DFSPHSettings(), "DFSPH's solves and time step (used with "
                              "scheme = \"dfsph\").")


@dataclass(frozen=True)
class Probe:
    name: str = _req("Name: the probes.csv columns are NAME.FIELD (NAME.height for a "
                     "gauge, NAME.pressure for a sensor; NAME.FIELD_avg for the moving "
                     "average).")
    position: tuple[float, ...] = _req("Where; for a sensor, the centre of the transducer on "
                                       "the wall.", "m", length="dim")
    kind: str = _f("point", "point: fields at a point; gauge: water height along the "
                   "vertical through position (its last component is ignored; the lowest "
                   "water or wall particles on it are the bottom; a dry gauge reads the "
                   "container's floor, NaN without one, and the run warns once); sensor: "
                   "wall pressure averaged over a transducer's face (a segment in 2D, a disc "
                   "in 3D) of the given diameter, sampled half a particle spacing into the "
                   "fluid; where no fluid is within reach the sensor reads 0 (ambient), "
                   "never NaN.", choices=_probe_kinds)
    fields: tuple[str, ...] = _f(("pressure",), "point: what to sample, kernel-interpolated "
                                 "over the fluid (a sensor samples pressure only).",
                                 choices=lambda: ["density", "pressure", "velocity"])
    diameter: float | None = _f(None, "sensor (required): diameter of the transducer's "
                                "face.", "m", gt=0.0)
    normal: tuple[float, ...] | None = _f(
        None, "sensor: the wall's normal into the fluid, any length (default: that of the "
        "container or fixed body face nearest to position, within one kernel support H, "
        "and position is moved onto that face). Give it for walls of boundary blocks.",
        "-", length="dim")
    average: float | None = _f(None, "Window of a trailing moving average over the probe's "
                               "samples (those in (t - average, t]), written as extra "
                               "NAME.FIELD_avg columns next to the raw ones (default: none).",
                               "s", gt=0.0)


@dataclass(frozen=True)
class Output:
    every: float = _f(
        0.05, "Simulated time between frames (hit exactly). Over 10 000 frames, `check` and "
        "`run` warn with the output size; `run` refuses an output larger than the free disk "
        "unless given `--force`.", "s", gt=0.0)
    formats: tuple[str, ...] = _f(("vtkhdf",), "Particle snapshot formats.",
                                  choices=_format_names)
    compression: int = _f(1, "gzip level of the HDF5 datasets (0: none).", "-", min=0, max=9)
    probe_every: float | None = _f(None, "Simulated time between probe samples (default: "
                                   "every; hit exactly, like the frames).", "s", gt=0.0)
    checkpoint_every: float | None = _f(None, "Simulated time between checkpoints "
                                        "(RUN_DIR/checkpoint.h5, for `sphcli run --resume`), "
                                        "taken at the first step at or after each multiple: "
                                        "never shortens a step (default: none, only "
                                        "checkpoint_wall and the end).", "s", gt=0.0)
    checkpoint_wall: float = _f(10.0, "Wall time between checkpoints (0: none; a checkpoint "
                                "is also written when the run ends, is interrupted or stops "
                                "at time.max_steps).", "min", min=0.0)
    surface: bool = _f(False, "Reconstruct the fluid's free surface at each frame into "
                       "RUN_DIR/surface.vtkhdf (splashsurf in 3D, marching squares in 2D; "
                       "the defaults of `sphcli surface`, see docs/surfaces.md). 2D needs "
                       "pyvista (the post extra).")


@dataclass(frozen=True)
class Case:
    domain: Domain = _req("Simulation box and dimension.")
    particles: Particles = _req("Resolution, kernel and neighbour search.")
    time: Time = _req("End time and time stepping.")
    blocks: tuple[Block, ...] = _req("Fluid blocks ([[blocks]] tables), filled at spacing dx.")
    meta: Meta = _f(Meta(), "Name and description.")
    solver: SolverSettings = _f(SolverSettings(), "The solution scheme (WCSPH or DFSPH).")
    fluid: Fluid = _f(Fluid(), "Fluid properties and equation of state.")
    viscosity: Viscosity = _f(Viscosity(), "Viscous terms; any combination.")
    near_pressure: NearPressure = _f(NearPressure(), "Clustering relief (spec 5.1).")
    density_diffusion: DensityDiffusion = _f(DensityDiffusion(), "Density diffusion "
                                             "(delta-SPH) for continuity density.")
    shifting: Shifting = _f(Shifting(), "Particle shifting.")
    transport: Transport = _f(Transport(), "Transport-velocity formulation.")
    surface_tension: SurfaceTension = _f(SurfaceTension(), "Surface tension (capillary "
                                         "forces at the free surface).")
    forces: Forces = _f(Forces(), "Body forces.")
    container: Container = _f(Container(), "The box the fluid is in.")
    output: Output = _f(Output(), "What is written and how often.")
    probes: tuple[Probe, ...] = _f((), "Probes and gauges ([[probes]] tables) sampled during "
                                   "the run into probes.csv.")
    bodies: tuple[Body, ...] = _f((), "Rigid convex bodies ([[bodies]] tables): containers "
                                  "and obstacles, fixed, moving or free.")
