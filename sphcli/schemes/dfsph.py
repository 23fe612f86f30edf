"""Divergence-free SPH (Bender & Koschier 2015, "Divergence-free smoothed particle
hydrodynamics", SCA; 2017, "Divergence-free SPH for incompressible and viscous fluids",
IEEE TVCG 23(3)), beside the weakly compressible solver (docs/dfsph.md).

One step (their Algorithm 1, begun at its loop's first line):
  neighbours (the grid's sort; full lists with W and grad W stored per pair), densities
  by summation with the boundary particles' volumes, the factors 1 / D_i once;
  divergence solve (Algorithm 2, warm started): D rho / Dt -> 0 with the current
  velocities; non-pressure accelerations (gravity, laminar and Monaghan viscosity);
  dt from the CFL number on the flow speed (and the force and viscous limits), no c0;
  v* = v + dt a_np; constant-density solve (Algorithm 3, warm started): rho + dt
  D rho* / Dt -> rho0; x <- x + dt v; the bodies and collisions (Solver.constrain).

The pressure accelerations of a pair are antisymmetric (momentum is kept to round-off);
boundary particles see the fluid particle's own pressure (pressure mirroring, Akinci et al.
2012) and gather the reaction on them, which free bodies receive through the particle loads.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from sphcli.grid import permute
from sphcli.guards import Guard
from sphcli.kernels import get_kernel
from sphcli.model import Model, lattice_sum
from sphcli.neighbours import Neighbours, list_capacity
from sphcli.particles import ParticleState
from sphcli.physics.terms.surface_tension import remove_net
from sphcli.schemes import DFSPH_COLUMNS
from sphcli.schemes import dfsph_kernels as dk
from sphcli.solver import PHASES, Solver

# The share of the last step's pressures each solve starts from (warm start). All of it
# (measured in cases/hydrostatic_dfsph_2d.toml at dx = 0.04) makes the tank's pressure
# swing from step to step by +-20 % and its particles move at 10 % of sqrt(g H) (the
# mean-error criteria leave smooth errors in the pressure, which the next warm start
# amplifies); half of it holds the pressure band means within 0.3 % of rho0 g H and the
# particles under 5 % of sqrt(g H), at about 30 density iterations per step instead of 15.
WARM_D = 0.5
# The pair table the sweeps stream through every iteration: neighbour indices as int32 and
# the mass-weighted gradients as float32 (the state, the sums and the densities stay
# float64). The sweeps are memory bound: measured in the 3D dam break at dx = 0.04 (82 000
# particles, one thread), a divergence sweep takes 5.3 ms instead of 11-13 ms with int64 and
# float64. A pair's two gradients round to the same float32 magnitude, so the pressure
# forces stay antisymmetric and momentum is still kept to round-off.
NL_DTYPE = np.int32
GW_DTYPE = np.float32
# W_ij as float32 too: read only by the walls' extrapolation weights, Akinci's density sums
# and surface tension's (each summed in float64), so 1e-7 of a weight is far below the
# solves' tolerance; half the table's largest column (a 3D row holds up to 60 pairs).
W_DTYPE = np.float32
WARM_V = 0.5
COLUMNS = DFSPH_COLUMNS  # the diagnostics.csv columns DFSPH adds (sphcli.schemes)


def gradient_calibration(grad_kernel: str, density_kernel: str, dim: int,
                         kappa: float) -> float:
    """-(1/d) sum_j V x_ij . grad W_ij over the unit lattice with H = kappa, V the volume
    that makes the lattice's density sum exact: 1 for an exact gradient."""
    g = get_kernel(grad_kernel)
    s, _ = lattice_sum(density_kernel, dim, kappa)
    volume = 1.0 / (get_kernel(density_kernel).norm(dim, kappa) * s)
    n = int(math.ceil(kappa)) + 1
    axes = [np.arange(-n, n + 1, dtype=np.float64)] * dim
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    r = np.sqrt((pts ** 2).sum(axis=1))
    q = r / kappa
    dfq = np.array([g.dfq(float(x)) if x < 1.0 else 0.0 for x in q])
    return float(-(volume * r * r * dfq).sum() * g.sigma[dim] / kappa ** (dim + 2) / dim)


class _Work:
    """What sphcli.checkpoint reads of a solver's work arrays (acc; the warm starts are the
    scheme's state: DFSPHSolver.scheme_state)."""

    def __init__(self, acc):
        self.acc = acc
        self.aux = None
        self.near = None
        self.accb = None


