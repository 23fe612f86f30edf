"""What `sphcli check` and `sphcli info` print: numbers derived from a case, and the
contents of a run directory."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sphcli.case import Case
from sphcli.geometry import format_region_volume, region_volumes
from sphcli.model import derive, fluid_height
from sphcli.resources import (
    ResourceError,
    available_memory,
    case_memory,
    count_particles,
    memory_error,
    output_estimate,
    output_warning,
)
from sphcli.schemes import SCHEMES
from sphcli.state import block_rounding, format_block_rounding
from sphcli.velocity_fields import VELOCITY_FIELDS

MACH_WARN = 0.3  # weakly compressible SPH: density errors ~ Mach^2 stay small below it


def lattice_neighbour_counts(dim: int, kappa: float) -> tuple[int, int]:
    """Neighbours of a site of the initial lattice (spacing dx, itself excluded) within the
    support radius H = kappa dx: (count with r < H, count with r <= H). The two differ by
    the sites at exactly H, e.g. 8 and 12 in 2D, 26 and 32 in 3D for H = 2 dx; a kernel
    that vanishes at q = 1 gives those zero weight."""
    n = int(math.floor(kappa + 1e-9))
    axis = np.arange(-n, n + 1)
    sites = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    r2 = (sites.astype(np.float64) ** 2).sum(axis=1)
    k2 = kappa * kappa
    tol = 1e-9 * max(k2, 1.0)  # kappa^2 an integer up to rounding: sites at r = H
    return int(np.count_nonzero(r2 < k2 - tol)) - 1, int(np.count_nonzero(r2 <= k2 + tol)) - 1


def selected_models(case: Case) -> dict[str, str]:
    """The registry names a case selected, one line per concern (for `check`)."""
    p, f, v = case.particles, case.fluid, case.viscosity
    visc = [name for name, on in (
        (f"monaghan(alpha={v.monaghan.alpha:g})", v.monaghan.alpha > 0),
        (f"laminar(nu={v.laminar.nu:g})", v.laminar.nu > 0),
        (f"pse(nu_d={v.pse.nu_d:g})", v.pse.nu_d > 0),
        (f"radial_averaging(gain={v.radial_averaging.gain:g})", v.radial_averaging.gain > 0),
        (f"dissipation(rate={v.dissipation.rate:g})", v.dissipation.rate > 0)) if on]
    near = case.near_pressure
    return {
        "density kernel": p.density_kernel or p.kernel,
        "gradient kernel": p.gradient_kernel or p.kernel,
        "density": p.density + (
            f", diffusion {case.density_diffusion.form}(delta="
            f"{case.density_diffusion.delta:g})" if case.density_diffusion.enabled else ""),
        "pressure gradient": p.gradient,
        "eos": f"{f.eos}" + (", negative pressure clamped" if f.clamp_negative_pressure else "")
               + (f", background {f.background_pressure:g} Pa" if f.background_pressure else ""),
        "viscosity": ", ".join(visc) or "none",
        "near pressure": (f"k={near.k:g}, k_near={near.k_near:g}" if near.enabled else "off"),
        "body force": "gravity" + (f" with buoyancy (rho_amb={case.forces.ambient_density:g})"
                                   if case.forces.ambient_density > 0 else ""),
        "shifting": f"A={case.shifting.coefficient:g}" if case.shifting.enabled else "off",
        "surface tension": (f"{case.surface_tension.model}(sigma="
                            f"{case.surface_tension.sigma:g} N/m)"
                            if case.surface_tension.enabled else "off"),
        "transport velocity": ("off" if not case.transport.enabled else
                               "p_b=rho0 c0^2" if case.transport.background_pressure is None
                               else f"p_b={case.transport.background_pressure:g} Pa"),
        "integrator": case.time.integrator,
        "neighbour search": p.search,
        "container": (("box" + _layers(case.container)) if case.container.enabled else "off"),
        "bodies": ", ".join(
            f"{b.name} ({_role(b)}, {b.motion.kind}" + _layers(b) + ")"
            for b in case.bodies) or "none",
        "probes": ", ".join(f"{p.name} ({p.kind})" for p in case.probes) or "none",
        "periodic axes": ", ".join("xyz"[k] for k, on in enumerate(case.domain.periodic or ())
                                   if on) or "none",
    }


def _role(b) -> str:
    """A body's role as the summary shows it: an open wall's is its solid side."""
    from sphcli.bodies.walls import OPEN

    return f"open wall, solid {b.side}" if b.shape in OPEN else b.role


def _layers(wall) -> str:
    """", 3 boundary layers (free slip)" for a container or body lined with particles."""
    if not wall.boundary_layers:
        return ""
    return f", {wall.boundary_layers} boundary layers ({wall.slip} slip)"


def mach_speed(case: Case, m) -> tuple[float, str]:
    """The speed check's Mach estimate is based on, and what set it: the largest of
    fluid.v_ref (when given), sqrt(2 |g| h_fluid) (h_fluid the fluid blocks' height along
    gravity) and each block's initial speed, |velocity| plus the amplitude of its
    velocity_field (U, or its peak |v| where larger: an upper bound of |v| over the block).
    Ties go to the first listed."""
    g = float(np.linalg.norm(m.gravity))
    cands = []
    if case.fluid.v_ref is not None:
        cands.append((case.fluid.v_ref, "fluid.v_ref"))
    h_fluid = fluid_height(case, m.gravity)
    cands.append((math.sqrt(2.0 * g * h_fluid), f"sqrt(2 |g| h_fluid), h_fluid {h_fluid:.4g} m"))
    for i, b in enumerate(case.blocks):
        v = _block_speed(b, case.particles.dx)
        field = VELOCITY_FIELDS[b.velocity_field].peak(b)
        what = " + ".join(x for x, on in (("|velocity|", v > 0.0),
                                          (f"{b.velocity_field} amplitude", field > 0.0)) if on)
        cands.append((v + field, f"blocks.{i} initial speed ({what or 'at rest'})"))
    return max(cands, key=lambda c: c[0])


def _block_speed(b, dx: float) -> float:
    """|velocity| of a block: of its numbers, or the largest over its lattice sites where
    components are expressions (sphcli.expressions)."""
    from sphcli.expressions import block_chunks, field_at, is_expression

    if b.velocity is None:
        return 0.0
    if not any(map(is_expression, b.velocity)):
        return float(np.linalg.norm(b.velocity))
    peak = 0.0
    for x in block_chunks(b, len(b.velocity), dx):
        v = np.stack([field_at(c, x) for c in b.velocity])
        if v.size:
            peak = max(peak, float(np.sqrt((v * v).sum(axis=0)).max()))
    return peak


def case_expressions(case: Case) -> dict[str, str]:
    """The expressions of a case (sphcli.expressions), by key, as written: a block's
    velocity and pressure, an expression motion's angle and displacement."""
    from sphcli.expressions import is_expression
    from sphcli.initial_pressure import PRESSURE_FIELDS

    def vector(values):
        return "[" + ", ".join(v if is_expression(v) else f"{v:g}" for v in values) + "]"

    out = {}
    for i, b in enumerate(case.blocks):
        if b.velocity is not None and any(map(is_expression, b.velocity)):
            out[f"blocks.{i}.velocity"] = vector(b.velocity)
        if b.pressure not in PRESSURE_FIELDS:
            out[f"blocks.{i}.pressure"] = b.pressure
    for i, body in enumerate(case.bodies):
        m = body.motion
        if m.kind != "expression":
            continue
        if is_expression(m.angle):
            out[f"bodies.{i}.motion.angle"] = m.angle
        if m.displacement is not None and any(map(is_expression, m.displacement)):
            out[f"bodies.{i}.motion.displacement"] = vector(m.displacement)
    return out


