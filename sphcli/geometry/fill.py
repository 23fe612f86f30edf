"""Fluid regions on the dx lattice: the sites a block fills, which points it covers, its
volumes for `sphcli check`, and its surface for the run directory.

A box block without `subtract` is filled exactly as before shapes existed
(sphcli.state.block_lattice: round(extent / dx) sites along each axis from its lower corner,
half a spacing in from the faces). Any other region is filled on a lattice of spacing dx
from its bounding box's lower corner lo: sites lo + (k + f) dx, those inside the region
kept, the regions in `subtract` then removed (a site inside any of them is dropped).

The offset f (per axis, in [0, 1)) is 1/2 along an axis where the region (or a region it
subtracts) has a flat face perpendicular to it (FLAT_FACES: a box's faces, a polygon's
horizontal or vertical edges, an axis-aligned cylinder's ends, a mesh's axis-aligned
triangles), so such a face keeps the dx/2 offset of a box's faces. Along the other axes a
fluid block's offset is fitted to its volume (`fill = "volume"`, the default): the count of
a curved region scatters with the lattice's offset (averaged over uniformly random offsets
it is exactly volume / dx^dim), so the candidates OFFSETS tries in turn (f = 1/2 first,
today's lattice, then a low-discrepancy sequence) are filled until one's count lies within
FIT_TOLERANCE of volume / dx^dim, else the closest is taken. A boundary block, and a block
with `fill = "corner"`, keeps f = 1/2 along every axis.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .shapes import SHAPE_KEYS, build_solid

_CHUNK = 1 << 20  # sites tested at once (memory of a large bounding box's lattice)


_REGION_KEYS = ("shape", *SHAPE_KEYS)


def _key(region) -> tuple:
    """A region's shape keys (hashable: the cache's key, whatever else a block holds)."""
    return tuple(getattr(region, k) for k in _REGION_KEYS)


@functools.lru_cache(maxsize=64)
def _solid(key: tuple, dim: int):
    from sphcli.case.schema import Region

    return build_solid(Region(**dict(zip(_REGION_KEYS, key))), dim)


def solid_of(region, dim: int):
    """The solid of a region (a Block or a Region), cached by its shape keys."""
    return _solid(_key(region), dim)


def is_plain_box(block) -> bool:
    """A box block with nothing subtracted: filled by sphcli.state.block_lattice."""
    return block.shape == "box" and not block.subtract


def region_box(region, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box (lower, upper) of a region (a box block: its corners)."""
    s = solid_of(region, dim)
    return np.asarray(s.lower, dtype=np.float64), np.asarray(s.upper, dtype=np.float64)


# --- flat faces: the axes along which a region's lattice keeps the offset 1/2 ----------------

# A face is flat perpendicular to axis k when it lies within FLAT_WITHIN dx of a plane
# x_k = c: the sites next to it then all sit at the same distance from it, to a thousandth
# of a spacing (generous for a mesh read in single precision and rotated, whose "flat"
# faces tilt by ~1e-7 of their size).
FLAT_WITHIN = 1e-3
# Flat faces perpendicular to an axis whose area (2D: length) adds up to less than one
# lattice cell's cross-section, dx^(dim - 1), are ignored: they hold about one site next
# to them at most, so their offset moves the count by about a particle, which the fitted
# offset takes into account anyway (a mesh's tiny flat cap, a polygon's short step).


def _flat_none(solid, dim: int, dx: float) -> np.ndarray:
    return np.zeros(dim, dtype=bool)


def _flat_box(solid, dim: int, dx: float) -> np.ndarray:
    return np.ones(dim, dtype=bool)


def _flat_cylinder(solid, dim: int, dx: float) -> np.ndarray:
    """Its two ends, discs of the cylinder's radius perpendicular to its axis e, span
    2 r sqrt(1 - e_k^2) along axis k."""
    e = (solid.end - solid.start) / np.linalg.norm(solid.end - solid.start)
    span = 2.0 * solid.radius * np.sqrt(np.clip(1.0 - e * e, 0.0, 1.0))
    return (span <= FLAT_WITHIN * dx) & (2.0 * math.pi * solid.radius ** 2 >= dx ** (dim - 1))


def _flat_polygon(solid, dim: int, dx: float) -> np.ndarray:
    """Edges of constant x_k (a horizontal edge: k = y; a vertical one: k = x)."""
    v = solid.vertices
    edge = np.roll(v, -1, axis=0) - v
    length = np.linalg.norm(edge, axis=1)
    return np.array([length[np.abs(edge[:, k]) <= FLAT_WITHIN * dx].sum() >= dx
                     for k in range(dim)])


