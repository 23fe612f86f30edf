"""One weakly compressible SPH step over the particle arrays (design: grid -> density ->
EOS -> forces -> integrate -> collisions -> dt), with per-phase wall-time counters."""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from sphcli import compile as compiler
from sphcli.containers import collide
from sphcli.grid import SEARCH_MODES, NeighbourGrid, permute, permute_columns
from sphcli.integrate import INTEGRATORS, dt_limits, max_speeds
from sphcli.model import Model
from sphcli.physics import fused

PHASES = ("neighbours", "density", "forces", "integrate")


class BlowUp(RuntimeError):
    """The state stopped being finite: the run cannot go on."""


class Solver:
    """Owns the particle arrays, kept in cell order; ids map them back to particles."""

    def __init__(self, model: Model, pos: np.ndarray, vel: np.ndarray, *,
                 threads: int, integrator: str = "symplectic_euler",
                 cfl: float = 0.25, force: float = 0.25, viscous: float = 0.125,
                 dt_fixed: float | None = None):
        self.model = model
        self.threads = threads
        numba.set_num_threads(threads)
        self.mod = compiler.load(model.combination)
        self._split = SEARCH_MODES[model.search].groups
        self._density = getattr(self.mod, f"density_{model.search}")
        self._forces = getattr(self.mod, f"forces_{model.search}")
        self._advance = INTEGRATORS[integrator].step
        self.coeffs = (cfl, force, viscous)
        self.dt_fixed = dt_fixed
        n = pos.shape[1]
        self.n = n
        self.pos = np.ascontiguousarray(pos, dtype=np.float64)
        self.vel = np.ascontiguousarray(vel, dtype=np.float64)
        self.ids = np.arange(n, dtype=np.int64)
        self._pos2 = np.empty_like(self.pos)
        self._vel2 = np.empty_like(self.vel)
        self._ids2 = np.empty_like(self.ids)
        self.acc = np.zeros_like(self.pos)
        self.rho = np.zeros(n)
        self.p = np.zeros(n)
        self.pr2 = np.zeros(n)
        self.grid = NeighbourGrid(model.grid, n)
        m = model
        params = np.zeros(fused.N_PARAMS)
        params[fused.P_MASS] = m.mass
        params[fused.P_INV_H] = 1.0 / m.H
        params[fused.P_H2] = m.H * m.H
        params[fused.P_GNORM] = m.g_norm
        params[fused.P_ALPHA_C0_H] = m.alpha * m.c0 * m.h
        params[fused.P_ETA2] = 0.01 * m.h * m.h
        self.params = params
        self.t = 0.0
        self.steps = 0
        self.dt = 0.0
        self.penetrations = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = dict.fromkeys(PHASES, 0.0)
        self._groups = None
        self._have_forces = False

    # -- phases ---------------------------------------------------------------------------
    def _sort(self):
        order = self.grid.sort(self.pos)
        permute_columns(self.pos, order, self._pos2)
        permute_columns(self.vel, order, self._vel2)
        permute(self.ids, order, self._ids2)
        self.pos, self._pos2 = self._pos2, self.pos
        self.vel, self._vel2 = self._vel2, self.vel
        self.ids, self._ids2 = self._ids2, self.ids
        self._groups = self._split(self.grid.cell_start, self.model.grid.dims, self.threads,
                                  self.model.dim)

    def _density_eos(self):
        m = self.model
        self._density(self.pos, self.grid.cell_start, m.grid.dims, self._groups, m.H,
                      m.w_norm, m.mass, self.rho)
        self.mod.eos_pass(self.rho, m.eos_params, self.p, self.pr2)

    def _accelerations(self):
        m = self.model
        self._forces(self.pos, self.vel, self.rho, self.pr2, self.grid.cell_start, m.grid.dims,
                     self._groups, self.params, m.gravity, self.acc)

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

    def next_dt(self) -> float:
        self.vmax, self.amax = max_speeds(self.vel, self.acc)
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
        self._advance(self.pos, self.vel, self.acc, dt)
        self.penetrations = collide(self.pos, self.vel, self.model.planes,
                                    self.model.elasticity)
        self.timers["integrate"] += time.perf_counter() - t0
        self.t += dt
        self.dt = dt
        self.steps += 1
        self._have_forces = False
        return dt

    # -- views in particle-id order, for output ---------------------------------------------
    def by_id(self, a: np.ndarray) -> np.ndarray:
        out = np.empty_like(a)
        out[..., self.ids] = a
        return out
