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


@nb.njit(cache=True, inline="always", error_model="numpy")
def _worst_plane(pos, i, planes, dim):
    """The face particle i is farthest behind (signed distance < 0), or -1 if inside."""
    worst = -1
    smin = 0.0
    for p in range(planes.shape[0]):
        s = -planes[p, dim]
        for k in range(dim):
            s += planes[p, k] * pos[k, i]
        if s < smin:
            smin = s
            worst = p
    return worst, smin


@nb.njit(cache=True, parallel=True, error_model="numpy")
def collide(pos, vel, kind, planes, elasticity):
    """Move particles found behind a face back onto it and reflect their approaching
    normal velocity, v <- v - (1 + e) v_n n, which turns v_n into -e v_n. Up to 3 rounds,
    deepest face first: a particle may lie behind several faces (in a corner), and for a
    general polytope fixing one may not fix the others. The container is at rest here.
    Boundary particles (kind != 0) move only as prescribed and are skipped.
    Returns how many particles are still outside after the rounds (penetrations)."""
    dim = pos.shape[0]
    n = pos.shape[1]
    outside = 0
    for i in nb.prange(n):
        if kind[i] != 0:
            continue
        p, s = _worst_plane(pos, i, planes, dim)
        rounds = 0
        while p >= 0 and rounds < 3:
            vn = 0.0
            for k in range(dim):
                pos[k, i] -= s * planes[p, k]
                vn += vel[k, i] * planes[p, k]
            if vn < 0.0:
                for k in range(dim):
                    vel[k, i] -= (1.0 + elasticity) * vn * planes[p, k]
            rounds += 1
            p, s = _worst_plane(pos, i, planes, dim)
        # A particle moved onto a face may read as 1 ulp behind it: not a penetration.
        if p >= 0 and s < -1e-12 * (1.0 + abs(planes[p, dim])):
            outside += 1
    return outside