def _flat_mesh(solid, dim: int, dx: float) -> np.ndarray:
    """Triangles of constant x_k (their three corners within FLAT_WITHIN dx along k)."""
    p = solid.mesh.points[solid.mesh.triangles]  # (T, 3 corners, 3)
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    span = np.ptp(p, axis=1)  # (T, 3): each triangle's extent along each axis
    return np.array([area[span[:, k] <= FLAT_WITHIN * dx].sum() >= dx ** (dim - 1)
                     for k in range(dim)])


# Which axes each shape has a flat face perpendicular to: (solid, dim, dx) -> bool (dim,).
# One entry per sphcli.geometry.shapes.REGION_SHAPES name (a test checks that).
FLAT_FACES = {
    "box": _flat_box,
    "circle": _flat_none,
    "sphere": _flat_none,
    "cylinder": _flat_cylinder,
    "polygon": _flat_polygon,
    "mesh": _flat_mesh,
}


def flat_axes(key: tuple, subtract: tuple, dim: int, dx: float) -> np.ndarray:
    """The axes along which the block's lattice keeps the offset 1/2: those its region or
    a region it subtracts has a flat face perpendicular to (their faces are the block's)."""
    flat = np.zeros(dim, dtype=bool)
    for k in (key, *subtract):
        flat |= FLAT_FACES[k[0]](_solid(k, dim), dim, dx)
    return flat


# --- the lattice's offset ---------------------------------------------------------------------

FILL_MODES = ("volume", "corner")  # a block's `fill` (sphcli.case.schema.Block)
# The fitted offset is taken once its count lies within FIT_TOLERANCE of volume / dx^dim
# (a quarter of the 1 % the filled volume is held to, so that the first candidates, 1/2
# and the sequence's first few, usually end the search), or within FIT_FLOOR particles
# where that is more (under 200 particles: a count is whole, half a particle is the best
# any offset can be sure of).
FIT_TOLERANCE = 0.0025
FIT_FLOOR = 0.5
N_OFFSETS = 16  # candidates tried at most (each one a filling of the bounding box)


def fill_mode(block) -> str:
    """A block's `fill`: as given, else "corner" for a boundary block (walls stay on the
    lattice of their bounding box's corner) and "volume" for a fluid one."""
    if block.fill is not None:
        return block.fill
    return "corner" if block.kind == "boundary" else "volume"


@functools.lru_cache(maxsize=8)
def offsets(free: tuple) -> tuple:
    """The candidate offsets f (dim,) of a lattice whose axes `free` may shift, in the
    order tried: 1/2 along every axis first (the corner lattice), then the additive
    recurrence f_i = frac(1/2 + i alpha) (Roberts' R_m sequence: alpha_j = g^-(j + 1), g
    the root > 1 of g^(m + 1) = g + 1 for m free axes; low-discrepancy, so that a few
    candidates cover [0, 1)^m evenly) on the free axes, 1/2 on the others."""
    free = np.asarray(free, dtype=bool)
    m = int(free.sum())
    out = [np.full(free.size, 0.5)]
    if m == 0:
        return tuple(out)
    g = 2.0
    for _ in range(64):
        g = (1.0 + g) ** (1.0 / (m + 1))
    alpha = g ** -np.arange(1, m + 1)
    for i in range(1, N_OFFSETS):
        f = np.full(free.size, 0.5)
        f[free] = np.mod(0.5 + i * alpha, 1.0)
        out.append(f)
    return tuple(out)