def check_warnings(case: Case, m, lim: dict) -> list[str]:
    """What `check` warns of: a fixed dt above a stability limit, a Mach number too high
    or one that cannot be derived, surface tension with a density it is not validated
    with."""
    out = []
    t = case.time
    speed, source = mach_speed(case, m)
    mach = speed / m.c0
    if t.dt is not None:
        name = min(lim, key=lim.get)
        if t.dt > lim[name]:
            out.append(f"time.dt = {t.dt:g} s is {t.dt / lim[name]:.3g} x the {name} limit "
                       f"{lim[name]:.3e} s (estimated with |v| = {speed:.4g} m/s, |a| = |g|): "
                       f"the run will likely blow up; remove time.dt (adaptive stepping) or set it "
                       f"below {lim[name]:.3g} s")
    if speed <= 0.0:
        out.append(f"the Mach number cannot be derived: no gravity, no fluid.v_ref and every "
                   f"block at rest, so fluid.c0 = {m.c0:g} m/s is not checked against the "
                   f"flow's speed; set fluid.v_ref to the largest speed expected")
    elif mach > MACH_WARN:
        out.append(f"Mach {mach:.3g} ({source} {speed:.4g} m/s, c0 {m.c0:.4g} m/s) is above "
                   f"{MACH_WARN:g}: weakly compressible SPH needs density errors ~ Mach^2 to "
                   f"stay small; raise fluid.c0 or lower fluid.mach")
    st = case.surface_tension
    if st.enabled and (case.density_diffusion.enabled or case.particles.density != "continuity"):
        what = ("density_diffusion.enabled = true" if case.density_diffusion.enabled else
                f"particles.density = \"{case.particles.density}\"")
        out.append(f"surface_tension with {what}: validated only with continuity density "
                   f"and no density diffusion; with {what} the validation's drops shed "
                   f"particles (docs/physics.md#surface-tension)")
    if not (np.isfinite(m.eos_params).all() and np.isfinite(m.params).all()):
        out.append(f"fluid.c0 = {m.c0:g} m/s: the equation of state's stiffness rho0 c0^2 "
                   f"overflows (not finite): every pressure will be inf or nan")
    return out


