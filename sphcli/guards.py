"""Blow-up detection: the run stops as soon as its state cannot be a solution of the model.

A weakly compressible SPH run that goes unstable does not always become non-finite at once:
with a fixed time step above the acoustic limit the velocities grow by a factor each step
(1e21 m/s after a second of a dam break) long before they overflow. So besides non-finite
values the guard bounds what the model can produce:

  speed    |v| of a fluid particle <= SPEED_C0 c0 + sqrt(2 |g| L), L the domain's diagonal.
           Weak compressibility needs speeds well below c0 (Mach <= 0.1-0.3); the pressure
           a state of the equation of state can exert accelerates fluid to about c0 at most
           (a tension of -B = -rho0 c0^2 / gamma gives sqrt(2 B / rho0) < c0, and a
           compression that gives more is itself out of the model), and gravity adds at
           most the free fall over the whole box, sqrt(2 |g| L). Several c0 beyond that is
           no flow the model describes: the integration diverged.
  density  rho / rho0 - 1 <= DENSITY_EXCESS for the fluid, and rho > 0. Bernoulli gives a
           compression drho / rho0 ~ M^2 / 2 for a local Mach number M, 1/2 for M = 1: a
           compression past 1/2 needs a supersonic flow. Only compression is bounded: a
           summation density falls to a fraction of rho0 at a free surface or a lone
           splash particle (fewer neighbours, not expansion), so |rho / rho0 - 1| would
           fire on healthy runs.
  finite   positions, velocities and densities of every particle, accelerations of the
           fluid.

The check is one parallel numba pass (no fastmath: it must see NaN) that counts the
particles out of bounds; only when the count is not zero are they looked at one by one, to
name them in the error. The guard also keeps a copy of the last state that passed (see
`Guard.snapshot`), which the run writes as its final frame.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphcli.bounds import count_bad, scan
from sphcli.integrate import dt_limits

__all__ = ["BlowUp", "DENSITY_EXCESS", "SPEED_C0", "Guard", "count_bad", "scan", "speed_bound"]

SPEED_C0 = 5.0  # multiples of c0 in the speed bound (see the module docstring)
DENSITY_EXCESS = 0.5  # the largest rho / rho0 - 1 of the fluid (local Mach 1)
MAX_NAMED = 3  # particles named in the error message
# Steps between copies of the last good state (see Guard.snapshot): a copy costs about as
# much as the check (the bodies' state is copied in Python), so every 5th step keeps both
# near 1 % of a step; the final frame of a failed run is then 1 to 5 steps before the failure.
SNAPSHOT_EVERY = 5


class BlowUp(RuntimeError):
    """The state left what the model can produce: the run cannot go on."""


def speed_bound(c0: float, gravity: np.ndarray, diagonal: float) -> float:
    """SPEED_C0 c0 + sqrt(2 |g| L): no fluid particle of a healthy run is faster."""
    return SPEED_C0 * c0 + math.sqrt(2.0 * float(np.linalg.norm(gravity)) * diagonal)


@dataclass(frozen=True)
class Context:
    """What a likely-cause rule sees: the model, the step settings and the last good state's
    dt limits and speeds."""

    model: object
    dt_fixed: float | None
    coeffs: tuple[float, float, float]  # cfl, force, viscous
    limits: dict  # dt_limits at the last state that passed
    vmax: float  # at the last state that passed
    eos_finite: bool


def _cause_eos(c: Context) -> str | None:
    if c.eos_finite:
        return None
    return (f"fluid.c0 = {c.model.c0:.4g} m/s: the equation of state's stiffness "
            f"rho0 c0^2 overflows (not finite), so every pressure is inf or nan; give a c0 "
            f"near 10 x the flow's speed")


def _cause_fixed_dt(c: Context) -> str | None:
    if c.dt_fixed is None:
        return None
    lim = min(c.limits.values())
    if c.dt_fixed <= lim:
        return None
    name = min(c.limits, key=c.limits.get)
    return (f"the fixed time.dt = {c.dt_fixed:.4g} s is {c.dt_fixed / lim:.3g} x the "
            f"{name} limit {lim:.4g} s: remove time.dt (adaptive stepping) or set it below "
            f"{lim:.3g} s")


def _cause_mach(c: Context) -> str | None:
    m = c.model
    mach = max(m.mach, c.vmax / m.c0)
    if mach <= 0.3:
        return None
    return (f"the Mach number is {mach:.3g} (v_ref {m.v_ref:.4g} m/s, |v|max "
            f"{c.vmax:.4g} m/s at the last good state, c0 {m.c0:.4g} m/s); weakly "
            f"compressible SPH needs <= 0.1-0.3: raise fluid.c0 (or lower fluid.mach)")


def _cause_coefficients(c: Context) -> str | None:
    cfl, force, viscous = c.coeffs
    over = [f"time.{k} = {v:g} (usual <= {u:g})" for k, v, u in
            (("cfl", cfl, 0.4), ("force", force, 0.4), ("viscous", viscous, 0.25)) if v > u]
    if c.dt_fixed is not None or not over:
        return None
    return "step coefficients above their stable range: " + ", ".join(over)


# The likely causes, most specific first; every one that applies is named.
CAUSES: tuple[Callable[[Context], str | None], ...] = (
    _cause_eos, _cause_fixed_dt, _cause_mach, _cause_coefficients)
UNKNOWN_CAUSE = ("no setting out of range: the step was within its limits (look at bodies "
                 "overlapping the fluid, or try a smaller time.cfl / time.force)")

_KIND_NAMES = {0: "fluid"}


class Guard:
    """The bounds of one run's state, the check, and the copy of the last good state."""

    def __init__(self, model, dt_fixed: float | None, coeffs: tuple[float, float, float]):
        self.model = model
        self.dt_fixed = dt_fixed
        self.coeffs = coeffs
        grid = model.grid
        extent = np.asarray(grid.dims[:model.dim] * grid.cell[:model.dim], dtype=np.float64)
        self.diagonal = float(np.linalg.norm(extent))
        self.vbound = speed_bound(model.c0, model.gravity, self.diagonal)
        self.v2max = self.vbound * self.vbound
        self.rho_hi = (1.0 + DENSITY_EXCESS) * model.rho0
        self.eos_finite = bool(np.isfinite(model.eos_params).all()
                               and np.isfinite(model.params).all())
        self.limits: dict = {}
        self.vmax = 0.0
        self.good: dict | None = None  # the last good state (see snapshot)
        self._since = SNAPSHOT_EVERY  # steps since the last snapshot

    # -- the check ------------------------------------------------------------------------
    def check(self, solver) -> tuple[float, float]:
        """(max |v| of all particles, max |a| of the fluid) of the solver's state, in the
        same pass that checks it: raise BlowUp if it is out of bounds; else remember the
        dt limits of this state (the message of a later failure names them)."""
        s = solver.state
        v2, a2, bad = scan(s.pos, s.vel, s.rho, solver.acc, s.kind, self.v2max, self.rho_hi)
        if bad:
            raise BlowUp(self.describe(solver))
        m = self.model
        self.vmax = vmax = math.sqrt(v2)
        amax = math.sqrt(a2)
        self.limits = dt_limits(m.h, m.c0, vmax, amax, m.nu_eff, *self.coeffs,
                                sigma=m.surface_tension, rho0=m.rho0)
        return vmax, amax

    def describe(self, solver) -> str:
        """The error: when, which particles and why, the dt in force and the likely cause."""
        s = solver.state
        pos, vel, rho, acc, fluid = s.pos, s.vel, s.rho, solver.acc, s.kind == 0
        with np.errstate(invalid="ignore", over="ignore"):
            v = np.sqrt((vel * vel).sum(axis=0))
            reasons = {
                "non-finite position": ~np.isfinite(pos).all(axis=0),
                "non-finite velocity": ~np.isfinite(vel).all(axis=0),
                "non-finite density": ~np.isfinite(rho),
                "non-finite acceleration": fluid & ~np.isfinite(acc).all(axis=0),
                f"|v| > {self.vbound:.4g} m/s": fluid & np.isfinite(v) & (v > self.vbound),
                f"rho/rho0 - 1 > {DENSITY_EXCESS:g}": fluid & np.isfinite(rho)
                & (rho > self.rho_hi),
                "rho <= 0": fluid & (rho <= 0.0),
            }
        counts = {r: int(mask.sum()) for r, mask in reasons.items() if mask.any()}
        any_bad = np.logical_or.reduce(list(reasons.values()))
        slots = np.flatnonzero(any_bad)
        # The worst first: non-finite, then the fastest.
        key = np.where(np.isfinite(v[slots]) & np.isfinite(pos[:, slots]).all(axis=0),
                       -v[slots], -np.inf)
        named = []
        for j in slots[np.argsort(key, kind="stable")][:MAX_NAMED]:
            why = ", ".join(r for r, mask in reasons.items() if mask[j])
            where = ", ".join(f"{x:.4g}" for x in pos[:, j])
            kind = _KIND_NAMES.get(int(s.kind[j]), "boundary")
            named.append(f"particle {int(s.ids[j])} ({kind}) at ({where}) m, |v| {v[j]:.3g} "
                         f"m/s, rho {rho[j]:.5g} kg/m^3 [{why}]")
        m = self.model
        return "; ".join([
            f"blow-up at step {s.steps}, t = {s.t:.6g} s: {slots.size} of {s.n} particles out "
            f"of bounds (" + ", ".join(f"{n} {r}" for r, n in counts.items()) + ")",
            *named, self.dt_note(), "likely cause: " + self.likely_cause(),
            f"bounds: |v| <= {SPEED_C0:g} c0 + sqrt(2 |g| L) = {self.vbound:.4g} m/s (c0 "
            f"{m.c0:.4g} m/s, L = {self.diagonal:.4g} m the domain diagonal), rho/rho0 - 1 <= "
            f"{DENSITY_EXCESS:g}"])

    def _limits(self) -> tuple[dict, str]:
        """The dt limits of the last good state, or at rest (|v| = 0, |a| = |g|)."""
        if self.limits:
            return self.limits, "at the last good state"
        m = self.model
        return (dt_limits(m.h, m.c0, 0.0, float(np.linalg.norm(m.gravity)), m.nu_eff,
                          *self.coeffs, sigma=m.surface_tension, rho0=m.rho0),
                "at rest (no state passed)")

    def dt_note(self) -> str:
        m = self.model
        lim, at = self._limits()
        at_rest = self.coeffs[0] * m.h / m.c0
        limits = (f"cfl {lim['cfl']:.3g} s (time.cfl h / (c0 + |v|max), {at_rest:.3g} s at "
                  f"rest), force {lim['force']:.3g} s, viscous {lim['viscous']:.3g} s"
                  + (f", capillary {lim['capillary']:.3g} s" if "capillary" in lim else "")
                  + f" {at}")
        if self.dt_fixed is not None:
            return f"dt in force: fixed time.dt = {self.dt_fixed:.4g} s; limits {limits}"
        return f"dt in force: adaptive, the smallest of the limits {limits}"

    def likely_cause(self) -> str:
        ctx = Context(self.model, self.dt_fixed, self.coeffs,
                      self._limits()[0],
                      self.vmax, self.eos_finite)
        found = [msg for rule in CAUSES if (msg := rule(ctx)) is not None]
        return "; ".join(found) or UNKNOWN_CAUSE

    # -- the last good state ----------------------------------------------------------------
    def snapshot(self, solver) -> None:
        """Copy the state that just passed the check (every SNAPSHOT_EVERY-th call): the
        particle arrays (in their current slot order, with ids), the clock, the bodies.
        Preallocated buffers (np.copyto: a parallel kernel's start costs more at these
        sizes)."""
        self._since += 1
        if self._since < SNAPSHOT_EVERY:
            return
        self._since = 0
        s = solver.state
        g = self.good
        if g is None:
            g = self.good = {name: np.empty_like(getattr(s, name)) for name in _arrays(s)}
        for name in _arrays(s):
            np.copyto(g[name], getattr(s, name))
        g["clock"] = (s.t, s.steps, s.dt, solver.penetrations)
        b = solver.bodies
        g["bodies"] = None if b is None else {k: _copied(getattr(b, k)) for k in _BODY_STATE}

    def restore(self, solver) -> bool:
        """Put the last good state back into the solver (False if there is none); its
        densities, pressures and accelerations are recomputed from it."""
        g = self.good
        if g is None:
            return False
        s = solver.state
        for name in _arrays(s):
            np.copyto(getattr(s, name), g[name])
        s.t, s.steps, s.dt, solver.penetrations = g["clock"]
        if g["bodies"] is not None:
            for k, val in g["bodies"].items():
                setattr(solver.bodies, k, _copied(val))
        return True


def _copied(value):
    """A copy of a body's state value that shares nothing mutable with it: arrays, lists
    and dataclass instances (a Pose) are copied, numbers and None kept (copy.deepcopy does
    the same at a few times the cost, which counts at every step)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return [_copied(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = copy.copy(value)
        for f in dataclasses.fields(value):
            setattr(out, f.name, _copied(getattr(value, f.name)))
        return out
    return value


def _arrays(s) -> tuple[str, ...]:
    """The state arrays a snapshot copies."""
    return ("pos", "vel", "rho", "kind", "ids") + (("dvt",) if s.dvt is not None else ())


# What a BodySet changes as it steps (sphcli.bodies.BodySet).
_BODY_STATE = ("poses", "L", "Xs", "Rs", "Vs", "Ws", "impulse", "angular_impulse",
               "elapsed", "last_force", "last_torque", "penetrations")
