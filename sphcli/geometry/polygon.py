"""Simple polygons (2D): the inside test (crossing number, numba), self-intersection, area."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _crossing_inside(px, py, vx, vy):  # pragma: no cover - compiled
    """Crossing-number test of every point (px, py) against the closed polygon (vx, vy):
    a horizontal ray to +x crosses the edges an odd number of times from inside. Edges are
    half-open in y (an edge counts when y lies in [min y, max y)), so a ray through a
    vertex counts it once; either orientation, non-convex polygons alike."""
    n = px.size
    m = vx.size
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        x, y = px[i], py[i]
        inside = False
        j = m - 1
        for k in range(m):
            yk, yj = vy[k], vy[j]
            if (yk > y) != (yj > y):
                xc = vx[k] + (y - yk) * (vx[j] - vx[k]) / (yj - yk)
                if x < xc:
                    inside = not inside
            j = k
        out[i] = inside
    return out


def inside_polygon(vertices: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Which points x (2, n) lie inside the polygon vertices (m, 2)."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    return _crossing_inside(np.ascontiguousarray(x[0]), np.ascontiguousarray(x[1]),
                            np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]))


def signed_area(vertices: np.ndarray) -> float:
    """The shoelace area: > 0 counter-clockwise."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a, b, p, tol) -> bool:
    return (min(a[0], b[0]) - tol <= p[0] <= max(a[0], b[0]) + tol
            and min(a[1], b[1]) - tol <= p[1] <= max(a[1], b[1]) + tol)


def _segments_meet(a, b, c, d, tol: float) -> bool:
    """Whether the closed segments ab and cd share a point (collinear overlaps included)."""
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if ((o1 > tol and o2 < -tol) or (o1 < -tol and o2 > tol)) and \
            ((o3 > tol and o4 < -tol) or (o3 < -tol and o4 > tol)):
        return True
    return any(abs(o) <= tol and _on_segment(s, e, p, np.sqrt(tol))
               for o, s, e, p in ((o1, a, b, c), (o2, a, b, d), (o3, c, d, a), (o4, c, d, b)))


def self_intersection(vertices: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges (i, j) (edge i joins vertex i to i + 1) that meet other than
    at the vertex two neighbouring edges share, or None for a simple polygon. O(m^2)."""
    v = np.asarray(vertices, dtype=np.float64)
    m = v.shape[0]
    scale = float(np.ptp(v, axis=0).max()) or 1.0
    tol = 1e-12 * scale * scale
    for i in range(m):
        a, b = v[i], v[(i + 1) % m]
        for j in range(i + 1, m):
            if j == i + 1 or (i == 0 and j == m - 1):
                # neighbours share one vertex: they may only fold back onto each other
                c, d = v[j], v[(j + 1) % m]
                shared, other = (b, d) if j == i + 1 else (a, c)
                far = a if j == i + 1 else b
                if abs(_orient(far, shared, other)) <= tol and \
                        np.dot(far - shared, other - shared) > 0.0:
                    return i, j
                continue
            if _segments_meet(a, b, v[j], v[(j + 1) % m], tol):
                return i, j
    return None