def check_report(case: Case, run_dir: Path | None = None) -> dict:
    """The numbers of `sphcli check`. Raises ResourceError (before building any particle)
    if the run would need more memory than this machine has available."""
    m = derive(case)
    count = count_particles(case, m)
    n = count.n
    mem = case_memory(case, m, count.low)
    avail = available_memory()
    msg = memory_error(count, mem, avail)
    if msg:
        raise ResourceError(msg)
    g = float(np.linalg.norm(m.gravity))
    t = case.time
    # Before the run, |v|max and |a|max are estimated by the Mach estimate's speed and |g|.
    speed, source = mach_speed(case, m)
    lim = SCHEMES[case.solver.scheme].dt_limits(case, m, speed, g)  # the scheme's limits
    dt = t.dt if t.dt is not None else min(lim.values())
    steps = math.ceil(t.end / dt)
    if t.max_steps:
        steps = min(steps, t.max_steps)
    frames, output_bytes = output_estimate(case, n)
    warnings = check_warnings(case, m, lim)
    note, _ = output_warning(case, n, run_dir or Path("runs") / case.meta.name)
    if note:
        warnings.append(note)
    nb_lt, nb_le = lattice_neighbour_counts(m.dim, case.particles.h_over_dx)
    return {
        "case": case.meta.name, "dimension": m.dim, "particles": n, "dx": m.dx, "H": m.H,
        "h": m.h, "h_over_dx": case.particles.h_over_dx, "kernel": case.particles.kernel,
        "search": m.search if case.solver.scheme == "wcsph" else "full",  # DFSPH: its own
        "scheme": case.solver.scheme,
        "neighbours_per_particle_lattice": m.lattice_neighbours,
        "neighbours_r_lt_H": nb_lt, "neighbours_r_le_H": nb_le,
        "mass": m.mass, "rho0": m.rho0, "c0": m.c0, "v_ref": m.v_ref,
        "mach": speed / m.c0, "mach_speed": speed, "mach_source": source,
        "eos": case.fluid.eos, "monaghan_alpha": m.alpha,
        "dt_limits": lim, "dt": dt, "dt_fixed": t.dt is not None,
        "estimated_steps": steps, "estimated_particle_steps": steps * n,
        "frames": frames, "memory_bytes": mem.total,
        "memory": {"baseline_bytes": mem.base, "per_particle_bytes": mem.per_particle,
                   "per_particle": mem.parts, "grid_bytes": mem.grid,
                   "compiling": mem.cold, "available_bytes": avail},
        "particles_exact": count.exact,
        "output_bytes_uncompressed": output_bytes,
        "blocks_rounded": block_rounding(case),
        "regions": region_volumes(case),
        "models": selected_models(case),
        "expressions": case_expressions(case),
        "warnings": warnings,
    }


