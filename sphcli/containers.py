"""The [container] box as a set of planes (collisions: sphcli/bodies/collide.py).

A plane is a row (n_1 .. n_d, d) of the planes array: the fluid side is n . x >= d.
A box container has 2 d planes with inward normals.
"""
from __future__ import annotations

import numpy as np


def container_box(case) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The [container] box's lower and upper corners: its own, or the domain's where it
    gives none."""
    c, d = case.container, case.domain
    return (c.lower if c.lower is not None else d.lower,
            c.upper if c.upper is not None else d.upper)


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
