"""Signed distances to walls: polylines (2D) and triangle surfaces (3D), open or closed,
compiled with numba.

The sign is that of the pseudo-normal of the feature (segment or triangle interior, edge,
vertex) that holds the nearest point (Baerentzen & Aanaes 2005, "Signed distance
computation using the angle weighted pseudonormal", IEEE TVCG 11(3)): for a closed curve or
surface it is exact, concave and convex corners alike; for an open one it is the side of
the nearest feature, meaningful away from the rim (the `end` / `border` flags mark the
points beyond it)."""
from __future__ import annotations

import math

import numba
import numpy as np

# --- 2D: polylines ---------------------------------------------------------------------------


@numba.njit(cache=True, parallel=True)
def _polyline_distance(px, py, vx, vy, wx, wy, closed):  # pragma: no cover
    """Signed distance of every point (px, py) to the polyline (vx, vy) (segment k joins
    vertex k to k + 1, mod V when closed); (wx, wy): the pseudo-normal of each vertex (the
    sum of its segments' unit left normals). Ties go
    to the first feature found, except that an end vertex yields to any other feature."""
    n = px.size
    nv = vx.size
    nseg = nv if closed else nv - 1
    d = np.empty(n)
    end = np.zeros(n, dtype=np.bool_)
    for i in numba.prange(n):
        x, y = px[i], py[i]
        best = np.inf
        side = 0.0
        at_end = False
        for k in range(nseg):
            j = k + 1 if k + 1 < nv else 0
            ax, ay = vx[k], vy[k]
            ex, ey = vx[j] - ax, vy[j] - ay
            rx, ry = x - ax, y - ay
            t = (rx * ex + ry * ey) / (ex * ex + ey * ey)
            if t <= 0.0:  # vertex k
                q = k
                cx, cy = ax, ay
            elif t >= 1.0:  # vertex j
                q = j
                cx, cy = vx[j], vy[j]
            else:  # the segment's interior
                q = -1
                cx, cy = ax + t * ex, ay + t * ey
            dx, dy = x - cx, y - cy
            d2 = dx * dx + dy * dy
            is_end = (not closed) and (q == 0 or q == nv - 1)
            if d2 < best or (d2 == best and at_end and not is_end):
                best = d2
                at_end = is_end
                if q < 0:
                    side = ex * ry - ey * rx  # (e x r) . z: > 0 on the left
                else:
                    side = dx * wx[q] + dy * wy[q]
        d[i] = math.sqrt(best) if side >= 0.0 else -math.sqrt(best)
        end[i] = at_end
    return d, end


def _polyline_normals(v: np.ndarray, closed: bool) -> np.ndarray:
    """The pseudo-normal of each vertex (V, 2): the sum of the unit left normals of the
    segments that meet there (one at an end of an open polyline)."""
    nxt = np.roll(v, -1, axis=0) if closed else v[1:]
    e = nxt - v[: nxt.shape[0]]
    length = np.hypot(e[:, 0], e[:, 1])
    if np.any(length == 0.0):
        k = int(np.flatnonzero(length == 0.0)[0])
        raise ValueError(f"polyline: segment {k} has zero length (vertices {k} and "
                         f"{(k + 1) % v.shape[0]} coincide)")
    nrm = np.c_[-e[:, 1], e[:, 0]] / length[:, None]
    w = np.zeros_like(v)
    w[: nrm.shape[0]] += nrm  # segment k starts at vertex k
    w[np.arange(1, nrm.shape[0] + 1) % v.shape[0]] += nrm  # and ends at vertex k + 1
    return w


def polyline_distance(x, vertices, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Signed Euclidean distance of points x (2, n) to the polyline vertices (V, 2), V >= 2:
    v0 -> v1 -> ... -> v_{V-1} (and back to v0 when closed). Returns (d, end): d (n,),
    positive on the left of the direction of travel (for a closed counter-clockwise polygon:
    positive inside), the sign that of the pseudo-normal of the nearest feature (a
    segment's normal, at a vertex the sum of its two segments' unit normals); end (n,)
    True where the nearest point of an open polyline is its first or last vertex (the
    point lies beyond an end; on a tie another feature wins); all False when closed.
    Points on the polyline get d = 0. O(n V), parallel over the points."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
        raise ValueError(f"polyline: vertices must be (V, 2) with V >= 2, got shape "
                         f"{v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("polyline: vertices must be finite")
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != 2:
        raise ValueError(f"polyline_distance: points must be (2, n), got shape {x.shape}")
    closed = bool(closed)
    if closed and v.shape[0] < 3:
        raise ValueError(f"polyline: a closed polyline needs at least 3 vertices, got "
                         f"{v.shape[0]}")
    w = _polyline_normals(v, closed)
    return _polyline_distance(np.ascontiguousarray(x[0]), np.ascontiguousarray(x[1]),
                              np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]),
                              np.ascontiguousarray(w[:, 0]), np.ascontiguousarray(w[:, 1]),
                              closed)