def _lattice_of(region: dict, solid, dx: float,
                f: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(origin, counts) of the lattice a region is filled on, its sites origin + (k + 1/2)
    dx: a box's block_lattice; any other region's sites lo + (k + f) dx from its bounding
    box's lower corner lo, below its upper corner (f = 1/2: the corner lattice)."""
    if region["shape"] == "box":
        from sphcli.state import lattice_counts

        return (np.asarray(region["lower"], dtype=np.float64),
                lattice_counts(region["lower"], region["upper"], dx))
    lo = np.asarray(solid.lower, dtype=np.float64)
    hi = np.asarray(solid.upper, dtype=np.float64)
    f = np.full(lo.size, 0.5) if f is None else f
    counts = np.maximum(np.ceil((hi - lo) / dx - f), 0).astype(np.int64)
    return lo + (f - 0.5) * dx, counts


def _grid(lo: np.ndarray, counts: np.ndarray, dx: float, s0: int = 0,
          s1: int | None = None) -> np.ndarray:
    """The sites (dim, n) of the lattice lo + (k + 1/2) dx, k < counts, slabs s0:s1 along
    the first axis, in meshgrid "ij" order (sphcli.state.block_lattice's)."""
    axes = [lo[k] + (np.arange(counts[k]) + 0.5) * dx for k in range(lo.size)]
    grids = np.meshgrid(axes[0][s0:s1], *axes[1:], indexing="ij")
    return np.stack([g.ravel() for g in grids])


def _lattice_mask(solid, lo: np.ndarray, counts: np.ndarray, dx: float) -> np.ndarray:
    """Which sites of the lattice (lo, counts) lie in the solid: its own whole-lattice test
    where it has one (a mesh's, by columns), else inside() a chunk of slabs at a time."""
    if hasattr(solid, "lattice_inside"):
        return np.asarray(solid.lattice_inside(lo, counts, dx), dtype=bool)
    per_slab = max(int(np.prod(counts[1:])), 1)
    step = max(_CHUNK // per_slab, 1)
    return np.concatenate([solid.inside(_grid(lo, counts, dx, s0, s0 + step))
                           for s0 in range(0, int(counts[0]), step)])


def _sites(block, dim: int, dx: float) -> np.ndarray:
    return _sites_of(_key(block), tuple(_key(r) for r in block.subtract), dim, dx,
                     fill_mode(block))


def _fill(region: dict, key: tuple, subtract: tuple, dim: int, dx: float,
          f: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(origin, counts, keep, apart) of the lattice of offset f: which of its sites the
    block keeps, and whether the subtracted regions look inside the region and apart (their
    bounding boxes in its bounding box, no site in one of them outside the region or in
    two of them; else the block's exact volume, which assumes so, is not its volume)."""
    solid = _solid(key, dim)
    lo, counts = _lattice_of(region, solid, dx, f)
    n = int(np.prod(counts))
    if n == 0:
        return lo, counts, np.zeros(0, dtype=bool), True
    keep = (np.ones(n, dtype=bool) if region["shape"] == "box"
            else _lattice_mask(solid, lo, counts, dx))
    if not subtract:
        return lo, counts, keep, True
    inside = keep.copy()
    taken = np.zeros(n, dtype=np.int32)
    apart = True
    for r in subtract:
        sub = _solid(r, dim)
        apart &= bool(np.all(sub.lower >= solid.lower) and np.all(sub.upper <= solid.upper))
        m = _lattice_mask(sub, lo, counts, dx)
        taken += m
        keep &= ~m
    return lo, counts, keep, apart and not np.any(taken[~inside]) and taken.max() <= 1


@functools.lru_cache(maxsize=4)
def _sites_of(key: tuple, subtract: tuple, dim: int, dx: float, fill: str) -> np.ndarray:
    """The sites of the block's lattice inside its region and outside every region it
    subtracts, the lattice's offset fitted to the block's volume where fill = "volume"
    (the module's docstring). Cached: the loader, `check`'s count and the run's setup
    each need a shaped block's sites."""
    region = dict(zip(_REGION_KEYS, key))
    lo, counts, keep, apart = _fill(region, key, subtract, dim, dx, None)
    free = (~flat_axes(key, subtract, dim, dx) if fill == "volume" and apart
            else np.zeros(dim, dtype=bool))  # a box's faces are flat: free is all False
    if free.any():
        target = (_solid(key, dim).volume
                  - sum(_solid(r, dim).volume for r in subtract)) / dx ** dim
        tol = max(FIT_TOLERANCE * target, FIT_FLOOR)
        best = abs(int(keep.sum()) - target)
        for f in offsets(tuple(free.tolist()))[1:]:
            if best <= tol:
                break
            o, c, k, _ = _fill(region, key, subtract, dim, dx, f)
            err = abs(int(k.sum()) - target)
            if err < best:
                lo, counts, keep, best = o, c, k, err
    x = (np.zeros((dim, 0)) if keep.size == 0
         else np.ascontiguousarray(_grid(lo, counts, dx)[:, keep]))
    x.flags.writeable = False
    return x


def block_sites(block, dim: int, dx: float) -> np.ndarray:
    """The lattice sites (dim, n) a block fills (before overlaps with earlier blocks and
    bodies are settled); a fresh array."""
    if is_plain_box(block):
        from sphcli.state import block_lattice

        return block_lattice(block.lower, block.upper, dx)
    return np.array(_sites(block, dim, dx))


def site_count(block, dim: int, dx: float) -> int:
    """How many sites block_sites gives; a plain box's without building them (Python ints:
    no overflow)."""
    if is_plain_box(block):
        from sphcli.state import lattice_counts

        return math.prod(int(c) for c in lattice_counts(block.lower, block.upper, dx))
    return int(_sites(block, dim, dx).shape[1])


def block_contains(block, dim: int, x: np.ndarray) -> np.ndarray:
    """Which points x (dim, n) the block's region covers (its shape less what it
    subtracts); a box covers [lower, upper) as asked, not as its lattice rounds it."""
    inside = solid_of(block, dim).inside(x)
    for r in block.subtract:
        if inside.any():
            inside &= ~solid_of(r, dim).inside(x)
    return inside


def fill_box(block, x: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """The box a block's lattice fills, for its initial pressure field (its top face is
    the free surface of a hydrostatic start): a box block's [lower, lower + round(extent /
    dx) dx] as before; any other region's sites x (dim, n) (on the lattice, before any
    jitter), widened by dx/2."""
    if block.shape == "box":
        from sphcli.state import lattice_counts

        lo = np.asarray(block.lower, dtype=np.float64)
        return lo, lo + lattice_counts(block.lower, block.upper, dx) * dx
    if x.shape[1] == 0:
        return np.zeros(x.shape[0]), np.zeros(x.shape[0])
    return x.min(axis=1) - 0.5 * dx, x.max(axis=1) + 0.5 * dx


def block_volume(block, dim: int) -> float:
    """The exact volume of a block's region less the exact volumes of the regions it
    subtracts (exact when those lie inside it and apart from each other)."""
    v = solid_of(block, dim).volume
    return float(v - sum(solid_of(r, dim).volume for r in block.subtract))


def region_volumes(case) -> dict[str, dict]:
    """Each block that is not a plain box (sphcli.state.block_rounding reports those):
    {"blocks.N": {"shape", "volume" (exact, m^dim), "filled_volume" (particles x dx^dim),
    "particles"}}, the particles being the block's lattice sites before earlier blocks and
    bodies take theirs."""
    dim, dx = case.domain.dimension, case.particles.dx
    out = {}
    for i, b in enumerate(case.blocks):
        if is_plain_box(b):
            continue
        n = site_count(b, dim, dx)
        out[f"blocks.{i}"] = {"shape": b.shape, "subtracted": [r.shape for r in b.subtract],
                              "volume": block_volume(b, dim), "filled_volume": n * dx ** dim,
                              "particles": n}
    return out


def format_region_volume(key: str, r: dict, dim: int) -> str:
    """`blocks.0 (circle): volume 0.0314159 m^2, filled 0.03136 m^2 by 784 particles
    (-0.18 %)`."""
    shape = r["shape"] + "".join(f" - {s}" for s in r["subtracted"])
    rel = (r["filled_volume"] / r["volume"] - 1.0) * 100.0 if r["volume"] > 0 else math.inf
    return (f"{key} ({shape}): volume {r['volume']:.6g} m^{dim}, filled "
            f"{r['filled_volume']:.6g} m^{dim} by {r['particles']} particles ({rel:+.3g} %)")


GEOMETRY_DIR = "geometry"


def write_block_surfaces(run_dir, case) -> list[str]:
    """Each block's outline as geometry/block_N.vtu (ParaView): line segments in 2D,
    triangles in 3D; the regions it subtracts as further cells. Returns the files written
    (relative to run_dir)."""
    from pathlib import Path

    from sphcli.io.vtu import write_vtu

    dim = case.domain.dimension
    folder = Path(run_dir) / GEOMETRY_DIR
    folder.mkdir(exist_ok=True)
    written = []
    for i, b in enumerate(case.blocks):
        parts = [solid_of(b, dim).surface()] + [solid_of(r, dim).surface() for r in b.subtract]
        pts, conn, offs, types = [], [], [], []
        n_pts = n_conn = 0
        for p, c, o, t in parts:
            pts.append(p)
            conn.append(c + n_pts)
            offs.append(o + n_conn)
            types.append(t)
            n_pts += p.shape[0]
            n_conn += c.size
        rel = f"{GEOMETRY_DIR}/block_{i}.vtu"
        write_vtu(Path(run_dir) / rel, np.ascontiguousarray(np.concatenate(pts), dtype="<f8"),
                  {}, {}, (np.concatenate(conn).astype("<i8"),
                           np.concatenate(offs).astype("<i8"), np.concatenate(types)))
        written.append(rel)
    return written
