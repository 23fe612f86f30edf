"""The distributed solver: slabs of owned particles plus ghost copies, one ordinary WCSPH
step per rank (docs/mpi.md).

Design: ghosts k H deep, no exchange between passes.
  Every rank owns the particles of its slab along one axis (sphcli.mpi.decompose). At the
  start of a step (and before a frame or a probe sample) the ranks exchange, once: owned
  particles that crossed a cut migrate to their new owner; then every rank receives ghost
  copies of the other ranks' particles within W = (k + 1/2) H of its slab, k the number of
  pair passes chained within one step (density -> wall state -> forces -> ..., see
  decompose.pass_chain). The rank then runs the ordinary Solver (sphcli.solver, the numba
  passes unchanged) on owned + ghosts, and keeps the owned particles' results: they are
  a single process's bit for bit, since every particle their k chained sums reach is on
  the rank with the same state, in the single process's order (the order keys, see
  _prepare). The ghosts' own results (incomplete sums in the outer layers) are dropped.
  The alternative, an exchange of 1 H halos between the passes, needs hooks inside
  sphcli.passes and the integrators at every pass (density, wall state, forces, the
  continuity divergence, radial averaging, shifting, surface tension: each reads what the
  previous one wrote on a neighbour). It moves k times fewer ghosts per exchange but makes
  k exchanges per step, each a synchronisation; with H ~ 2 dx and slabs thousands of dx
  thick the k H halo is a few % of a rank's particles (the model in docs/mpi.md), so the
  single exchange is the simpler and, at this scale, not the slower choice.

The global dt is a min over the ranks of the owned particles' limits (max |v|, max |a|
reduced); ghosts are never looked at (their sums are incomplete). The blow-up check is
collective: one rank's failure stops every rank with the same message.

Bodies ([[bodies]]) are refused (sphcli.mpi.run): the container's collision planes are
static and act per particle, so each rank applies them to its owned particles.
"""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np

from sphcli.bodies import place_attached
from sphcli.bounds import scan
from sphcli.guards import SNAPSHOT_EVERY, BlowUp, Guard
from sphcli.integrate import dt_limits
from sphcli.mpi import decompose
from sphcli.neighbours import Neighbours
from sphcli.particles import ParticleState
from sphcli.passes import Passes
from sphcli.solver import PHASES, Solver
from sphcli.state import FLUID

# Order keys: cell * ORDER_SPAN + the rank within the cell (fewer than 2^31 a cell).
ORDER_SPAN = 1 << 31


