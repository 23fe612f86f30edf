"""Measurements on particle frames, shared by the validation tests and postprocess/."""
from __future__ import annotations

import numpy as np


def surge_front(points: np.ndarray, dx: float, wall_x: float = 0.0, axis: int = 0,
                min_count: int = 2) -> float:
    """Distance from the wall to the leading edge of the surge along `axis`.

    The leading edge is the farthest lattice-width bin holding at least `min_count`
    particles, plus half a spacing (a particle's share of the fluid reaches dx/2 beyond its
    centre), so a single droplet thrown ahead does not count as the front.
    """
    x = points[:, axis] - wall_x
    if x.size == 0:
        return 0.0
    bins = np.floor(x / dx).astype(np.int64)
    bins = bins[bins >= 0]
    counts = np.bincount(bins)
    occupied = np.nonzero(counts >= min_count)[0]
    if occupied.size == 0:
        return float(x.max() + 0.5 * dx)
    in_last = np.floor(x / dx).astype(np.int64) == occupied[-1]
    return float(x[in_last].max() + 0.5 * dx)


def column_height(points: np.ndarray, dx: float, wall_x: float = 0.0, axis: int = 0,
                  up: int = 1, width: float | None = None) -> float:
    """Height of the fluid at the wall: the highest particle within `width` (default 2 dx)
    of it, plus half a spacing."""
    w = 2.0 * dx if width is None else width
    near = points[points[:, axis] - wall_x < w]
    if near.size == 0:
        return 0.0
    return float(near[:, up].max() + 0.5 * dx)
