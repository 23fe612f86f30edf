"""Uniform cell grid and neighbour visitation (spec section 8).

Particles are binned into cells of side >= H by a counting sort and *reordered* so that
each cell's particles are contiguous: cell c holds particles cell_start[c] .. cell_start[c+1].
Cells are numbered x fastest (c = ix + nx (iy + ny iz)), so a run of neighbouring cells
along x is one contiguous span of particles. Both visitations below are built from spans:

- half stencil (the article's): each unique pair once. For particle i in cell (ix, iy, iz):
  the span from i+1 to the end of cell (ix+1, iy, iz) -- pairs inside the cell and with
  the +x cell -- then the 3-cell span of row (iy+1, iz) and, in 3D, the 3-cell spans of
  rows (iy-1..iy+1, iz+1): 4 forward offsets in 2D, 13 in 3D. A pair touches only its own
  slab (the last axis: z in 3D, y in 2D) and the next, so even slabs run in parallel, then
  odd slabs: no two threads ever write the same particle.
- full stencil (gather): each particle visits all 9/27 cells (3 rows in 2D, 9 in 3D), and
  writes only itself; each pair is computed twice.

Spans are loops over 0-based offsets or unsigned ranges: measured here, signed int64
indices make LLVM emit gathers for the wraparound check (3-5x slower in 3D).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

_jit = nb.njit(cache=True)
_inline = nb.njit(cache=True, inline="always")




@dataclass(frozen=True)
class GridSpec:
    """Geometry of the cell grid; dims is always 3 long (nz = 1 in 2D)."""

    lower: np.ndarray  # (dim,)
    cell: float
    dims: np.ndarray  # (3,) int64: nx, ny, nz

    @property
    def ncells(self) -> int:
        return int(np.prod(self.dims))


def make_grid(lower, upper, H: float) -> GridSpec:
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    n = np.maximum(np.floor((upper - lower) / H).astype(np.int64), 1)
    # Cells at least H wide: stretch them to tile the box exactly.
    cell = float(np.max((upper - lower) / n)) if n.size else H
    cell = max(cell, H)
    dims = np.ones(3, dtype=np.int64)
    dims[: lower.size] = np.maximum(np.ceil((upper - lower) / cell).astype(np.int64), 1)
    return GridSpec(lower=lower, cell=cell, dims=dims)


@nb.njit(cache=True, parallel=True)
def cell_of(pos, lower, inv_cell, dims, cells):
    """Cell index of each particle; particles outside the box go to the border cells
    (clamping never separates two particles closer than H by more than one cell)."""
    dim = pos.shape[0]
    n = pos.shape[1]
    for i in nb.prange(n):
        c = 0
        stride = 1
        for k in range(dim):
            ik = int(np.floor((pos[k, i] - lower[k]) * inv_cell))
            if ik < 0:
                ik = 0
            elif ik >= dims[k]:
                ik = dims[k] - 1
            c += ik * stride
            stride *= dims[k]
        cells[i] = c


@_jit
def counting_sort(cells, ncells, order, cell_start):
    """Stable counting sort: order[k] is the old index of the k-th particle in cell order;
    cell_start has ncells + 1 entries."""
    cell_start[:] = 0
    for i in range(cells.size):
        cell_start[cells[i] + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(cells.size):
        c = cells[i]
        order[fill[c]] = i
        fill[c] += 1


@nb.njit(cache=True, parallel=True)
def permute_columns(a, order, out):
    """out[:, k] = a[:, order[k]] for a (m, n) array."""
    m = a.shape[0]
    for k in nb.prange(order.size):
        o = order[k]
        for r in range(m):
            out[r, k] = a[r, o]


@nb.njit(cache=True, parallel=True)
def permute(a, order, out):
    for k in nb.prange(order.size):
        out[k] = a[order[k]]


@_inline
def row_span(cell_start, ix, row_base, nx):
    """Particle span of cells ix-1 .. ix+1 (clipped) in the row starting at cell row_base."""
    lo = ix - 1 if ix > 0 else 0
    hi = ix + 1 if ix + 1 < nx else nx - 1
    return cell_start[row_base + lo], cell_start[row_base + hi + 1]


@_inline
def half_spans(cell_start, c, ix, iy, iz, dims, spans):
    """The forward spans of cell c (excluding the own-cell/+x span, which starts at i+1).
    Fills spans[k, 0:2]; returns how many."""
    nx = dims[0]
    ny = dims[1]
    nz = dims[2]
    k = 0
    if iy + 1 < ny:
        s, e = row_span(cell_start, ix, (iy + 1 + ny * iz) * nx, nx)
        spans[k, 0] = s
        spans[k, 1] = e
        k += 1
    if iz + 1 < nz:
        for dy in range(-1, 2):
            jy = iy + dy
            if jy >= 0 and jy < ny:
                s, e = row_span(cell_start, ix, (jy + ny * (iz + 1)) * nx, nx)
                spans[k, 0] = s
                spans[k, 1] = e
                k += 1
    return k


@_inline
def own_span_end(cell_start, c, ix, nx):
    """End of the span that starts at i+1: the own cell and the +x cell."""
    return cell_start[c + 2] if ix + 1 < nx else cell_start[c + 1]


@_inline
def full_spans(cell_start, ix, iy, iz, dims, spans):
    """All rows of the 3 x 3 (x 3) stencil around a cell, each a 3-cell span."""
    nx = dims[0]
    ny = dims[1]
    nz = dims[2]
    k = 0
    for dz in range(-1, 2):
        jz = iz + dz
        if jz < 0 or jz >= nz:
            continue
        for dy in range(-1, 2):
            jy = iy + dy
            if jy < 0 or jy >= ny:
                continue
            s, e = row_span(cell_start, ix, (jy + ny * jz) * nx, nx)
            spans[k, 0] = s
            spans[k, 1] = e
            k += 1
    return k


def cell_groups(cell_start: np.ndarray, dims: np.ndarray, nthreads: int, dim: int) -> np.ndarray:
    """Split the cells into nthreads contiguous ranges holding equal numbers of particles
    (for the gather, where any split is race-free): boundaries (nthreads + 1,)."""
    n = cell_start[-1]
    targets = n * np.arange(nthreads + 1) / nthreads
    g = np.searchsorted(cell_start, targets, side="left").astype(np.int64)
    g[0] = 0
    g[-1] = cell_start.size - 1
    return np.maximum.accumulate(np.minimum(g, cell_start.size - 1))


def phase_groups(cell_start: np.ndarray, dims: np.ndarray, nthreads: int, dim: int) -> np.ndarray:
    """Balance the half-stencil phases across threads by particle count.

    Returns groups (2, nthreads + 1) of slab-list boundaries: in phase p, thread g takes
    slabs p + 2 k for groups[p, g] <= k < groups[p, g + 1]. Static even splitting of the
    slab list would leave a thread idle when the fluid fills only part of the box.
    """
    # Slabs are layers across the last axis (z in 3D, y in 2D); the dimension must be
    # given, since a 3D grid one cell thick along z also has dims[2] == 1.
    nslab = int(dims[dim - 1])
    per_slab = int(np.prod(dims[: dim - 1]))
    bounds = cell_start[:: per_slab][: nslab + 1]
    counts = np.diff(bounds)
    groups = np.zeros((2, nthreads + 1), dtype=np.int64)
    for p in range(2):
        c = counts[p::2]
        cum = np.concatenate(([0], np.cumsum(c)))
        targets = cum[-1] * np.arange(nthreads + 1) / nthreads
        g = np.searchsorted(cum, targets, side="left")
        g[0] = 0
        g[-1] = c.size
        groups[p] = np.maximum.accumulate(g)
    return groups


@_jit
def pairs_brute(pos, H):
    """All pairs (i < j) closer than H, by brute force (tests only)."""
    n = pos.shape[1]
    dim = pos.shape[0]
    out = []
    H2 = H * H
    for i in range(n):
        for j in range(i + 1, n):
            r2 = 0.0
            for k in range(dim):
                d = pos[k, i] - pos[k, j]
                r2 += d * d
            if r2 < H2:
                out.append((i, j))
    return out


@_jit
def _cell_coords(c, dims):
    ix = c % dims[0]
    t = c // dims[0]
    return ix, t % dims[1], t // dims[1]


@_jit
def pairs_half(pos, cell_start, dims, H):
    """Pairs (i, j) closer than H found by the half stencil, in sorted order (tests)."""
    H2 = H * H
    dim = pos.shape[0]
    out = []
    spans = np.empty((4, 2), dtype=np.int64)
    for c in range(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        ns = half_spans(cell_start, c, ix, iy, iz, dims, spans)
        e0 = own_span_end(cell_start, c, ix, dims[0])
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(-1, ns):
                a = i + 1 if s < 0 else spans[s, 0]
                b = e0 if s < 0 else spans[s, 1]
                for j in range(a, b):
                    r2 = 0.0
                    for k in range(dim):
                        d = pos[k, i] - pos[k, j]
                        r2 += d * d
                    if r2 < H2:
                        out.append((i, j))
    return out


@_jit
def pairs_full(pos, cell_start, dims, H):
    """Ordered pairs (i, j), i != j, closer than H found by the full stencil (tests)."""
    H2 = H * H
    dim = pos.shape[0]
    out = []
    spans = np.empty((9, 2), dtype=np.int64)
    for c in range(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        ns = full_spans(cell_start, ix, iy, iz, dims, spans)
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(ns):
                for j in range(spans[s, 0], spans[s, 1]):
                    if j == i:
                        continue
                    r2 = 0.0
                    for k in range(dim):
                        d = pos[k, i] - pos[k, j]
                        r2 += d * d
                    if r2 < H2:
                        out.append((i, j))
    return out


@dataclass(frozen=True)
class SearchMode:
    name: str
    doc: str
    groups: Callable  # (cell_start, dims, nthreads, dim) -> the work split the passes take


SEARCH_MODES = {
    m.name: m
    for m in (
        SearchMode("half", "the article's half stencil, each pair once, even/odd slab phases",
                   phase_groups),
        SearchMode("full", "full-stencil gather, each particle writes only itself",
                   cell_groups),
    )
}


class NeighbourGrid:
    """Owns the grid arrays and reorders particle arrays into cell order each step."""

    def __init__(self, spec: GridSpec, n: int):
        self.spec = spec
        self.inv_cell = 1.0 / spec.cell
        self.cells = np.empty(n, dtype=np.int64)
        self.order = np.empty(n, dtype=np.int64)
        self.cell_start = np.zeros(spec.ncells + 1, dtype=np.int64)

    def sort(self, pos):
        """Bin pos (dim, n) and compute the cell order; the caller permutes its arrays."""
        cell_of(pos, self.spec.lower, self.inv_cell, self.spec.dims, self.cells)
        counting_sort(self.cells, self.spec.ncells, self.order, self.cell_start)
        return self.order


@nb.njit(cache=True, parallel=True)
def count_neighbours(pos, cell_start, dims, H):
    """Number of ordered neighbour pairs (i != j, r < H): neighbours per particle times n."""
    H2 = H * H
    dim = pos.shape[0]
    total = 0
    for c in nb.prange(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        spans = np.empty((9, 2), dtype=np.int64)
        ns = full_spans(cell_start, ix, iy, iz, dims, spans)
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(ns):
                for j in range(spans[s, 0], spans[s, 1]):
                    r2 = 0.0
                    for k in range(dim):
                        d = pos[k, i] - pos[k, j]
                        r2 += d * d
                    if r2 < H2 and j != i:
                        total += 1
    return total
