"""One weakly compressible SPH step over the particle arrays (design: grid -> density ->
EOS -> forces -> integrate -> collisions -> dt), with per-phase wall-time counters.

The Solver composes three parts and owns the order in which they act:
  state       sphcli.particles.ParticleState: the arrays in cell order and the clock (what
              a checkpoint saves);
  neighbours  sphcli.neighbours.Neighbours: grid, sort, work split, neighbour lists;
  passes      sphcli.passes.Passes: the compiled passes and their work arrays.
Bodies and the integrator act through the pieces below (kick, drift, constrain, ...).
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from sphcli import compile as compiler
from sphcli.bodies import (
    BodySet,
    attached_particle_loads,
    place_attached,
    place_normals,
    slip_normals,
    wall_penetrations,
)
from sphcli.guards import BlowUp, Guard
from sphcli.integrate import (
    INTEGRATORS,
    correct,
    drift,
    dt_limits,
    kick,
    kick_density,
    shift,
    transport_kick,
)
from sphcli.model import Model
from sphcli.neighbours import Neighbours, list_capacity
from sphcli.particles import ParticleState
from sphcli.passes import Passes
from sphcli.physics import layout
from sphcli.state import FLUID

__all__ = ["PHASES", "BlowUp", "Solver", "list_capacity"]

PHASES = ("neighbours", "density", "forces", "integrate")


class Solver:
    """Advances a ParticleState; ids map its cell-ordered arrays back to particles."""

    def __init__(self, model: Model, pos: np.ndarray, vel: np.ndarray,
                 kind: np.ndarray | None = None, *, threads: int,
                 integrator: str = "symplectic_euler", cfl: float = 0.25, force: float = 0.25,
                 viscous: float = 0.125, dt_fixed: float | None = None,
                 body_of: np.ndarray | None = None, rho: np.ndarray | None = None):
        self.model = model
        self.threads = threads
        numba.set_num_threads(threads)
        self.state = ParticleState.initial(pos, vel, kind, model.rho0,
                                           transport=model.transport,
                                           continuity=model.combination.continuity,
                                           rho=rho)
        n = self.state.n
        self.n = n
        # continuity density stops at rho0 where negative pressure is clamped (integrate.
        # kick_density says why)
        self.density_floor = (model.rho0 if model.eos_params.clamp != 0.0
                              else -math.inf)
        self.neighbours = Neighbours(model.grid, model.search, n, threads, model.dim,
                                     model.lattice_neighbours)
        self.passes = Passes(model, n, walls=bool((self.state.kind != 0).any()))
        self._integrator = INTEGRATORS[integrator]
        self.coeffs = (cfl, force, viscous)
        self.dt_fixed = dt_fixed
        # Blow-up detection (sphcli.guards): checked at the start of every step and before
        # every frame; it keeps a copy of the last state that passed.
        self.guard = Guard(model, dt_fixed, self.coeffs)
        self._init_bodies(body_of)
        self.penetrations = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = dict.fromkeys(PHASES, 0.0)
        self._have_forces = False
        compiler.notice_if_cold(self.mod, self.passes.used())

    def _init_bodies(self, body_of) -> None:
        """The bodies (collisions; boundary particles that belong to one, placed from its
        pose) and the free-slip normals of their walls."""
        model = self.model
        # Bodies: collisions for all; boundary particles that belong to one (body_of >= 0,
        # by particle id) are placed from its pose every step, ref their offset from its
        # pivot at t = 0.
        self.bodies = (BodySet(model.bodies, model.dim, model.gravity, model.mass)
                       if any(b.planes.shape[0] for b in model.bodies) else None)
        self.body_of = (np.full(self.n, -1, dtype=np.int64) if body_of is None
                        else np.ascontiguousarray(body_of, dtype=np.int64))
        self._attached = bool((self.body_of >= 0).any())
        if self._attached:
            pivots = np.array([b.motion.pivot for b in model.bodies])
            self._ref = np.ascontiguousarray(
                self.state.pos - pivots[np.maximum(self.body_of, 0)].T)
        # Free-slip walls: the wall normals of their boundary particles in the bodies'
        # reference frame (by particle id), turned with the bodies into the passes' normals
        # after every sort (zero normals: no slip).
        self._slip_ref = None
        if self._attached and any(b.slip == "free" and b.layers > 0 for b in model.bodies):
            g = model.grid
            self._slip_ref = slip_normals(model.bodies, self.state.pos, self.body_of,
                                          g.lower, np.asarray(g.lower) + g.length[:model.dim],
                                          g.periodic[:model.dim].astype(bool), model.dx)

    # -- the state and work arrays, as the run loop, writers and tests read them -----------
    pos = property(lambda self: self.state.pos)
    vel = property(lambda self: self.state.vel)
    rho = property(lambda self: self.state.rho)
    kind = property(lambda self: self.state.kind)
    ids = property(lambda self: self.state.ids)
    dvt = property(lambda self: self.state.dvt)
    acc = property(lambda self: self.passes.acc)
    aux = property(lambda self: self.passes.aux)
    near = property(lambda self: self.passes.near)
    params = property(lambda self: self.passes.params)
    mod = property(lambda self: self.passes.mod)
    grid = property(lambda self: self.neighbours.grid)
    nl = property(lambda self: self.neighbours.nl)
    cnt = property(lambda self: self.neighbours.cnt)

    @property
    def p(self) -> np.ndarray:
        return self.passes.aux[layout.AUX_P]

    @property
    def t(self) -> float:
        return self.state.t

    @t.setter
    def t(self, value: float) -> None:  # the run loop snaps t to output times
        self.state.t = value

    @property
    def steps(self) -> int:
        return self.state.steps

    @property
    def dt(self) -> float:
        return self.state.dt

    # -- phases ---------------------------------------------------------------------------
    def compute(self):
        """Neighbours, density, pressure and accelerations at the current positions."""
        t0 = time.perf_counter()
        self.neighbours.sort(self.state)
        t1 = time.perf_counter()
        self.passes.density_eos(self.state, self.neighbours)
        if self._slip_ref is not None:
            place_normals(self.passes.normals, self.ids, self.body_of, self._slip_ref,
                          self.bodies.Rs)
        t2 = time.perf_counter()
        self.passes.accelerations(self.state, self.neighbours)
        t3 = time.perf_counter()
        self.timers["neighbours"] += t1 - t0
        self.timers["density"] += t2 - t1
        self.timers["forces"] += t3 - t2
        self._have_forces = True

    # -- pieces the integrators call --------------------------------------------------------
    def kick(self, dt: float) -> None:
        kick(self.vel, self.acc, self.kind, dt)

    def advance_density(self, dt: float) -> None:
        """Continuity density: rho += dt d rho/dt, d rho/dt from the current velocities at
        the current positions (after the kick, before the drift: integrating it with the
        old velocities, as a plain Euler step, makes sound waves grow)."""
        if not self.state.continuity:
            return
        kick_density(self.rho, self.passes.divergence(self.state, self.neighbours), dt,
                     self.density_floor)

    def velocity_corrections(self, dt: float) -> None:
        """Radial-velocity averaging and dissipation (spec 5.2), after a kick."""
        m = self.model
        if m.radial_gain <= 0.0 and m.dissipation <= 0.0:
            return
        dvel = self.passes.dvel
        if m.radial_gain > 0.0:
            self.passes.radial(self.state, self.neighbours)
        else:
            dvel[:] = 0.0
        correct(self.vel, dvel, self.kind, 1.0 - m.dissipation * dt)

    def drift(self, dt: float, kick_dt: float) -> None:
        """x <- x + dt v; with the transport velocity, also + dt dvt, dvt = kick_dt a_b
        (the background pressure's kick over the integrator's last velocity kick)."""
        drift(self.pos, self.vel, dt)
        if self.model.transport:
            transport_kick(self.dvt, self.passes.accb, self.kind, kick_dt)
            drift(self.pos, self.dvt, dt)

    def shift(self, dt: float) -> None:
        """Particle shifting along -grad C (off unless the case asks for it). Uses the
        lists and densities of the last force evaluation."""
        m = self.model
        if m.shifting <= 0.0:
            return
        grad = self.passes.concentration_gradient(self.state, self.neighbours)
        shift(self.pos, self.vel, grad, self.kind, m.shifting * m.h * dt)

    def constrain(self, dt: float) -> None:
        """After a drift to t + dt: periodic wrap; bodies to their poses at t + dt (free
        ones kicked by the loads of the last force evaluation), their boundary particles
        placed, and the fluid's collisions with them."""
        self.neighbours.wrap(self.pos)
        b = self.bodies
        if b is None:
            return
        loads = None
        if self._attached:
            loads = attached_particle_loads(b, self.pos, self.acc, self.ids, self.body_of,
                                            self.model.gravity)
        b.advance(self.t + dt, dt, loads)
        if self._attached:
            place_attached(self.pos, self.vel, self.ids, self.body_of, self._ref, b.Xs, b.Rs,
                           b.Vs, b.Ws)
        self.penetrations = b.collide(self.pos, self.vel, self.kind)

    def wall_penetrations(self) -> int:
        """Fluid particles deeper than dx/2 into a wall of boundary particles now (walls
        have no collision planes to count them: sphcli.bodies.walls)."""
        b = self.bodies
        if b is None or not any(s.wall is not None for s in b.specs):
            return 0
        return wall_penetrations(b, self.pos, np.nonzero(self.kind == FLUID)[0],
                                 self.model.dx)

    # -- the step ---------------------------------------------------------------------------
    def check(self) -> None:
        """Raise BlowUp (naming the particles, the dt in force and the likely cause) if the
        computed state is out of the model's bounds (sphcli.guards)."""
        self.vmax, self.amax = self.guard.check(self)

    def next_dt(self) -> float:
        self.check()
        self.guard.snapshot(self)
        if self.dt_fixed is not None:
            return self.dt_fixed
        m = self.model
        lim = dt_limits(m.h, m.c0, self.vmax, self.amax, m.nu_eff, *self.coeffs,
                        sigma=m.surface_tension, rho0=m.rho0)
        return min(lim.values())

    def step(self, dt_max: float = math.inf) -> float:
        """Advance one step of at most dt_max (so that output times are hit exactly)."""
        if not self._have_forces:
            self.compute()
        t0 = time.perf_counter()
        dt = min(self.next_dt(), dt_max)
        timers_before = sum(self.timers[p] for p in ("neighbours", "density", "forces"))
        self._have_forces = False
        self._integrator.step(self, dt)
        self._have_forces = self._integrator.leaves_forces
        # What the integrator spent on force evaluations is already counted there.
        inner = sum(self.timers[p] for p in ("neighbours", "density", "forces")) - timers_before
        self.timers["integrate"] += time.perf_counter() - t0 - inner
        self.state.t += dt
        self.state.dt = dt
        self.state.steps += 1
        return dt

    def scheme_state(self) -> tuple[dict, dict]:
        """What a checkpoint saves of the scheme beyond the state and work arrays: (arrays
        in slot order, JSON-able values). WCSPH has none."""
        return {}, {}

    def restore_scheme_state(self, arrays: dict, meta: dict, path) -> None:
        """Take back scheme_state's arrays and values from a checkpoint (path: for errors)."""

    def scheme_diagnostics(self) -> dict:
        """The scheme's own diagnostics.csv columns since the last frame (none for WCSPH;
        sphcli.schemes)."""
        return {}

    # -- views in particle-id order, for output ---------------------------------------------
    def by_id(self, a: np.ndarray) -> np.ndarray:
        return self.state.by_id(a)

    def frame(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Points (n, dim) and the output fields, in particle-id order."""
        fields = {"velocity": self.by_id(self.vel).T, "density": self.by_id(self.rho),
                  "pressure": self.by_id(self.p), "id": np.arange(self.n, dtype=np.int64),
                  "kind": self.by_id(self.kind)}
        return self.by_id(self.pos).T, fields
