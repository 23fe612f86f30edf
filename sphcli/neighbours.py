"""The neighbour machinery of a solver: the cell grid, the cell-order sort of the particle
state, the threads' work split and the neighbour lists the density pass fills and the
later passes walk.

What the compiled passes take about the grid (cell_start, dims, periodic flags, box,
groups, lists and counts) lives here, so a pass call reads ``nb.cell_start, nb.dims,
nb.per, nb.box, nb.groups, ..., nb.nl, nb.cnt`` from one place.
"""
from __future__ import annotations

import numpy as np

from sphcli.grid import SEARCH_MODES, GridSpec, NeighbourGrid, wrap_positions
from sphcli.particles import ParticleState


def list_capacity(lattice_neighbours: float) -> int:
    """Initial neighbour-list capacity: twice the lattice's neighbours (grown on overflow)."""
    return max(16, int(2 * lattice_neighbours) + 8)


class Neighbours:
    def __init__(self, spec: GridSpec, search: str, n: int, threads: int, dim: int,
                 lattice_neighbours: float):
        self.spec = spec
        self.grid = NeighbourGrid(spec, n)
        self.split = SEARCH_MODES[search].groups
        self.threads = threads
        self.dim = dim
        self.dims = spec.dims
        self.per = spec.periodic
        self.box = spec.box
        self.lower = np.asarray(spec.lower, dtype=np.float64)
        self.cnt = np.zeros(n, dtype=np.int64)
        self.nl = np.zeros((n, list_capacity(lattice_neighbours)), dtype=np.uint32)
        self.groups = None

    @property
    def cell_start(self) -> np.ndarray:
        return self.grid.cell_start

    def sort(self, state: ParticleState) -> None:
        """Bin the particles, put the state in cell order and split the cells among the
        threads (the split depends on where the particles are)."""
        state.reorder(self.grid.sort(state.pos))
        self.groups = self.split(self.grid.cell_start, self.dims, self.threads, self.dim)

    def fits(self, longest: int) -> bool:
        """Whether the lists held the longest one a pass found; if not, grow them (the
        caller repeats the pass: nothing was lost but its time)."""
        if longest <= self.nl.shape[1]:
            return True
        self.nl = np.zeros((self.nl.shape[0], int(longest * 1.25) + 8), dtype=np.uint32)
        return False

    def wrap(self, pos: np.ndarray) -> None:
        """Fold positions back into the box along periodic axes."""
        if self.per.any():
            wrap_positions(pos, self.lower, self.spec.length, self.per)
