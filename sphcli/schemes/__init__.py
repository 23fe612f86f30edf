"""The solution schemes a case picks with [solver] scheme (a registry): wcsph, the weakly
compressible solver (sphcli.solver.Solver, the default), and dfsph, divergence-free SPH
(sphcli.schemes.dfsph; docs/dfsph.md).

A Scheme builds its solver from the case and the model, refuses at parse time the case
keys that make no sense with it (check: a list of (key, test, why) rules, each a CaseError
naming the key), and names the diagnostics.csv columns it adds after WCSPH's.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Rule:
    """A case key the scheme refuses: key (dotted, as the error names it), bad(case) -> the
    offending value or None, why (the message), allowed (what may be set)."""

    key: str
    bad: Callable
    why: str
    allowed: str


@dataclass(frozen=True)
class Scheme:
    name: str
    doc: str
    build: Callable  # (case, model, init, threads) -> a solver
    rules: tuple[Rule, ...] = ()
    columns: tuple[str, ...] = ()  # diagnostics.csv columns added after WCSPH's
    # (case, model, |v|max, |a|max) -> the named time-step limits (s) at those values:
    # what `sphcli check` estimates the steps with
    dt_limits: Callable | None = None


# The diagnostics.csv columns DFSPH adds after WCSPH's (sphcli.schemes.dfsph computes them).
DFSPH_COLUMNS = ("density_iterations_mean", "density_iterations_max",
                 "divergence_iterations_mean", "divergence_iterations_max",
                 "density_error_mean", "density_error_mean_max", "density_error_max")


def _wcsph(case, model, init, threads):
    from sphcli.solver import Solver

    t = case.time
    return Solver(model, init.pos, init.vel, init.kind, threads=threads,
                  integrator=t.integrator, cfl=t.cfl, force=t.force, viscous=t.viscous,
                  dt_fixed=t.dt, body_of=init.body_of, rho=init.rho)


def _wcsph_dt(case, m, vmax, amax):
    from sphcli.integrate import dt_limits

    t = case.time
    return dt_limits(m.h, m.c0, vmax, amax, m.nu_eff, t.cfl, t.force, t.viscous,
                     sigma=m.surface_tension, rho0=m.rho0)


def _dfsph_dt(case, m, vmax, amax):
    """DFSPHSolver.next_dt's limits: CFL on the flow speed (no c0), the force limit and the
    viscous limit of the larger of the laminar nu and Monaghan's alpha c0 h / (2 (d + 2))."""
    import math

    t, v = case.time, case.viscosity
    lim = {"cfl": case.solver.dfsph.cfl * m.h / vmax if vmax > 0.0 else math.inf}
    lim["force"] = t.force * math.sqrt(m.h / amax) if amax > 0.0 else math.inf
    nu = max(v.laminar.nu, v.monaghan.alpha * m.c0 * m.h / (2.0 * (m.dim + 2)))
    lim["viscous"] = t.viscous * m.h * m.h / nu if nu > 0.0 else math.inf
    if m.surface_tension > 0.0:
        from sphcli.physics.capillary import capillary_dt

        lim["capillary"] = capillary_dt(m.rho0, m.h, m.surface_tension)
    return lim


def _dfsph(case, model, init, threads):
    from sphcli.schemes.dfsph import DFSPHSolver

    t, p, v = case.time, case.particles, case.viscosity
    return DFSPHSolver(model, init.pos, init.vel, init.kind, threads=threads,
                       settings=case.solver.dfsph, force=t.force, viscous=t.viscous,
                       dt_fixed=t.dt, body_of=init.body_of, nu=v.laminar.nu,
                       monaghan_alpha=v.monaghan.alpha, kernel=p.kernel,
                       density_kernel=p.density_kernel, gradient_kernel=p.gradient_kernel)


def _value(x, bad):
    return x if bad else None


_WHY = "not supported by DFSPH"