class DFSPHSolver(Solver):
    """Solver's interface (compute, step, check, frame, constrain, ...) with the DFSPH step.
    settings: the case's [solver.dfsph] table."""

    def __init__(self, model: Model, pos, vel, kind=None, *, threads: int, settings,
                 force: float = 0.25, viscous: float = 0.125, dt_fixed: float | None = None,
                 body_of=None, nu: float = 0.0, monaghan_alpha: float = 0.0,
                 kernel: str, density_kernel: str | None = None,
                 gradient_kernel: str | None = None, **_ignored):
        self.model = model
        self.threads = threads
        numba.set_num_threads(threads)
        self.settings = settings
        self.state = ParticleState.initial(pos, vel, kind, model.rho0, transport=False,
                                           continuity=False)
        n = self.state.n
        self.n = n
        dim = model.dim
        self.neighbours = Neighbours(model.grid, "full", n, threads, dim,
                                     model.lattice_neighbours)
        self.neighbours.nl = np.zeros((n, 0), dtype=np.uint32)  # the sort only: own lists
        cap = list_capacity(model.lattice_neighbours)
        self._nl = np.zeros((n, cap), dtype=NL_DTYPE)
        self._cnt = np.zeros(n, dtype=np.int64)
        self._w = np.zeros((n, cap), dtype=W_DTYPE)
        self._gw = np.zeros((n, cap, dim), dtype=GW_DTYPE)
        # the viscous pass's scalar per pair (dk.build_pairs), stored when a viscosity is on
        self._viscous = float(nu) > 0.0 or float(monaghan_alpha) > 0.0
        self._ve = np.zeros((n, cap) if self._viscous else (0, 0), dtype=GW_DTYPE)
        self._cells = np.zeros(n, dtype=np.int64)
        self._sparse = np.zeros(n, dtype=np.bool_)
        self._fluid_before = np.zeros(n + 1, dtype=np.int64)
        self._lower = np.zeros(3)
        self._lower[:dim] = model.grid.lower
        self._cell = np.asarray(model.grid.cell, dtype=np.float64)
        dens = get_kernel(density_kernel or kernel)
        grad = get_kernel(gradient_kernel or kernel)
        self._dkid = dk.KERNEL_IDS[dens.name]
        self._gkid = dk.KERNEL_IDS[grad.name]
        self._w_norm = dens.norm(dim, model.H)
        # The gradient calibrated to the lattice like the mass is to the density (sphcli.
        # model): sum_j V x_ij (x) grad W_ij = -I on the initial lattice, so that a pressure
        # gradient is read exactly there (uncalibrated, Wendland C2 at H = 2 dx reads it
        # 6 % low in 2D, 5 % in 3D, and the solved pressures would be as much too high).
        self._g_norm = grad.sigma[dim] / model.H ** (dim + 2) / gradient_calibration(
            grad.name, dens.name, dim, model.H / model.dx)
        self._akinci = settings.boundary == "akinci"
        self._zero_g = np.zeros(dim)
        self._w0 = self._w_norm * dens.f(0.0)
        # A pair's term in D_i is (m g_norm f'(q)/q r)^2 ~ (m g_norm H)^2: far below it,
        # a particle has no neighbours and no pressure.
        self._d_floor = 1e-12 * (model.mass * self._g_norm * model.H) ** 2
        self._psi = np.zeros(n)
        self._bsum = np.zeros(n)
        self._inv_d = np.zeros(n)
        self._rate = np.zeros(n)
        self._err = np.zeros(n)
        self._comp = np.zeros(n)
        self._dk = np.zeros(n)
        self._kappa = np.zeros(n)  # the density solve's p / rho^2 (warm start, output)
        self._kappa_v = np.zeros(n)  # the divergence solve's
        self._p = np.zeros(n)
        self._dvp = np.zeros((dim, n))
        self._part = np.zeros(((n + dk.STAT_CHUNK - 1) // dk.STAT_CHUNK, 4))
        # the parallel loops' orders of their pieces (balanced threads: dk.pieces_order)
        self._order_chunks = dk.pieces_order(self._part.shape[0])
        self._order_pieces = dk.pieces_order((n + dk.CHUNK - 1) // dk.CHUNK)
        self._swap = np.zeros(n)
        self.passes = _Work(np.zeros((dim, n)))
        # The Jacobi relaxation (as IISPH's): unrelaxed, the divergence sweeps of the first
        # tank tried diverged within two steps.
        self._omega = 0.5
        # Surface tension (sphcli.physics.capillary's csf, the WCSPH pass's model on DFSPH's
        # lists): sigma times the lattice normalisation, the normals' filter; the colour
        # gradient with V = m / rho0 and the uncalibrated gradient the normalisation is of.
        self._sigma = float(model.surface_tension)
        if self._sigma > 0.0:
            self._st_coeff = float(model.surface_tension_coeff)
            self._st_eps = float(model.surface_tension_eps)
            self._st_scale = (grad.sigma[dim] / model.H ** (dim + 2)) / self._g_norm / model.rho0
            self._st_vol = model.mass / model.rho0
            self._normal = np.zeros((dim, n))
            self._fst = np.zeros((dim, n))
        self._nu = float(nu)
        self._ac0h = float(monaghan_alpha) * model.c0 * model.h
        self._eta2 = 0.01 * model.h * model.h
        self.coeffs = (settings.cfl, force, viscous)
        self.dt_fixed = dt_fixed
        self.guard = Guard(model, dt_fixed, (0.25, force, viscous))
        self._init_bodies(body_of)
        self.penetrations = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = dict.fromkeys(PHASES, 0.0)
        self._have_forces = False
        self._dt_full = 0.0  # the last step's dt that was not cut short
        self._swap_k = np.zeros(n)
        # sum over the steps since the last frame of (kappa dt + kappa_v dt_v): the
        # pressure written is its mean over that time (p = rho^2 impulse / time)
        self._impulse = np.zeros(n)
        self._impulse_t = 0.0
        self._reset_stats()
        self.last = {"density_iterations": 0, "divergence_iterations": 0,
                     "density_error": 0.0, "density_error_max": 0.0,
                     "divergence_error": 0.0}

    # -- what differs from WCSPH's solver --------------------------------------------------
    @property
    def p(self) -> np.ndarray:
        return self._p

    @property
    def nl(self) -> np.ndarray:
        return self._nl

    @property
    def cnt(self) -> np.ndarray:
        return self._cnt

    def _sort(self) -> None:
        """Cell order for the state and for the warm starts."""
        g = self.neighbours.grid
        order = g.sort(self.state.pos)
        dk.sort_cells_by_x(self.state.pos, order, g.cell_start)
        self.state.reorder(order)
        for name in ("_kappa", "_kappa_v", "_impulse"):
            a = getattr(self, name)
            permute(a, order, self._swap)
            setattr(self, name, self._swap)
            self._swap = a
        permute(g.cells, order, self._cells)

    def compute(self) -> None:
        """Neighbours (lists, W, grad W), boundary volumes, densities and factors at the
        current positions; the pressure field written: both solves' kappa rho^2, averaged
        over the steps since the last frame."""
        t0 = time.perf_counter()
        self._sort()
        nb = self.neighbours
        m = self.model
        np.cumsum(self.kind == 0, out=self._fluid_before[1:])
        while True:
            dk.build_pairs(self.state.pos, self.kind, self._cells, nb.cell_start, nb.dims,
                           nb.per, nb.box, m.H, self._dkid, self._gkid, self._w_norm,
                           self._g_norm, self._nl, self._cnt, self._w, self._gw, self._bsum,
                           self._fluid_before, self._akinci, self._lower, self._cell,
                           m.mass, self._w0, m.rho0, self.state.rho, self._inv_d,
                           self._d_floor, self._order_pieces, self._sigma > 0.0,
                           self._ve, self._eta2)
            longest = int(self._cnt.max()) if self.n else 0
            if longest <= self._nl.shape[1]:
                break
            cap = int(longest * 1.25) + 8
            self._nl = np.zeros((self.n, cap), dtype=NL_DTYPE)
            self._w = np.zeros((self.n, cap), dtype=W_DTYPE)
            self._gw = np.zeros((self.n, cap, m.dim), dtype=GW_DTYPE)
            if self._viscous:
                self._ve = np.zeros((self.n, cap), dtype=GW_DTYPE)
        t1 = time.perf_counter()
        if self._akinci:  # (else build_pairs summed the densities and factors)
            dk.densities(self.kind, self._bsum, self._nl, self._cnt, self._w, self._gw,
                         m.mass, self._w0, m.rho0, self._psi, self.state.rho,
                         self._inv_d, self._d_floor, self._ve)
        # Particles with fewer than half a lattice's neighbours (spray, a free surface's
        # corners) start their solves cold: the pressure of their last step, solved with a
        # small D_i (neighbours near the kernel's edge), kicks them as their neighbours come
        # closer (the 3D dam break's spray blew up at t = 0.95 s with warm starts there).
        self._sparse = self._cnt < 0.5 * m.lattice_neighbours
        # the boundary particles with fluid neighbours, and their extrapolation's factors
        self._bact = np.flatnonzero((self.kind != 0) & (self._cnt > 0))
        if not self._akinci:
            self._inv_den = np.empty(self._bact.size)
            self._hydro = np.empty(self._bact.size)
            dk.boundary_weights(self.pos, self.kind, self._nl, self._cnt, self._w, self._bact,
                                np.asarray(m.gravity, dtype=np.float64), m.rho0, nb.per,
                                nb.box, self._inv_den, self._hydro)
        if self._impulse_t > 0.0:
            dk.pressure_of(self._impulse, 1.0 / self._impulse_t, self.rho, self.kind,
                           self._p)
        t2 = time.perf_counter()
        self.timers["neighbours"] += t1 - t0
        self.timers["density"] += t2 - t1
        self._have_forces = True

    # -- the solves ------------------------------------------------------------------------
    def _solve(self, kappa: np.ndarray, dt: float, density: bool, tol: float,
               warm: float, share: float = 1.0,
               min_iterations: int | None = None) -> tuple[int, float, float]:
        """Jacobi iterations of one pressure solve on the current velocities, from the warm
        start warm * kappa: (iterations, mean error, max error) where the error is the
        compression rho*/rho0 - 1 (density) or dt D rho/Dt / rho0 (divergence) the final
        velocities give."""
        m = self.model
        s = self.settings
        args = (self.kind, self._nl, self._cnt, self._gw)
        vel = self.vel
        if warm > 0.0:
            np.multiply(kappa, warm, out=self._dk)
            self._dk[self._sparse] = 0.0
            kappa[:] = self._dk
            if not self._akinci:
                # the boundary's kappa from the warm fluid's (its dk: all of it)
                kappa[self.kind != 0] = 0.0
                self._extrapolate(kappa, density)
            dk.apply_kappa(vel, *args, self._dk, dt, self._dvp, self._order_pieces)
        else:
            kappa[:] = 0.0
        it = 0
        least = s.min_iterations if min_iterations is None else min_iterations
        part = self._part
        while True:
            dk.rate_update(vel, *args, self.rho, self._inv_d, kappa, self._dk, dt, m.rho0,
                           self._omega, share if density else 0.0, part,
                           self._order_chunks)
            if not self._akinci:
                self._extrapolate(kappa, density)
            residual, mean, big = dk.reduce_parts(part)
            if (it >= least and residual <= tol) or it >= s.max_iterations:
                # the last update was not applied: take it back.
                kappa -= self._dk
                return it, mean, big
            dk.apply_kappa(vel, *args, self._dk, dt, self._dvp, self._order_pieces)
            it += 1

    def _hydrostatic_guess(self) -> bool:
        """The first density solve's start (solver.dfsph.initial_pressure = "hydrostatic"):
        kappa = |g| d / rho0, d the depth of each fluid particle below the highest fluid
        particle of its column of cells along gravity, less dx / 2 (a free surface's
        particles read a low density and hold no pressure), at least 0. Only a start: the
        solve corrects it where the fluid has an overhang or a pocket. False (and nothing
        set) unless gravity is along an axis."""
        m = self.model
        g = np.asarray(m.gravity, dtype=np.float64)
        gn = float(np.abs(g).max()) if g.size else 0.0
        if gn == 0.0 or np.count_nonzero(g) != 1:
            return False
        a = int(np.argmax(np.abs(g)))
        up = -np.sign(g[a])
        fluid = np.nonzero(self.kind == 0)[0]
        if fluid.size == 0:
            return False
        others = [k for k in range(m.dim) if k != a]
        lower = np.asarray(m.grid.lower, dtype=np.float64)
        key = np.zeros(fluid.size, dtype=np.int64)
        for k in others:
            ik = np.floor((self.pos[k, fluid] - lower[k]) / m.H).astype(np.int64)
            key = key * (int(ik.max()) + 2) + (ik - int(ik.min()))
        height = up * self.pos[a, fluid]
        _, col = np.unique(key, return_inverse=True)
        top = np.full(col.max() + 1, -np.inf)
        np.maximum.at(top, col, height)
        self._kappa[:] = 0.0
        self._kappa[fluid] = gn * np.maximum(top[col] - height - 0.5 * m.dx, 0.0) / m.rho0
        return True

    def _impulse_add(self, kappa: np.ndarray, dt: float) -> None:
        self._impulse += dt * kappa

    def _extrapolate(self, kappa: np.ndarray, density: bool) -> None:
        """The boundary particles' kappa from the fluid's (boundary = "extrapolated")."""
        dk.boundary_kappa(self._bact, self._nl, self._cnt, self._w, kappa, self._dk,
                               self._inv_den, self._hydro, density)

    def next_dt(self) -> float:
        """CFL on the flow speed, the force limit of the non-pressure accelerations and the
        viscous limit (no c0); a fixed time.dt if the case has one."""
        self.vmax, self.amax = self.guard.check(self)
        self.guard.snapshot(self)
        if self.dt_fixed is not None:
            return self.dt_fixed
        m = self.model
        cfl, force, viscous = self.coeffs
        vmax = dk.speed_max_fluid(self.vel, self.kind)
        lims = [cfl * m.h / vmax if vmax > 0.0 else math.inf,
                force * math.sqrt(m.h / self.amax) if self.amax > 0.0 else math.inf]
        nu = max(self._nu, self._ac0h / (2.0 * (m.dim + 2)))
        if nu > 0.0:
            lims.append(viscous * m.h * m.h / nu)
        if self._sigma > 0.0:
            from sphcli.physics.capillary import capillary_dt

            lims.append(capillary_dt(m.rho0, m.h, self._sigma))
        return min(lims)

    def check(self) -> None:
        self.vmax, self.amax = self.guard.check(self)

    def step(self, dt_max: float = math.inf) -> float:
        m = self.model
        s = self.settings
        if not self._have_forces:
            self.compute()
        t0 = time.perf_counter()
        self._dvp[:] = 0.0
        # Divergence solve on the velocities the last step left (Algorithm 1 ends its loop
        # with it), over the last full step's dt: its velocity change does not depend on
        # dt, its kappa_v (the pressure it stands for over dt) does, and a step cut short
        # to hit an output time would give the next warm start a pressure much too high.
        dt_div = self._dt_full if self._dt_full > 0.0 else None
        it_v, err_v = 0, 0.0
        if dt_div is not None:
            it_v, err_v, _ = self._solve(self._kappa_v, dt_div, False, s.divergence_tolerance,
                                         WARM_V if s.warm_start else 0.0,
                                         min_iterations=s.divergence_min_iterations)
            self._impulse_add(self._kappa_v, dt_div)
        # Non-pressure accelerations, then the time step.
        dk.viscous_forces(self.vel, self.rho, self.kind, self._nl, self._cnt, self._gw,
                          self._ve, m.gravity, self._nu, self._ac0h, self.acc,
                          self._order_pieces)
        if self._sigma > 0.0:  # surface tension: a non-pressure acceleration
            dk.colour_normals(self.kind, self._nl, self._cnt, self._gw, self._st_scale,
                              self._normal, self._order_pieces)
            dk.capillary_acc(self.kind, self._nl, self._cnt, self._w, self._gw, self._normal,
                             self._st_scale, self._st_vol, self._w0,
                             self._st_eps, self._st_coeff, m.rho0, self._fst,
                             self._order_pieces)
            remove_net(self._fst, self._normal, self.acc)  # the WCSPH term's, as it is
        dt_free = self.next_dt()
        dt = min(dt_free, dt_max)
        cut = dt < 0.5 * dt_free  # cut short to hit an output time
        if cut:
            # kappa of a short step holds its compression over dt^2: not the warm start
            # of the next
            np.copyto(self._swap_k, self._kappa)
        warm = WARM_D if s.warm_start else 0.0
        if self._dt_full == 0.0 and s.initial_pressure == "hydrostatic":
            warm = 1.0 if self._hydrostatic_guess() else warm
        dk.kick_fluid(self.vel, self.acc, self.kind, dt)
        # A step cut short removes the share of the density error a full step would.
        it_d, err_d, err_max = self._solve(self._kappa, dt, True, s.density_tolerance, warm,
                                           min(1.0, dt / dt_free))
        self._impulse_add(self._kappa, dt)
        self._impulse_t += dt
        if cut:
            np.copyto(self._kappa, self._swap_k)
        else:
            self._dt_full = dt
        dk.total_acc(self.acc, self._dvp, self.kind, dt, m.gravity)
        t1 = time.perf_counter()
        self.timers["forces"] += t1 - t0
        self._have_forces = False
        self.drift(dt, dt)
        self.constrain(dt)
        self.timers["integrate"] += time.perf_counter() - t1
        self.state.t += dt
        self.state.dt = dt
        self.state.steps += 1
        self.last = {"density_iterations": it_d, "divergence_iterations": it_v,
                     "density_error": err_d, "density_error_max": err_max,
                     "divergence_error": err_v}
        st = self._stats
        st["steps"] += 1
        st["it_d"] += it_d
        st["it_d_max"] = max(st["it_d_max"], it_d)
        st["it_v"] += it_v
        st["it_v_max"] = max(st["it_v_max"], it_v)
        st["err"] += err_d
        st["err_mean_max"] = max(st["err_mean_max"], err_d)
        st["err_max"] = max(st["err_max"], err_max)
        self.iterations_total[0] += it_d
        self.iterations_total[1] += it_v
        return dt

    def drift(self, dt: float, kick_dt: float) -> None:
        from sphcli.integrate import drift

        drift(self.pos, self.vel, dt)

    # -- checkpoints -----------------------------------------------------------------------
    _STATE_ARRAYS = ("_kappa", "_kappa_v", "_impulse")

    def scheme_state(self) -> tuple[dict, dict]:
        """The warm starts (both solves' kappa), the pressure impulses since the last frame,
        the last full step's dt and the statistics since the last frame: with them a
        resumed run is bit-identical to one never stopped."""
        arrays = {name[1:]: getattr(self, name) for name in self._STATE_ARRAYS}
        meta = {"dt_full": self._dt_full, "impulse_t": self._impulse_t,
                "stats": dict(self._stats), "iterations_total": list(self.iterations_total),
                "last": dict(self.last)}
        return arrays, meta

    def restore_scheme_state(self, arrays: dict, meta: dict, path) -> None:
        from sphcli.checkpoint import CheckpointError

        for name in self._STATE_ARRAYS:
            a = arrays.get(name[1:])
            dst = getattr(self, name)
            if a is None or a.shape != dst.shape or a.dtype != dst.dtype:
                raise CheckpointError(f"{path}: scheme/{name[1:]}: missing or not the case's "
                                      f"(shape {dst.shape} {dst.dtype}): a checkpoint of "
                                      "another scheme or sphcli version")
            dst[...] = a
        self._dt_full = float(meta["dt_full"])
        self._impulse_t = float(meta["impulse_t"])
        self._stats = dict(meta["stats"])
        self.iterations_total = [int(x) for x in meta["iterations_total"]]
        self.last = dict(meta["last"])

    # -- diagnostics -----------------------------------------------------------------------
    def _reset_stats(self) -> None:
        self._stats = {"steps": 0, "it_d": 0, "it_d_max": 0, "it_v": 0, "it_v_max": 0,
                       "err": 0.0, "err_mean_max": 0.0, "err_max": 0.0}
        if not hasattr(self, "iterations_total"):
            self.iterations_total = [0, 0]

    def scheme_diagnostics(self) -> dict:
        """Since the last frame: the iterations of both solves (mean and max per step), the
        density solve's final mean compression (its mean over the steps, and its largest:
        at most solver.dfsph.density_tolerance unless a solve stopped at max_iterations)
        and the largest particle compression of any step; NaN at a frame no step led to
        (t = 0)."""
        st = self._stats
        k = st["steps"]
        nan = math.nan
        out = {"density_iterations_mean": st["it_d"] / k if k else nan,
               "density_iterations_max": st["it_d_max"] if k else nan,
               "divergence_iterations_mean": st["it_v"] / k if k else nan,
               "divergence_iterations_max": st["it_v_max"] if k else nan,
               "density_error_mean": st["err"] / k if k else nan,
               "density_error_mean_max": st["err_mean_max"] if k else nan,
               "density_error_max": st["err_max"] if k else nan}
        self._reset_stats()
        self._impulse[:] = 0.0
        self._impulse_t = 0.0
        return out
