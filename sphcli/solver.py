"""One weakly compressible SPH step over the particle arrays (design: grid -> density ->
EOS -> forces -> integrate -> collisions -> dt), with per-phase wall-time counters."""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from sphcli import compile as compiler
from sphcli.bodies import BodySet, attached_particle_loads, place_attached
from sphcli.grid import SEARCH_MODES, NeighbourGrid, permute, permute_columns, wrap_positions
from sphcli.integrate import (INTEGRATORS, correct, drift, dt_limits, kick, kick_density,
                              max_speeds, shift, transport_kick)
from sphcli.model import Model
from sphcli.physics import fused

PHASES = ("neighbours", "density", "forces", "integrate")


def list_capacity(lattice_neighbours: float) -> int:
    """Initial neighbour-list capacity: twice the lattice's neighbours (grown on overflow)."""
    return max(16, int(2 * lattice_neighbours) + 8)


def state_bytes(dim: int, lattice_neighbours: float, transport: bool = False) -> int:
    """Memory per particle of a Solver's arrays (for `sphcli check`): pos, vel (each with a
    swap buffer), acc, dvel; rho (and swap), near (2), aux; ids (and swap), cnt, the grid's
    cells and order; kind (and swap); the neighbour list (uint32); with the transport
    velocity, dvt (and swap) and the background push."""
    return (8 * ((9 if transport else 6) * dim + 2 + 2 + fused.N_AUX) + 8 * (2 + 1 + 2) + 2
            + 4 * list_capacity(lattice_neighbours))


class BlowUp(RuntimeError):
    """The state stopped being finite: the run cannot go on."""


