"""Initial particle arrays (structure of arrays, shape (dim, n)) from the case's blocks."""
from __future__ import annotations

import numpy as np

from sphcli.case.schema import Case


def block_lattice(lower, upper, dx: float) -> np.ndarray:
    """Lattice sites at spacing dx filling [lower, upper), half a spacing from each face."""
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    counts = np.maximum(np.round((upper - lower) / dx).astype(np.int64), 0)
    axes = [lower[k] + (np.arange(counts[k]) + 0.5) * dx for k in range(lower.size)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids])


def initial_particles(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of all fluid blocks, in block order."""
    dx = case.particles.dx
    pos, vel = [], []
    for b in case.blocks:
        x = block_lattice(b.lower, b.upper, dx)
        v = np.zeros_like(x)
        if b.velocity is not None:
            v[:] = np.asarray(b.velocity, dtype=np.float64)[:, None]
        pos.append(x)
        vel.append(v)
    return np.ascontiguousarray(np.concatenate(pos, axis=1)), np.ascontiguousarray(
        np.concatenate(vel, axis=1))


def count_particles(case: Case) -> int:
    dx = case.particles.dx
    total = 0
    for b in case.blocks:
        counts = np.maximum(np.round((np.asarray(b.upper) - np.asarray(b.lower)) / dx), 0)
        total += int(np.prod(counts))
    return total
