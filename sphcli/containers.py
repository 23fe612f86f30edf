"""Rigid containers as sets of planes, and the collision response of spec section 7.

A plane is a row (n_1 .. n_d, d) of the planes array: the fluid side is n . x >= d.
A box container has 2 d planes with inward normals.
"""
from __future__ import annotations

import numba as nb
import numpy as np


def box_planes(lower, upper) -> np.ndarray:
    """Inward-facing planes of an axis-aligned box."""
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    dim = lower.size
    planes = np.zeros((2 * dim, dim + 1))
    for k in range(dim):
        planes[2 * k, k] = 1.0
        planes[2 * k, dim] = lower[k]
        planes[2 * k + 1, k] = -1.0
        planes[2 * k + 1, dim] = -upper[k]
    return planes


@nb.njit(cache=True, parallel=True)
def collide(pos, vel, planes, elasticity):
    """Move particles found behind a face back onto it and reflect their approaching
    normal velocity, v <- v - (1 + e) v_n n. Up to 3 sweeps: a particle may lie behind
    several faces (in a corner) and fixing one may not fix the others for a general
    polytope. The container is at rest here (moving bodies come with issue 4).
    Returns the number of particles still outside after the sweeps (penetrations)."""
    dim = pos.shape[0]
    n = pos.shape[1]
    nplanes = planes.shape[0]
    outside = 0
    for i in nb.prange(n):
        bad = 0
        for sweep in range(3):
            moved = False
            for p in range(nplanes):
                s = -planes[p, dim]
                for k in range(dim):
                    s += planes[p, k] * pos[k, i]
                if s < 0.0:
                    moved = True
                    vn = 0.0
                    for k in range(dim):
                        pos[k, i] -= s * planes[p, k]
                        vn += vel[k, i] * planes[p, k]
                    if vn < 0.0:
                        for k in range(dim):
                            vel[k, i] -= (1.0 + elasticity) * vn * planes[p, k]
            if not moved:
                break
        for p in range(nplanes):
            s = -planes[p, dim]
            for k in range(dim):
                s += planes[p, k] * pos[k, i]
            # Round-off tolerance: a particle placed on a face may read as 1 ulp behind.
            if s < -1e-12 * (1.0 + abs(planes[p, dim])):
                bad = 1
        outside += bad
    return outside
