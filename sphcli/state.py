"""Initial particle arrays (structure of arrays, shape (dim, n)) from the case's blocks."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sphcli.case.schema import Case
from sphcli.expressions import vector_at
from sphcli.geometry import block_contains, block_sites, fill_box
from sphcli.initial_pressure import Hydrostatics, pressure_field
from sphcli.velocity_fields import VELOCITY_FIELDS

FLUID = 0
BOUNDARY = 1
KINDS = {"fluid": FLUID, "boundary": BOUNDARY}


def lattice_counts(lower, upper, dx: float) -> np.ndarray:
    """The sites along each axis of a block's lattice: its extent in whole spacings dx."""
    extent = np.subtract(upper, lower, dtype=np.float64)
    return np.maximum(np.round(extent / dx).astype(np.int64), 0)


def block_lattice(lower, upper, dx: float) -> np.ndarray:
    """Lattice sites at spacing dx filling [lower, upper), half a spacing from each face."""
    lower = np.asarray(lower, dtype=np.float64)
    counts = lattice_counts(lower, upper, dx)
    axes = [lower[k] + (np.arange(counts[k]) + 0.5) * dx for k in range(lower.size)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids])


def block_rounding(case: Case) -> dict[str, dict]:
    """The blocks whose lattice (sphcli.state.block_lattice: a whole number of spacings dx
    along each axis, from the block's lower corner) fills another extent than the one asked
    for: {"blocks.N": {"requested_extent", "filled_extent", "requested_volume",
    "filled_volume"}} (extents per axis in m, volumes in m^dim; the filled box is
    [lower, lower + filled_extent]). A block that fills what it asks for is not listed."""
    dx = case.particles.dx
    out = {}
    for i, b in enumerate(case.blocks):
        if b.shape != "box":  # sphcli.geometry.region_volumes reports those
            continue
        req = np.subtract(b.upper, b.lower, dtype=np.float64)
        filled = lattice_counts(b.lower, b.upper, dx) * dx
        if np.any(np.abs(filled - req) > 1e-9 * dx):  # beyond the rounding of the floats
            out[f"blocks.{i}"] = {
                "requested_extent": [float(x) for x in req],
                "filled_extent": [float(x) for x in filled],
                "requested_volume": float(np.prod(req)),
                "filled_volume": float(np.prod(filled)),
            }
    return out


def format_block_rounding(key: str, r: dict) -> str:
    """One block's rounding in words: `blocks.0: extent 0.6 x 0.3556 m requested, 0.6 x
    0.36 m filled (volume 0.2134 -> 0.216 m^2, +1.24 %)`."""
    dim = len(r["requested_extent"])
    ext = [" x ".join(f"{x:.6g}" for x in r[k]) for k in ("requested_extent", "filled_extent")]
    rel = (r["filled_volume"] / r["requested_volume"] - 1.0) * 100.0 \
        if r["requested_volume"] > 0.0 else float("inf")
    return (f"{key}: extent {ext[0]} m requested, {ext[1]} m filled (volume "
            f"{r['requested_volume']:.6g} -> {r['filled_volume']:.6g} m^{dim}, {rel:+.3g} %)")


class EmptyBlock(ValueError):
    """A block that places no particle (covered by earlier blocks, or in a body's solid)."""

    def __init__(self, index: int, message: str):
        self.key = f"blocks.{index}"
        super().__init__(f"{self.key}: {message}")


@dataclass(frozen=True)
class InitialState:
    pos: np.ndarray  # (dim, n)
    vel: np.ndarray
    kind: np.ndarray  # FLUID, BOUNDARY
    body_of: np.ndarray  # index into the model's bodies of each boundary particle that
    #                      belongs to one, else -1
    removed: dict  # body name -> fluid particles dropped because they lay in its solid
    merged: dict = field(default_factory=dict)  # "blocks.i" -> sites an earlier block fills
    rho: np.ndarray | None = None  # (n,) initial density (None: rho0 everywhere)