class LocalSolver(Solver):
    """The ordinary Solver over one rank's owned + ghost particles, reloaded every step.

    own_index maps the particle set it was loaded with to the distributed solver's owned
    arrays (-1: a ghost). Its dt is set by
    the distributed solver (a global reduction), collisions act on the owned particles
    only (their count is what diagnostics.csv sums)."""

    def __init__(self, model, pos, vel, kind, *, threads, walls: bool, cfl, force, viscous,
                 dt_fixed, rho):
        super().__init__(model, pos, vel, kind, threads=threads, cfl=cfl, force=force,
                         viscous=viscous, dt_fixed=dt_fixed, rho=rho)
        self._walls = walls
        self.n_own = self.n
        self.own_index = np.arange(self.n, dtype=np.int64)
        self.dt_now = 0.0
        self.passes = Passes(model, self.n, walls=walls)

    def load(self, pos, vel, kind, rho, dvt, own_index: np.ndarray, body_of, ref,
             slip_ref) -> None:
        """Take a new particle set (own_index: each one's index among the owned
        particles, -1 for a ghost), keeping the lists' grown capacity. body_of, ref,
        slip_ref: what Solver._init_bodies computes by particle id, for this set (the
        container's boundary particles; ref and slip_ref None where not used)."""
        m = self.model
        s = ParticleState.initial(pos, vel, kind, m.rho0, transport=m.transport,
                                  continuity=m.combination.continuity, rho=rho)
        if dvt is not None:
            s.dvt[:] = dvt
        self.state = s
        self.n = n = s.n
        self.own_index = own_index
        self.n_own = int((own_index >= 0).sum())
        width = self.neighbours.nl.shape[1]
        self.neighbours = Neighbours(m.grid, m.search, n, self.threads, m.dim,
                                     m.lattice_neighbours)
        self.neighbours.nl = np.zeros((n, width), dtype=np.uint32)
        self.passes = Passes(m, n, walls=self._walls)
        self.body_of = body_of
        self._attached = ref is not None
        self._ref = ref
        self._slip_ref = slip_ref
        self.penetrations = 0
        self._have_forces = False
        self.timers = dict.fromkeys(PHASES, 0.0)

    def next_dt(self) -> float:
        return self.dt_now

    def owned_slots(self) -> np.ndarray:
        """The slot of each owned particle, in the owned arrays' order."""
        oi = self.own_index[self.state.ids]
        own = oi >= 0
        slots = np.empty(self.n_own, dtype=np.int64)
        slots[oi[own]] = np.flatnonzero(own)
        return slots

    def order_keys(self) -> np.ndarray:
        """Per slot, after a sort: cell * ORDER_SPAN + the rank within its cell (see
        DistributedSolver._prepare)."""
        cs = self.neighbours.cell_start
        cell = np.repeat(np.arange(cs.size - 1, dtype=np.int64), np.diff(cs))
        return cell * ORDER_SPAN + (np.arange(self.n, dtype=np.int64) - cs[cell])

    def constrain(self, dt: float) -> None:
        """Solver.constrain on the owned particles only (ghosts are dropped after the
        step): the collision count is the owned particles'."""
        self.neighbours.wrap(self.pos)
        b = self.bodies
        if b is None:
            return
        # Only fixed bodies under MPI (the container; [[bodies]] are refused): their
        # loads move nothing, and their boundary particles are placed on every rank.
        b.advance(self.t + dt, dt, None)
        if self._attached:
            place_attached(self.pos, self.vel, self.ids, self.body_of, self._ref, b.Xs, b.Rs,
                           b.Vs, b.Ws)
        slots = self.owned_slots()
        pos = np.ascontiguousarray(self.pos[:, slots])
        vel = np.ascontiguousarray(self.vel[:, slots])
        kind = np.ascontiguousarray(self.kind[slots])
        self.penetrations = b.collide(pos, vel, kind)
        self.pos[:, slots] = pos
        self.vel[:, slots] = vel