def _dfsph_rules() -> tuple[Rule, ...]:
    def on(key, get, bad, why, allowed):
        return Rule(key, lambda c: _value(get(c), bad(get(c))), why, allowed)

    return (
        on("particles.density", lambda c: c.particles.density, lambda x: x == "continuity",
           "continuity density integrates d rho/dt; DFSPH sums the density and solves for "
           "it", "\"mass\" or \"number\""),
        on("particles.gradient", lambda c: c.particles.gradient, lambda x: x != "symmetric",
           "DFSPH's pressure force is its own symmetric pair form", "\"symmetric\""),
        on("density_diffusion.enabled", lambda c: c.density_diffusion.enabled, bool,
           "density diffusion is a term of continuity's d rho/dt, which DFSPH does not "
           "integrate", "false"),
        on("near_pressure.enabled", lambda c: c.near_pressure.enabled, bool,
           "the near pressure is a stiff penalty of its own; the density solve keeps the "
           "particles apart", "false"),
        on("transport.enabled", lambda c: c.transport.enabled, bool,
           "the transport velocity's background pressure needs an equation of state",
           "false"),
        on("shifting.enabled", lambda c: c.shifting.enabled, bool, _WHY + " as built "
           "(shifting is not wired into its step)", "false"),
        on("viscosity.pse.nu_d", lambda c: c.viscosity.pse.nu_d, lambda x: x > 0.0,
           _WHY + " as built: use viscosity.laminar.nu", "0"),
        on("viscosity.radial_averaging.gain", lambda c: c.viscosity.radial_averaging.gain,
           lambda x: x > 0.0, _WHY + " as built: use viscosity.monaghan.alpha", "0"),
        on("viscosity.dissipation.rate", lambda c: c.viscosity.dissipation.rate,
           lambda x: x > 0.0, _WHY + " as built", "0"),
        on("forces.ambient_density", lambda c: c.forces.ambient_density, lambda x: x > 0.0,
           _WHY + " as built (buoyancy)", "0"),
        on("time.integrator", lambda c: c.time.integrator,
           lambda x: x != "symplectic_euler",
           "DFSPH has its own step (solves, kick, drift)", "\"symplectic_euler\""),
        on("time.cfl", lambda c: c.time.cfl, lambda x: x != 0.25,
           "time.cfl is WCSPH's sound-speed CFL number; DFSPH's is solver.dfsph.cfl (on "
           "the flow speed)", "0.25 (the default)"),
        on("container.slip", lambda c: c.container.slip, lambda x: x != "no",
           _WHY + " as built: its walls are no slip", "\"no\""),
    )


def _blocks_hydrostatic(case):
    for i, b in enumerate(case.blocks):
        if b.kind == "fluid" and b.pressure != "none":
            return i, b.pressure
    return None


def _bodies_slip(case):
    for i, b in enumerate(case.bodies):
        if b.slip != "no":
            return i, b.slip
    return None


def check(case, error) -> None:
    """Raise error(key, message, allowed) (a CaseError) for the first key the case's scheme
    refuses; the scheme's own keys' consistency too."""
    from sphcli.case.tomltext import toml_repr

    scheme = SCHEMES[case.solver.scheme]
    for r in scheme.rules:
        v = r.bad(case)
        if v is not None:
            raise error(r.key, f"{toml_repr(v)} with solver.scheme = "
                        f"{toml_repr(scheme.name)}: {r.why}", r.allowed)
    if scheme.name != "dfsph":
        return
    hit = _blocks_hydrostatic(case)
    if hit is not None:
        raise error(f"blocks.{hit[0]}.pressure", f"{toml_repr(hit[1])} with solver.scheme = "
                    "\"dfsph\": an initial pressure "
                    "compresses the lattice by the equation of state, which DFSPH has not: "
                    "the fluid starts at rest density and its pressure is solved for",
                    "\"none\"")
    hit = _bodies_slip(case)
    if hit is not None:
        raise error(f"bodies.{hit[0]}.slip", f"{toml_repr(hit[1])} with solver.scheme = "
                    "\"dfsph\": not supported by DFSPH as built: its walls are no slip", "\"no\"")
    d = case.solver.dfsph
    for key in ("min_iterations", "divergence_min_iterations"):
        if getattr(d, key) > d.max_iterations:
            raise error(f"solver.dfsph.{key}", f"{getattr(d, key)} is more than "
                        f"solver.dfsph.max_iterations = {d.max_iterations}",
                        f"<= {d.max_iterations}")


SCHEMES: dict[str, Scheme] = {
    s.name: s
    for s in (
        Scheme("wcsph", "weakly compressible SPH: an equation of state, dt from c0", _wcsph,
               dt_limits=_wcsph_dt),
        Scheme("dfsph", "divergence-free SPH (Bender & Koschier 2015, 2017): a density and "
               "a divergence solve per step, dt from the flow speed", _dfsph, _dfsph_rules(),
               DFSPH_COLUMNS, _dfsph_dt),
    )
}
