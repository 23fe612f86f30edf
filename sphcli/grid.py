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

from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

_jit = nb.njit(cache=True)
_inline = nb.njit(cache=True, inline="always")




@dataclass(frozen=True)
class GridSpec:
    """Geometry of the cell grid. Arrays are 3 long (a 2D grid has nz = 1): cells per axis,
    cell size per axis (each >= H), periodic flags and box lengths (for minimum images)."""

    lower: np.ndarray  # (dim,)
    cell: np.ndarray  # (3,)
    dims: np.ndarray  # (3,) int64: nx, ny, nz
    periodic: np.ndarray  # (3,) int64, 1 for a periodic axis
    length: np.ndarray  # (3,) box length per axis

    @property
    def ncells(self) -> int:
        return int(np.prod(self.dims))

    @property
    def box(self) -> np.ndarray:
        """[Lx, Ly, Lz, 1/Lx, 1/Ly, 1/Lz]: what the pair loops need for minimum images."""
        L = np.where(self.length > 0, self.length, 1.0)
        return np.concatenate([L, 1.0 / L])


def make_grid(lower, upper, H: float, periodic=None) -> GridSpec:
    """Cells of side >= H tiling the box exactly along every axis.

    A periodic axis needs at least 3 cells (so that the stencil's -1 and +1 neighbours are
    different cells); along the slab axis (the last one) the count is made even so that the
    wrap-around pair (last slab, slab 0) falls in different phases. Raises ValueError
    when the box is too short for that.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    dim = lower.size
    per = np.zeros(3, dtype=np.int64)
    if periodic is not None:
        per[:dim] = np.asarray(periodic, dtype=bool)
    L = upper - lower
    dims = np.ones(3, dtype=np.int64)
    cell = np.ones(3)
    length = np.zeros(3)
    for k in range(dim):
        n = max(int(np.floor(L[k] / H * (1 + 1e-12))), 1)
        if per[k]:
            if k == dim - 1 and n % 2:
                n -= 1
            need = 4 if k == dim - 1 else 3
            if n < need:
                raise ValueError(
                    f"periodic axis {'xyz'[k]}: the box ({L[k]:g} m) must be at least "
                    f"{need} H = {need * H:g} m long")
        dims[k] = n
        cell[k] = L[k] / n
        length[k] = L[k]
    return GridSpec(lower=lower, cell=cell, dims=dims, periodic=per, length=length)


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
            ik = int(np.floor((pos[k, i] - lower[k]) * inv_cell[k]))
            if ik < 0:
                ik = 0
            elif ik >= dims[k]:
                ik = dims[k] - 1
            c += ik * stride
            stride *= dims[k]
        cells[i] = c


@nb.njit(cache=True, parallel=True)
def wrap_positions(pos, lower, length, periodic):
    """Bring particles back into the box along periodic axes."""
    dim = pos.shape[0]
    for i in nb.prange(pos.shape[1]):
        for k in range(dim):
            if periodic[k]:
                pos[k, i] = lower[k] + (pos[k, i] - lower[k]) % length[k]


@nb.njit(cache=True, inline="always", fastmath=True)
def min_image(d, periodic, L, invL):
    """Minimum-image separation along one axis (identity when not periodic)."""
    if periodic:
        return d - L * np.floor(d * invL + 0.5)
    return d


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
def _row(cell_start, ix, row_base, nx, px, spans, k):
    """Add the spans of cells ix-1 .. ix+1 of the row starting at cell row_base to
    spans[k:]: one span, or two when the row wraps around a periodic x axis."""
    lo = ix - 1
    hi = ix + 1
    if px:
        if lo < 0:
            spans[k, 0] = cell_start[row_base + nx - 1]
            spans[k, 1] = cell_start[row_base + nx]
            k += 1
            lo = 0
        if hi >= nx:
            spans[k, 0] = cell_start[row_base]
            spans[k, 1] = cell_start[row_base + 1]
            k += 1
            hi = nx - 1
    else:
        lo = max(lo, 0)
        hi = min(hi, nx - 1)
    spans[k, 0] = cell_start[row_base + lo]
    spans[k, 1] = cell_start[row_base + hi + 1]
    return k + 1


@_inline
def _wrap(j, n, p):
    """Neighbour row/slab index j along an axis of n cells: wrapped if periodic, -1 if it
    falls outside a closed axis."""
    if j < 0:
        return n - 1 if p else -1
    if j >= n:
        return 0 if p else -1
    return j


MAX_HALF_SPANS = 10  # 3D periodic worst case: +x wrap, 2 for row iy+1, 2 for each iz+1 row
MAX_FULL_SPANS = 18


@_inline
def half_spans(cell_start, c, ix, iy, iz, dims, per, spans):
    """The forward spans of cell c, apart from the span that starts at i+1 (see
    own_span_end): the +x cell when it wraps, row (iy+1, iz) and, in 3D, rows
    (iy-1 .. iy+1, iz+1). Fills spans[k, 0:2]; returns how many."""
    nx = dims[0]
    ny = dims[1]
    nz = dims[2]
    k = 0
    if ix + 1 >= nx and per[0] and nx > 1:
        base = c - ix
        spans[k, 0] = cell_start[base]
        spans[k, 1] = cell_start[base + 1]
        k += 1
    jy = _wrap(iy + 1, ny, per[1])
    if jy >= 0 and ny > 1:
        k = _row(cell_start, ix, (jy + ny * iz) * nx, nx, per[0], spans, k)
    jz = _wrap(iz + 1, nz, per[2])
    if jz >= 0 and nz > 1:
        for dy in range(-1, 2):
            jy = _wrap(iy + dy, ny, per[1])
            if jy >= 0:
                k = _row(cell_start, ix, (jy + ny * jz) * nx, nx, per[0], spans, k)
    return k


@_inline
def own_span_end(cell_start, c, ix, nx):
    """End of the span that starts at i+1: the own cell and, if it follows in memory, the
    +x cell."""
    return cell_start[c + 2] if ix + 1 < nx else cell_start[c + 1]


@_inline
def full_spans(cell_start, ix, iy, iz, dims, per, spans):
    """All rows of the 3 x 3 (x 3) stencil around a cell, as spans."""
    nx = dims[0]
    ny = dims[1]
    nz = dims[2]
    k = 0
    for dz in range(-1, 2):
        jz = _wrap(iz + dz, nz, per[2]) if nz > 1 else (0 if dz == 0 else -1)
        if jz < 0:
            continue
        for dy in range(-1, 2):
            jy = _wrap(iy + dy, ny, per[1]) if ny > 1 else (0 if dy == 0 else -1)
            if jy < 0:
                continue
            k = _row(cell_start, ix, (jy + ny * jz) * nx, nx, per[0] and nx > 1, spans, k)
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


@_inline
def _dist2(pos, i, j, per, box):
    r2 = 0.0
    for k in range(pos.shape[0]):
        d = min_image(pos[k, i] - pos[k, j], per[k], box[k], box[3 + k])
        r2 += d * d
    return r2


@_jit
def pairs_brute(pos, H, per, box):
    """All pairs (i < j) closer than H (minimum image on periodic axes), by brute force."""
    n = pos.shape[1]
    out = []
    H2 = H * H
    for i in range(n):
        for j in range(i + 1, n):
            if _dist2(pos, i, j, per, box) < H2:
                out.append((i, j))
    return out


@_jit
def _cell_coords(c, dims):
    ix = c % dims[0]
    t = c // dims[0]
    return ix, t % dims[1], t // dims[1]


@_jit
def pairs_half(pos, cell_start, dims, per, box, H):
    """Pairs (i, j) closer than H found by the half stencil, in visiting order (tests)."""
    H2 = H * H
    out = []
    spans = np.empty((MAX_HALF_SPANS, 2), dtype=np.int64)
    for c in range(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        ns = half_spans(cell_start, c, ix, iy, iz, dims, per, spans)
        e0 = own_span_end(cell_start, c, ix, dims[0])
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(-1, ns):
                a = i + 1 if s < 0 else spans[s, 0]
                b = e0 if s < 0 else spans[s, 1]
                for j in range(a, b):
                    if _dist2(pos, i, j, per, box) < H2:
                        out.append((i, j))
    return out


@_jit
def pairs_full(pos, cell_start, dims, per, box, H):
    """Ordered pairs (i, j), i != j, closer than H found by the full stencil (tests)."""
    H2 = H * H
    out = []
    spans = np.empty((MAX_FULL_SPANS, 2), dtype=np.int64)
    for c in range(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        ns = full_spans(cell_start, ix, iy, iz, dims, per, spans)
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(ns):
                for j in range(spans[s, 0], spans[s, 1]):
                    if j != i and _dist2(pos, i, j, per, box) < H2:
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
def count_neighbours(pos, cell_start, dims, per, box, H):
    """Number of ordered neighbour pairs (i != j, r < H): neighbours per particle times n."""
    H2 = H * H
    total = 0
    for c in nb.prange(cell_start.size - 1):
        ix, iy, iz = _cell_coords(c, dims)
        spans = np.empty((MAX_FULL_SPANS, 2), dtype=np.int64)
        ns = full_spans(cell_start, ix, iy, iz, dims, per, spans)
        for i in range(cell_start[c], cell_start[c + 1]):
            for s in range(ns):
                for j in range(spans[s, 0], spans[s, 1]):
                    if j != i and _dist2(pos, i, j, per, box) < H2:
                        total += 1
    return total