class Solver:
    """Owns the particle arrays, kept in cell order; ids map them back to particles."""

    def __init__(self, model: Model, pos: np.ndarray, vel: np.ndarray,
                 kind: np.ndarray | None = None, *, threads: int,
                 integrator: str = "symplectic_euler", cfl: float = 0.25, force: float = 0.25,
                 viscous: float = 0.125, dt_fixed: float | None = None,
                 body_of: np.ndarray | None = None):
        self.model = model
        self.threads = threads
        numba.set_num_threads(threads)
        self.mod = compiler.load(model.combination)
        mode = model.search
        self._split = SEARCH_MODES[mode].groups
        self._density = getattr(self.mod, f"density_{mode}")
        self._forces = getattr(self.mod, f"forces_{mode}")
        self._radial = getattr(self.mod, f"radial_{mode}")
        self._walls_pass = getattr(self.mod, f"walls_{mode}")
        self._shift = getattr(self.mod, f"shift_{mode}")
        self._divergence = getattr(self.mod, f"divergence_{mode}")
        self._transport = getattr(self.mod, f"transport_{mode}")
        self._integrator = INTEGRATORS[integrator]
        self.coeffs = (cfl, force, viscous)
        self.dt_fixed = dt_fixed
        n = pos.shape[1]
        self.n = n
        self.pos = np.ascontiguousarray(pos, dtype=np.float64)
        self.vel = np.ascontiguousarray(vel, dtype=np.float64)
        self.kind = (np.zeros(n, dtype=np.int8) if kind is None
                     else np.ascontiguousarray(kind, dtype=np.int8))
        self.ids = np.arange(n, dtype=np.int64)
        # Summation density is recomputed every step; continuity density is state.
        self._continuity = model.combination.continuity
        self.rho = np.full(n, model.rho0)
        self._swap = {name: np.empty_like(getattr(self, name))
                      for name in ("pos", "vel", "kind", "ids", "rho")}
        self.acc = np.zeros_like(self.pos)
        self.dvel = np.zeros_like(self.pos)
        # Transport velocity: v + dvt carries the particles; dvt is state (the next force
        # evaluation's correction term needs it), the background push accb is not.
        if model.transport:
            self.dvt = np.zeros_like(self.pos)
            self._swap["dvt"] = np.empty_like(self.pos)
            self._accb = np.zeros_like(self.pos)
        # Walls of boundary particles: the velocities the viscous terms see (no slip).
        self._walls = bool((self.kind != 0).any())
        if self._walls:
            self.vv = np.zeros_like(self.pos)
            self._vsum = np.zeros_like(self.pos)
            self._psum = np.zeros(n)
            self._wsum = np.zeros(n)
        # Bodies: collisions for all; boundary particles that belong to one (body_of >= 0,
        # by particle id) are placed from its pose every step, ref their offset from its
        # pivot at t = 0.
        self.bodies = (BodySet(model.bodies, model.dim, model.gravity, model.mass)
                       if any(b.planes.shape[0] for b in model.bodies) else None)
        self.body_of = (np.full(n, -1, dtype=np.int64) if body_of is None
                        else np.ascontiguousarray(body_of, dtype=np.int64))
        self._attached = bool((self.body_of >= 0).any())
        if self._attached:
            pivots = np.array([b.motion.pivot for b in model.bodies])
            self._ref = np.ascontiguousarray(
                self.pos - pivots[np.maximum(self.body_of, 0)].T)
        self.near = np.zeros((2, n))
        self.aux = np.zeros((fused.N_AUX, n))
        self.cnt = np.zeros(n, dtype=np.int64)
        self.nl = np.zeros((n, list_capacity(model.lattice_neighbours)), dtype=np.uint32)
        self.grid = NeighbourGrid(model.grid, n)
        g = model.grid
        self._per = g.periodic
        self._box = g.box
        self._lower = np.asarray(g.lower, dtype=np.float64)
        self.params = model.params
        self.t = 0.0
        self.steps = 0
        self.dt = 0.0
        self.penetrations = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = dict.fromkeys(PHASES, 0.0)
        self._groups = None
        self._have_forces = False
        compiler.notice_if_cold(self.mod, self._passes_used())

    def _passes_used(self) -> list[str]:
        """The names of the generated passes this solver calls (what a run compiles)."""
        m = self.model
        mode = m.search
        used = [f"density_{mode}", "eos_pass", f"forces_{mode}"]
        for on, name in ((self._walls, "walls"), (m.transport, "transport"),
                         (m.radial_gain > 0.0, "radial"), (m.shifting > 0.0, "shift"),
                         (self._continuity, "divergence")):
            if on:
                used.append(f"{name}_{mode}")
        return used

    @property
    def p(self) -> np.ndarray:
        return self.aux[fused.AUX_P]

    # -- phases ---------------------------------------------------------------------------
    def _sort(self):
        order = self.grid.sort(self.pos)
        for name in ("pos", "vel", "dvt") if self.model.transport else ("pos", "vel"):
            a, out = getattr(self, name), self._swap[name]
            permute_columns(a, order, out)
            setattr(self, name, out)
            self._swap[name] = a
        for name in ("kind", "ids", "rho") if self._continuity else ("kind", "ids"):
            a, out = getattr(self, name), self._swap[name]
            permute(a, order, out)
            setattr(self, name, out)
            self._swap[name] = a
        self._groups = self._split(self.grid.cell_start, self.model.grid.dims, self.threads,
                                   self.model.dim)

    def _density_eos(self):
        m = self.model
        g = self.grid
        while True:
            longest = self._density(self.pos, g.cell_start, m.grid.dims, self._per, self._box,
                                    self._groups, self.params, self.rho, self.near, self.nl,
                                    self.cnt)
            if longest <= self.nl.shape[1]:
                break
            # More neighbours than the lists hold (strong compression, clustering): grow
            # them and repeat; nothing was lost but the time of one pass.
            self.nl = np.zeros((self.n, int(longest * 1.25) + 8), dtype=np.uint32)
        self.mod.eos_pass(self.rho, self.near, m.eos_params, self.params, self.aux)

    def _accelerations(self):
        m = self.model
        g = self.grid
        vel = self.vel
        if self._walls:
            self._walls_pass(self.pos, self.vel, self.kind, self.aux, self.rho, m.gravity,
                             m.eos_params, g.cell_start, m.grid.dims, self._per, self._box,
                             self._groups, self.params, self.nl, self.cnt, self._vsum,
                             self._psum, self._wsum, self.vv)
            vel = self.vv
        self._forces(self.pos, vel, self.aux, g.cell_start, m.grid.dims, self._per,
                     self._box, self._groups, self.params, m.gravity, self.nl, self.cnt,
                     self.acc)
        if m.transport:
            self._transport(self.pos, self.vel, self.dvt, self.aux, g.cell_start, m.grid.dims,
                            self._per, self._box, self._groups, self.params, self.nl,
                            self.cnt, self.acc, self._accb)

    def compute(self):
        """Neighbours, density, pressure and accelerations at the current positions."""
        t0 = time.perf_counter()
        self._sort()
        t1 = time.perf_counter()
        self._density_eos()
        t2 = time.perf_counter()
        self._accelerations()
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
        if not self._continuity:
            return
        m = self.model
        drho = self.aux[fused.AUX_DRHO]
        self._divergence(self.pos, self.vel, self.grid.cell_start, m.grid.dims, self._per,
                         self._box, self._groups, self.params, self.nl, self.cnt, drho)
        kick_density(self.rho, drho, dt)

    def velocity_corrections(self, dt: float) -> None:
        """Radial-velocity averaging and dissipation (spec 5.2), after a kick."""
        m = self.model
        if m.radial_gain <= 0.0 and m.dissipation <= 0.0:
            return
        if m.radial_gain > 0.0:
            self._radial(self.pos, self.vel, self.grid.cell_start, m.grid.dims, self._per,
                         self._box, self._groups, self.params, self.nl, self.cnt, self.dvel)
        else:
            self.dvel[:] = 0.0
        correct(self.vel, self.dvel, self.kind, 1.0 - m.dissipation * dt)

    def drift(self, dt: float, kick_dt: float) -> None:
        """x <- x + dt v; with the transport velocity, also + dt dvt, dvt = kick_dt a_b
        (the background pressure's kick over the integrator's last velocity kick)."""
        drift(self.pos, self.vel, dt)
        if self.model.transport:
            transport_kick(self.dvt, self._accb, self.kind, kick_dt)
            drift(self.pos, self.dvt, dt)

    def shift(self, dt: float) -> None:
        """Particle shifting along -grad C (off unless the case asks for it). Uses the
        lists and densities of the last force evaluation."""
        m = self.model
        if m.shifting <= 0.0:
            return
        g = self.grid
        self._shift(self.pos, self.aux, g.cell_start, m.grid.dims, self._per, self._box,
                    self._groups, self.params, self.nl, self.cnt, self.dvel)
        shift(self.pos, self.vel, self.dvel, self.kind, m.shifting * m.h * dt)

    def constrain(self, dt: float) -> None:
        """After a drift to t + dt: periodic wrap; bodies to their poses at t + dt (free
        ones kicked by the loads of the last force evaluation), their boundary particles
        placed, and the fluid's collisions with them."""
        if self._per.any():
            wrap_positions(self.pos, self._lower, self.model.grid.length, self._per)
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

    # -- the step ---------------------------------------------------------------------------
    def next_dt(self) -> float:
        self.vmax, self.amax = max_speeds(self.vel, self.acc, self.kind)
        if not (math.isfinite(self.vmax) and math.isfinite(self.amax)):
            raise BlowUp(f"non-finite velocity or acceleration at step {self.steps}, "
                         f"t = {self.t:.6g} s")
        if self.dt_fixed is not None:
            return self.dt_fixed
        m = self.model
        lim = dt_limits(m.h, m.c0, self.vmax, self.amax, m.nu_eff, *self.coeffs)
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
        self.t += dt
        self.dt = dt
        self.steps += 1
        return dt

    # -- views in particle-id order, for output ---------------------------------------------
    def by_id(self, a: np.ndarray) -> np.ndarray:
        out = np.empty_like(a)
        out[..., self.ids] = a
        return out

    def frame(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Points (n, dim) and the output fields, in particle-id order."""
        fields = {"velocity": self.by_id(self.vel).T, "density": self.by_id(self.rho),
                  "pressure": self.by_id(self.p), "id": np.arange(self.n, dtype=np.int64),
                  "kind": self.by_id(self.kind)}
        return self.by_id(self.pos).T, fields