def format_si(x: float, unit: str) -> str:
    """x with an SI prefix (k, M, G) and three significant digits: `4.2 MB`."""
    for f, p in ((1e15, "P"), (1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= f:
            return f"{x / f:.3g} {p}{unit}"
    return f"{x:.3g} {unit}"


def format_check(r: dict) -> str:
    lim = r["dt_limits"]
    lines = [
        f"case {r['case']}: valid",
        f"  particles            {r['particles']} ({r['dimension']}D)",
        f"  dx, H, h             {r['dx']:g} m, {r['H']:g} m ({r['h_over_dx']:g} dx), "
        f"{r['h']:g} m",
        f"  scheme               {r['scheme']}",
        f"  kernel, search       {r['kernel']}, {r['search']} stencil",
        f"  neighbours/particle  {r['neighbours_r_lt_H']} with r < H, "
        f"{r['neighbours_r_le_H']} with r <= H (initial lattice, itself excluded)",
        f"  mass                 {r['mass']:.6g} kg",
        f"  c0, Mach             {r['c0']:.4g} m/s, {r['mach']:.3g} "
        f"({r['mach_speed']:.4g} m/s: {r['mach_source']})",
        f"  eos                  {r['eos']}",
        f"  dt limits            cfl {lim['cfl']:.3e} s, force {lim['force']:.3e} s, "
        f"viscous {lim['viscous']:.3e} s"
        + (f", capillary {lim['capillary']:.3e} s" if "capillary" in lim else ""),
        f"  dt                   {r['dt']:.3e} s ({'fixed' if r['dt_fixed'] else 'adaptive; '}"
        f"{'' if r['dt_fixed'] else 'estimated with |v| = the Mach speed, |a| = |g|'})",
        f"  steps (estimated)    {r['estimated_steps']} "
        f"({format_si(r['estimated_particle_steps'], 'particle-steps')})",
        f"  frames               {r['frames']}",
        f"  memory               {format_si(r['memory_bytes'], 'B')} peak (baseline "
        f"{format_si(r['memory']['baseline_bytes'], 'B')}"
        f"{' with compiling the passes' if r['memory']['compiling'] else ''} + "
        f"{r['memory']['per_particle_bytes']} B/particle + cell grid); "
        + (f"{format_si(r['memory']['available_bytes'], 'B')} available"
           if r['memory']['available_bytes'] is not None else "available unknown"),
        f"  output               {format_si(r['output_bytes_uncompressed'], 'B')} uncompressed",
        "models",
    ]
    lines += [f"  {k:<20} {v}" for k, v in r["models"].items()]
    if r["expressions"]:
        lines.append("expressions")
        width = max(20, *map(len, r["expressions"]))
        lines += [f"  {k:<{width}} {v}" for k, v in r["expressions"].items()]
    if r["blocks_rounded"]:
        lines.append("blocks filled with a whole number of spacings dx (not as asked)")
        lines += [f"  {format_block_rounding(k, b)}" for k, b in r["blocks_rounded"].items()]
    if r.get("regions"):
        lines.append("fluid regions (exact volume; filled: particles x dx^dim, before "
                     "overlaps and bodies)")
        lines += [f"  {format_region_volume(k, b, r['dimension'])}"
                  for k, b in r["regions"].items()]
    lines += [f"warning: {w}" for w in r["warnings"]]
    return "\n".join(lines)