def initial_state(case: Case, bodies=(), hydrostatics: Hydrostatics | None = None
                  ) -> InitialState:
    """The blocks' particles, minus fluid lying in a body's solid (or closer than dx/2 to
    it), plus each body's layers of boundary particles. Raises EmptyBlock when a block is
    left with no particle (the case loader refuses the plain cases of that earlier).

    A block with an initial pressure field (`pressure`, sphcli.initial_pressure) has its
    sites moved and its densities set from it; that needs the model's gravity and equation
    of state (`hydrostatics`, sphcli.model.Model.hydrostatics; derived from the case when
    not given)."""
    from sphcli.bodies import boundary_layer_sites, takes_fluid

    if hydrostatics is None and any(b.pressure != "none" for b in case.blocks):
        from sphcli.model import derive

        hydrostatics = derive(case).hydrostatics
    pos, vel, kind, merged, counts, rho = _block_particles(case, hydrostatics)
    dx = case.particles.dx
    keep = np.ones(pos.shape[1], dtype=bool)
    removed = {}
    fluid = kind == FLUID
    for b in bodies:
        inside = fluid & keep & takes_fluid(b, pos, dx)
        if inside.any():
            removed[b.name] = int(inside.sum())
            keep &= ~inside
    kept_upto = np.concatenate([[0], np.cumsum(keep)])
    ends = np.cumsum([0, *counts])
    for i, n_block in enumerate(counts):
        if kept_upto[ends[i + 1]] == kept_upto[ends[i]]:
            why = ("it lies wholly in a body's solid" if n_block
                   else "earlier blocks cover all of it" if f"blocks.{i}" in merged
                   else "it is thinner than dx/2 along some axis")
            raise EmptyBlock(i, f"fills no particle: {why}")
    pos, vel, kind, rho = pos[:, keep], vel[:, keep], kind[keep], rho[keep]
    body_of = [np.full(pos.shape[1], -1, dtype=np.int64)]
    extra_pos = [pos]
    for k, b in enumerate(bodies):
        if b.layers <= 0:
            continue
        sites = boundary_layer_sites(b, case.domain.lower, dx)
        extra_pos.append(sites)
        body_of.append(np.full(sites.shape[1], k, dtype=np.int64))
    n_new = sum(p.shape[1] for p in extra_pos[1:])
    pos = np.concatenate(extra_pos, axis=1)
    vel = np.concatenate([vel, np.zeros((vel.shape[0], n_new))], axis=1)
    kind = np.concatenate([kind, np.full(n_new, BOUNDARY, dtype=np.int8)])
    rho = np.concatenate([rho, np.full(n_new, case.fluid.rho0)])
    return InitialState(np.ascontiguousarray(pos), np.ascontiguousarray(vel), kind,
                        np.concatenate(body_of), removed, merged, rho)


def initial_particles(case: Case) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities and kinds of every particle (blocks and bodies)."""
    from sphcli.bodies import resolve_bodies

    per = tuple(case.domain.periodic or (False,) * case.domain.dimension)
    s = initial_state(case, resolve_bodies(case, per))
    return s.pos, s.vel, s.kind


def _block_particles(case: Case, hydrostatics: Hydrostatics | None):
    """Positions, velocities and kinds (FLUID, BOUNDARY) of all blocks, in block order; how
    many of each block's sites were dropped because an earlier block covers them
    ({"blocks.1": 200}); the number of particles of each block; the initial densities.
    Where blocks overlap, the first in the file fills the overlap: every point of space is
    filled once, never by two coincident particles. A block's pressure field moves its
    sites after the overlap is settled (on the lattice) and after its velocity field."""
    dx, dim = case.particles.dx, case.domain.dimension
    rng = np.random.default_rng(case.particles.seed)
    pos, vel, kind, rho = [], [], [], []
    merged = {}
    for i, b in enumerate(case.blocks):
        x = block_sites(b, dim, dx)  # a box's block_lattice; a shape's sites (sphcli.geometry)
        covered = np.zeros(x.shape[1], dtype=bool)
        for a in case.blocks[:i]:
            covered |= block_contains(a, dim, x)  # a box: the half-open [lower, upper)
        box = fill_box(b, x, dx)  # the box its lattice fills, before jitter
        if covered.any():
            merged[f"blocks.{i}"] = int(covered.sum())
            x = np.ascontiguousarray(x[:, ~covered])
        if case.particles.jitter > 0.0 and b.kind == "fluid":
            x += case.particles.jitter * dx * rng.uniform(-1.0, 1.0, size=x.shape)
        v = VELOCITY_FIELDS[b.velocity_field].func(x, b)
        if b.velocity is not None:  # numbers and expressions in x, y(, z)
            v += vector_at(b.velocity, x, f"blocks.{i}.velocity")
        field_func = pressure_field(b.pressure, f"blocks.{i}.pressure").func
        if field_func is None:
            r = np.full(x.shape[1], case.fluid.rho0)
        else:
            x, r = field_func(x, *box, hydrostatics)
        pos.append(x)
        vel.append(v)
        kind.append(np.full(x.shape[1], KINDS[b.kind], dtype=np.int8))
        rho.append(r)
    return (np.ascontiguousarray(np.concatenate(pos, axis=1)),
            np.ascontiguousarray(np.concatenate(vel, axis=1)),
            np.concatenate(kind), merged, [x.shape[1] for x in pos], np.concatenate(rho))


def count_particles(case: Case) -> int:
    return int(initial_particles(case)[2].size)