class DistributedSolver:
    """What the run loop and the outputs use of a Solver, over MPI ranks.

    compute() is collective and, after it, rank 0 holds the whole state (pos, vel, rho, p,
    kind, ids) in the one-process run's slot order, as a Solver does, for the diagnostics
    and the probes, and frame() in particle-id order for the writers; the other ranks hold
    only their owned particles."""

    def __init__(self, case, model, init, *, threads: int, comm, resume=None):
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.model = model
        self.case = case
        self.n_total = init.pos.shape[1]
        t = case.time
        self.dt_fixed = t.dt
        self.coeffs = (t.cfl, t.force, t.viscous)
        self.guard = _Snapshots(self, Guard(model, t.dt, self.coeffs))
        kind0 = np.asarray(init.kind, dtype=np.int8)
        self.walls = bool((kind0 != 0).any())
        self.width = decompose.halo_width(model, self.walls)
        self.axis = decompose.cut_axis(init.pos, kind0, model.grid.periodic[:model.dim])
        n = self.n_total
        if resume is None:  # the case's particles, in id order
            pos, vel, kind = init.pos, init.vel, kind0
            rho = (np.full(n, model.rho0) if init.rho is None
                   else np.asarray(init.rho, dtype=np.float64))
            gid = np.arange(n, dtype=np.int64)
            dvt = np.zeros((model.dim, n)) if model.transport else None
        else:  # a checkpoint's (any run's, any ranks'): in the one-process slot order
            a = resume.arrays
            pos, vel, rho, kind = (a[f"state/{k}"] for k in ("pos", "vel", "rho", "kind"))
            gid = np.asarray(a["state/ids"], dtype=np.int64)
            dvt = a.get("state/dvt")
        x = pos[self.axis]
        self.cuts = decompose.quantile_cuts(x, self.size)
        mine = decompose.owner(x, self.cuts) == self.rank
        self.own = {"pos": np.ascontiguousarray(pos[:, mine], dtype=np.float64),
                    "vel": np.ascontiguousarray(vel[:, mine], dtype=np.float64),
                    "rho": np.asarray(rho, dtype=np.float64)[mine].copy(),
                    "kind": np.asarray(kind, dtype=np.int8)[mine].copy(),
                    "gid": gid[mine].copy()}
        # The one-process order: the ids at first, the checkpoint's slots on a resume.
        self.own["key"] = np.flatnonzero(mine).astype(np.int64)
        if dvt is not None:
            self.own["dvt"] = np.ascontiguousarray(dvt[:, mine], dtype=np.float64)
        g = self.own["gid"]
        # The container's boundary particles (attached to it, by particle id): what
        # Solver._init_bodies computes, for every particle, carried with it.
        full = SimpleNamespace(model=model, n=self.n_total, state=SimpleNamespace(
            pos=np.ascontiguousarray(init.pos, dtype=np.float64)))
        Solver._init_bodies(full, init.body_of)
        self.own["body"] = full.body_of[g].copy()
        if full._attached:
            self.own["ref"] = np.ascontiguousarray(full._ref[:, g])
        if full._slip_ref is not None:
            self.own["slip"] = np.ascontiguousarray(full._slip_ref[:, g])
        self.t = 0.0
        self.steps = 0
        self.dt = 0.0
        self.vmax = self.amax = 0.0
        self.penetrations = 0
        if resume is not None:
            m = resume.meta
            self.t, self.steps, self.dt = float(m["t"]), int(m["steps"]), float(m["dt"])
            self.penetrations = int(m["penetrations"])
            self.vmax, self.amax = float(m["vmax"]), float(m["amax"])
        self._wall_penetrations = 0
        self.timers = dict.fromkeys(PHASES, 0.0)
        self.bodies = None  # [[bodies]] are refused; the container is the local solvers'
        self.stats = {"axis": "xyz"[self.axis], "halo_width": self.width,
                      "halo_passes": list(decompose.pass_chain(model, self.walls)),
                      "imbalance_threshold": decompose.REBALANCE_IMBALANCE,
                      "initial_cuts": self.cuts.tolist(), "rebalances": 0,
                      "rebalance_steps": [], "migrated": 0, "moved_by_rebalance": 0,
                      "exchange_s": 0.0}
        self._ready = False  # the local solver holds the current state, computed
        self._gathered: dict | None = None
        self.local = LocalSolver(model, self.own["pos"], self.own["vel"], self.own["kind"],
                                 threads=threads, walls=self.walls, cfl=t.cfl, force=t.force,
                                 viscous=t.viscous, dt_fixed=t.dt, rho=self.own["rho"])

    # -- the exchange -----------------------------------------------------------------------
    def _fields(self) -> tuple[str, ...]:
        return tuple(self.own)

    def _take(self, mask) -> dict:
        return {k: (v[..., mask]) for k, v in self.own.items()}

    def _join(self, parts) -> dict:
        return {k: np.ascontiguousarray(np.concatenate([p[k] for p in parts], axis=-1))
                for k in self._fields()}

    def _migrate(self) -> int:
        """Owned particles to the rank whose slab holds them; returns how many left."""
        dest = decompose.owner(self.own["pos"][self.axis], self.cuts)
        out = [self._take(dest == r) for r in range(self.size)]
        gone = int((dest != self.rank).sum())
        self.own = self._join(self.comm.alltoall(out))
        return gone

    def _rebalance_if_needed(self) -> None:
        counts = self.comm.allgather(self.own["gid"].size)
        if decompose.imbalance(counts) <= decompose.REBALANCE_IMBALANCE:
            return
        xs = np.concatenate(self.comm.allgather(self.own["pos"][self.axis]))
        self.cuts = decompose.quantile_cuts(xs, self.size)
        self.stats["rebalances"] += 1
        self.stats["rebalance_steps"].append(self.steps)
        self.stats["moved_by_rebalance"] += self.comm.allreduce(self._migrate())

    def _prepare(self) -> None:
        """Migrate, rebalance if needed, receive the ghosts, load the local solver."""
        t0 = time.perf_counter()
        self.stats["migrated"] += self.comm.allreduce(self._migrate())
        self._rebalance_if_needed()
        x = self.own["pos"][self.axis]
        out = [None if r == self.rank else self._take(decompose.ghost_mask(
            x, r, self.cuts, self.width)) for r in range(self.size)]
        got = [p for p in self.comm.alltoall(out) if p is not None]
        n_own = self.own["gid"].size
        local = self._join([self.own, *got])
        # The one-process run's order: its sort is a stable counting sort by cell, so within
        # a cell the particles keep the order of the last sort. Every particle carries its
        # key from then (cell, rank in it: order_keys); taking the local set in key order,
        # the local sort leaves every cell that holds an owned particle (all of whose
        # particles are on the rank: W > the cell size) in the one-process order, and the
        # pair sums run in the same order: bit-identical sums.
        order = np.argsort(local["key"], kind="stable")
        own_index = np.full(local["gid"].size, -1, dtype=np.int64)
        own_index[:n_own] = np.arange(n_own)
        local = {k: np.ascontiguousarray(v[..., order]) for k, v in local.items()}
        self.local.load(local["pos"], local["vel"], local["kind"], local["rho"],
                        local.get("dvt"), own_index[order], local["body"], local.get("ref"),
                        local.get("slip"))
        self.local.state.t, self.local.state.steps = self.t, self.steps
        self.local.state.dt = self.dt
        self.ghosts = local["gid"].size - n_own
        dt = time.perf_counter() - t0
        self.stats["exchange_s"] += dt
        self.timers["neighbours"] += dt

    def _local_compute(self) -> None:
        if self._ready:
            return
        self._prepare()
        self.local.compute()
        self._follow_sort()
        self._add_timers()
        self._ready = True

    def _follow_sort(self) -> None:
        """After the local sort: the owned arrays put in slot order (which is key order),
        their keys renewed. The next exchange then joins runs already in key order, which
        the stable sort of _prepare merges in linear time."""
        s = self.local
        oi = s.own_index[s.state.ids]
        slots = np.flatnonzero(oi >= 0)
        perm = oi[slots]  # the owned arrays' index of each slot's particle
        self.own = {k: np.ascontiguousarray(v[..., perm]) for k, v in self.own.items()}
        s.own_index[s.state.ids[slots]] = np.arange(slots.size)
        self.own["key"] = s.order_keys()[slots]

    def _add_timers(self) -> None:
        for p in PHASES:
            self.timers[p] += self.local.timers[p]
        self.local.timers = dict.fromkeys(PHASES, 0.0)

    # -- what the run loop calls ------------------------------------------------------------
    def compute(self) -> None:
        """The state at the current positions, gathered on rank 0 in id order (collective:
        the run loop calls it before every frame and probe sample)."""
        self._local_compute()
        s = self.local
        slots = s.owned_slots()
        part = {"gid": self.own["gid"], "key": self.own["key"], "pos": s.pos[:, slots],
                "vel": s.vel[:, slots], "rho": s.rho[slots], "p": s.p[slots],
                "kind": s.kind[slots]}
        pen = 0
        if s.bodies is not None and any(b.wall is not None for b in s.bodies.specs):
            from sphcli.bodies import wall_penetrations

            pen = wall_penetrations(s.bodies, np.ascontiguousarray(part["pos"]),
                                    np.flatnonzero(part["kind"] == FLUID), self.model.dx)
        self._wall_penetrations = self.comm.allreduce(pen)
        parts = self.comm.gather(part, root=0)
        if self.rank == 0:
            # In the one-process run's slot order (the order keys: cell, rank in the
            # cell), as a Solver's arrays are: the diagnostics' and probes' sums run in
            # the same order; frame() puts them in id order.
            key = np.concatenate([p["key"] for p in parts])
            order = np.argsort(key, kind="stable")
            g = {k: np.ascontiguousarray(np.concatenate([p[k] for p in parts],
                                                        axis=-1)[..., order])
                 for k in ("gid", "pos", "vel", "rho", "p", "kind")}
            self._gathered = g

    def check(self) -> None:
        """The blow-up check of the owned particles of every rank (collective): BlowUp on
        every rank if any fails; else the global max |v| and max |a|."""
        self._local_compute()
        s, g = self.local, self.guard.guard
        slots = s.owned_slots()
        pos, vel = np.ascontiguousarray(s.pos[:, slots]), np.ascontiguousarray(s.vel[:, slots])
        rho, kind = np.ascontiguousarray(s.rho[slots]), np.ascontiguousarray(s.kind[slots])
        acc = np.ascontiguousarray(s.acc[:, slots])
        v2, a2, bad = scan(pos, vel, rho, acc, kind, g.v2max, g.rho_hi)
        every = self.comm.allgather((v2, a2, bad))  # one collective for the three
        v2, a2 = max(e[0] for e in every), max(e[1] for e in every)
        if any(e[2] for e in every):
            # Rare: the whole state on every rank, in id order, so that the message is the
            # one-process run's (counts and the particles named, over all ranks).
            parts = self.comm.allgather({"pos": pos, "vel": vel, "rho": rho, "kind": kind,
                                         "acc": acc, "gid": self.own["gid"]})
            gid = np.concatenate([q["gid"] for q in parts])
            whole = {}
            for k in ("pos", "vel", "rho", "kind", "acc"):
                a = np.concatenate([q[k] for q in parts], axis=-1)
                whole[k] = np.empty_like(a)
                whole[k][..., gid] = a
            view = SimpleNamespace(state=SimpleNamespace(
                pos=whole["pos"], vel=whole["vel"], rho=whole["rho"], kind=whole["kind"],
                ids=np.arange(gid.size), steps=self.steps, t=self.t, n=gid.size),
                acc=whole["acc"])
            raise BlowUp(g.describe(view))
        m = self.model
        self.vmax, self.amax = math.sqrt(v2), math.sqrt(a2)
        g.vmax = self.vmax
        g.limits = dt_limits(m.h, m.c0, self.vmax, self.amax, m.nu_eff, *self.coeffs,
                             sigma=m.surface_tension, rho0=m.rho0)

    def next_dt(self) -> float:
        self.check()
        self.guard.snapshot()
        if self.dt_fixed is not None:
            return self.dt_fixed
        return min(self.guard.guard.limits.values())

    def step(self, dt_max: float = math.inf) -> float:
        self._local_compute()
        dt = min(self.next_dt(), dt_max)
        s = self.local
        s.dt_now = dt
        s.step()
        self._add_timers()
        slots = s.owned_slots()
        for k in ("pos", "vel", "rho", "dvt"):
            if k in self.own:
                src = getattr(s.state, k)
                self.own[k] = np.ascontiguousarray(src[..., slots])
        self.t, self.steps, self.dt = s.t, s.steps, s.dt
        self._ready = False
        self.penetrations = self.comm.allreduce(s.penetrations)
        return dt

    def checkpoint_view(self):
        """The state and work arrays of every rank gathered on rank 0 in the one-process
        slot order, as sphcli.checkpoint.capture reads a Solver (collective; None on the
        other ranks). A checkpoint of it is the one-process run's: `sphcli run --resume`
        continues it in one process."""
        s = self.local
        slots = s.owned_slots()
        part = {k: self.own[k] for k in ("key", "gid", "pos", "vel", "rho", "kind")}
        if "dvt" in self.own:
            part["dvt"] = self.own["dvt"]
        for k in ("acc", "aux", "near", "accb"):
            a = getattr(s.passes, k)
            if a is not None:
                part[k] = a[..., slots]
        parts = self.comm.gather(part, root=0)
        if self.rank != 0:
            return None
        order = np.argsort(np.concatenate([p["key"] for p in parts]), kind="stable")
        g = {k: np.ascontiguousarray(np.concatenate([p[k] for p in parts], axis=-1)[..., order])
             for k in parts[0] if k != "key"}
        state = SimpleNamespace(pos=g["pos"], vel=g["vel"], rho=g["rho"], kind=g["kind"],
                                ids=g["gid"], dvt=g.get("dvt"), t=self.t, steps=self.steps,
                                dt=self.dt)
        passes = SimpleNamespace(**{k: g.get(k) for k in ("acc", "aux", "near", "accb")})
        return SimpleNamespace(state=state, passes=passes, _have_forces=self._ready,
                               penetrations=self.penetrations, vmax=self.vmax,
                               amax=self.amax, n=self.n_total, model=self.model,
                               scheme_state=lambda: ({}, {}), bodies=s.bodies)

    def wall_penetrations(self) -> int:
        return self._wall_penetrations

    def scheme_diagnostics(self) -> dict:
        return {}

    def decomposition(self) -> dict:
        """run.json's record: the axis, the cuts, the counts per rank, the exchanges."""
        counts = self.comm.allgather(int(self.own["gid"].size))
        ghosts = self.comm.allgather(int(getattr(self, "ghosts", 0)))
        return {"ranks": self.size, **self.stats, "cuts": self.cuts.tolist(),
                "particles_per_rank": counts, "ghosts_per_rank": ghosts,
                "imbalance": decompose.imbalance(counts)}

    # -- the state, as the outputs read it (rank 0: gathered, id order) -------------------
    def _get(self, k):
        if self._gathered is not None:
            return self._gathered[k]
        return self.own[k] if k in self.own else np.zeros(self.own["gid"].size)

    pos = property(lambda self: self._get("pos"))
    vel = property(lambda self: self._get("vel"))
    rho = property(lambda self: self._get("rho"))
    p = property(lambda self: self._get("p"))
    kind = property(lambda self: self._get("kind"))

    @property
    def ids(self) -> np.ndarray:
        return self._get("gid")

    @property
    def n(self) -> int:
        return self.n_total

    def by_id(self, a: np.ndarray) -> np.ndarray:
        """A copy of a gathered array (last axis) in particle-id order."""
        out = np.empty_like(a)
        out[..., self._gathered["gid"]] = a
        return out

    def frame(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Solver.frame of the gathered state (rank 0)."""
        g = self._gathered
        fields = {"velocity": self.by_id(g["vel"]).T, "density": self.by_id(g["rho"]),
                  "pressure": self.by_id(g["p"]),
                  "id": np.arange(self.n_total, dtype=np.int64),
                  "kind": self.by_id(g["kind"])}
        return self.by_id(g["pos"]).T, fields


class _Snapshots:
    """The blow-up guard's last good state, per rank (its owned particles): taken every
    SNAPSHOT_EVERY steps at the same step on every rank, restored collectively."""

    def __init__(self, solver: DistributedSolver, guard: Guard):
        self.solver = solver
        self.guard = guard
        self.good = None
        self._since = SNAPSHOT_EVERY

    def snapshot(self) -> None:
        self._since += 1
        if self._since < SNAPSHOT_EVERY:
            return
        self._since = 0
        s = self.solver
        self.good = ({k: v.copy() for k, v in s.own.items()}, s.t, s.steps, s.dt,
                     s.cuts.copy())

    def restore(self, solver) -> bool:
        if self.good is None:
            return False
        s = self.solver
        own, s.t, s.steps, s.dt, cuts = self.good
        s.own = {k: v.copy() for k, v in own.items()}
        s.cuts = cuts.copy()
        s._ready = False
        return True
