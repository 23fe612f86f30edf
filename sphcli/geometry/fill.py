"""Fluid regions on the dx lattice: the sites a block fills, which points it covers, its
volumes for `sphcli check`, and its surface for the run directory.

A box block without `subtract` is filled exactly as before shapes existed
(sphcli.state.block_lattice: round(extent / dx) sites along each axis from its lower corner,
half a spacing in from the faces). Any other region is filled on the lattice of its
bounding box: sites lower + (k + 1/2) dx, those inside the region kept; so a flat face on
the bounding box's lower side keeps the dx/2 offset of a box's faces. The regions in
`subtract` are then removed (a site inside any of them is dropped).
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


def _lattice_of(region: dict, solid, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, counts) of the lattice a region is filled on: a box's block_lattice, any
    other region's bounding box's (sites lower + (k + 1/2) dx below its upper corner)."""
    if region["shape"] == "box":
        from sphcli.state import lattice_counts

        return (np.asarray(region["lower"], dtype=np.float64),
                lattice_counts(region["lower"], region["upper"], dx))
    lo = np.asarray(solid.lower, dtype=np.float64)
    hi = np.asarray(solid.upper, dtype=np.float64)
    return lo, np.maximum(np.ceil((hi - lo) / dx - 0.5), 0).astype(np.int64)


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
    return _sites_of(_key(block), tuple(_key(r) for r in block.subtract), dim, dx)


@functools.lru_cache(maxsize=4)
def _sites_of(key: tuple, subtract: tuple, dim: int, dx: float) -> np.ndarray:
    """The sites of the block's lattice inside its region and outside every region it
    subtracts. Cached: the loader, `check`'s count and the run's setup each need a shaped
    block's sites."""
    region = dict(zip(_REGION_KEYS, key))
    solid = _solid(key, dim)
    lo, counts = _lattice_of(region, solid, dx)
    if int(np.prod(counts)) == 0:
        x = np.zeros((dim, 0))
    else:
        keep = (np.ones(int(np.prod(counts)), dtype=bool) if region["shape"] == "box"
                else _lattice_mask(solid, lo, counts, dx))
        for r in subtract:
            keep &= ~_lattice_mask(_solid(r, dim), lo, counts, dx)
        x = np.ascontiguousarray(_grid(lo, counts, dx)[:, keep])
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
