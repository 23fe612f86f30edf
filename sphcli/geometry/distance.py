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
from dataclasses import dataclass

import numba
import numpy as np

# --- 2D: polylines ---------------------------------------------------------------------------


@numba.njit(cache=True, parallel=True)
def _polyline_distance(px, py, vx, vy, wx, wy, closed):  # pragma: no cover
    """Signed distance of every point (px, py) to the polyline (vx, vy) (segment k joins
    vertex k to k + 1, mod V when closed); (wx, wy): the pseudo-normal of each vertex (the
    sum of its segments' unit left normals). Ties go to the first feature found, except
    that an end vertex yields to any other feature."""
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


# --- 3D: triangle surfaces -------------------------------------------------------------------

# The feature of a triangle that holds the nearest point (_closest_on_triangle): its local
# vertex 0, 1 or 2; its edge 0 (vertices 0-1), 1 (1-2) or 2 (2-0); or its interior.
_EDGE0 = 3
_FACE = 6
# Cells of the point binning: at most this many (the cell then grows beyond reach).
_MAX_CELLS = 1 << 21
_MIN_CELLS = 1 << 12  # allowed however few the points and triangles


@numba.njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):  # pragma: no cover
    """The point of triangle abc nearest to p and the feature holding it (0-2 a vertex,
    3-5 an edge, 6 the interior), by the Voronoi regions of its features (Ericson,
    Real-Time Collision Detection, 2005, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 0
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, _EDGE0
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, _EDGE0 + 2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), _EDGE0 + 1
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return (ax + v * abx + w * acx, ay + v * aby + w * acy, az + v * abz + w * acz, _FACE)


@numba.njit(cache=True)
def _bin_points(x, lo, h, nc):  # pragma: no cover - compiled
    """Counting sort of the points x (3, n) into the cells lo + h [i, i + 1) (i < nc per
    axis, C order): CSR offsets (cells + 1) and the point indices, ascending in each cell.
    Points outside the grid (or NaN) are left out."""
    n = x.shape[1]
    ncell = nc[0] * nc[1] * nc[2]
    cell = np.full(n, -1, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            f = (x[a, i] - lo[a]) / h
            if not (f >= 0.0 and f < nc[a]):
                c = -1
                break
            c = c * nc[a] + min(int(f), nc[a] - 1)
        cell[i] = c
        if c >= 0:
            start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    idx = np.empty(start[-1], dtype=np.int64)
    for i in range(n):
        c = cell[i]
        if c >= 0:
            idx[fill[c]] = i
            fill[c] += 1
    return start, idx


@numba.njit(cache=True)
def _bin_triangles(tlo, thi, use, reach, lo, h, nc):  # pragma: no cover - compiled
    """The triangles (ascending) whose bounding box (tlo, thi: (T, 3)) padded by reach
    overlaps each cell: CSR offsets (cells + 1) and triangle indices."""
    ncell = nc[0] * nc[1] * nc[2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    k0 = np.empty(3, dtype=np.int64)
    k1 = np.empty(3, dtype=np.int64)
    idx = np.empty(0, dtype=np.int64)
    for rep in range(2):
        if rep == 1:
            for c in range(ncell):
                start[c + 1] += start[c]
            fill = start[:-1].copy()
            idx = np.empty(start[-1], dtype=np.int64)
        for t in range(tlo.shape[0]):
            if not use[t]:
                continue
            for a in range(3):
                k0[a] = max(int(math.floor((tlo[t, a] - reach - lo[a]) / h)), 0)
                k1[a] = min(int(math.floor((thi[t, a] + reach - lo[a]) / h)), nc[a] - 1)
            for i in range(k0[0], k1[0] + 1):
                for j in range(k0[1], k1[1] + 1):
                    for k in range(k0[2], k1[2] + 1):
                        c = (i * nc[1] + j) * nc[2] + k
                        if rep == 0:
                            start[c + 1] += 1
                        else:
                            idx[fill[c]] = t
                            fill[c] += 1
    return start, idx


@numba.njit(cache=True, parallel=True)
def _surface_distance(x, p, tri, tlo, thi, fn, en, eb, vn, vb, reach, pstart, pidx, tstart,
                      tidx):  # pragma: no cover - compiled
    """Signed distance of the binned points to the triangles of their cells, NaN beyond
    reach; parallel over the cells, each point written by its own cell only, its triangles
    visited in ascending order (deterministic). Ties go to the first triangle found,
    except that a border feature yields to any other."""
    n = x.shape[1]
    d = np.full(n, np.nan)
    border = np.zeros(n, dtype=np.bool_)
    r2 = reach * reach
    for c in numba.prange(pstart.size - 1):
        if pstart[c] == pstart[c + 1] or tstart[c] == tstart[c + 1]:
            continue
        for q in range(pstart[c], pstart[c + 1]):
            i = pidx[q]
            x0, x1, x2 = x[0, i], x[1, i], x[2, i]
            best = r2
            found = False
            side = 0.0
            at_border = False
            for s in range(tstart[c], tstart[c + 1]):
                t = tidx[s]
                if (x0 < tlo[t, 0] - reach or x0 > thi[t, 0] + reach
                        or x1 < tlo[t, 1] - reach or x1 > thi[t, 1] + reach
                        or x2 < tlo[t, 2] - reach or x2 > thi[t, 2] + reach):
                    continue
                a, b, e = tri[t, 0], tri[t, 1], tri[t, 2]
                hp = ((x0 - p[a, 0]) * fn[t, 0] + (x1 - p[a, 1]) * fn[t, 1]
                      + (x2 - p[a, 2]) * fn[t, 2])
                if hp * hp > best:  # the plane is already farther than the best
                    continue
                cx, cy, cz, f = _closest_on_triangle(
                    x0, x1, x2, p[a, 0], p[a, 1], p[a, 2], p[b, 0], p[b, 1], p[b, 2],
                    p[e, 0], p[e, 1], p[e, 2])
                dx, dy, dz = x0 - cx, x1 - cy, x2 - cz
                d2 = dx * dx + dy * dy + dz * dz
                if f == _FACE:
                    on_border = False
                elif f >= _EDGE0:
                    on_border = eb[t, f - _EDGE0]
                else:
                    on_border = vb[tri[t, f]]
                if d2 < best or (d2 <= best and (not found or (at_border and not on_border))):
                    best = d2
                    found = True
                    at_border = on_border
                    if f == _FACE:
                        side = dx * fn[t, 0] + dy * fn[t, 1] + dz * fn[t, 2]
                    elif f >= _EDGE0:
                        k = f - _EDGE0
                        side = dx * en[t, k, 0] + dy * en[t, k, 1] + dz * en[t, k, 2]
                    else:
                        v = tri[t, f]
                        side = dx * vn[v, 0] + dy * vn[v, 1] + dz * vn[v, 2]
            if found:
                d[i] = math.sqrt(best) if side >= 0.0 else -math.sqrt(best)
                border[i] = at_border
    return d, border


def _surface_features(p: np.ndarray, tri: np.ndarray):
    """Per triangle: the unit normal fn (T, 3) (zero for a degenerate one, left out: `use`),
    the pseudo-normal of each of its edges en (T, 3, 3) (the sum of the normals of the
    triangles sharing it) and whether it is a border edge eb (T, 3); per vertex: the angle
    weighted pseudo-normal vn (P, 3) and whether it lies on a border edge vb (P,).
    Raises ValueError for non-manifold edges or inconsistent orientation."""
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    cross = np.cross(b - a, c - a)
    twice_area = np.linalg.norm(cross, axis=1)
    longest = np.max([np.einsum("ij,ij->i", u, u) for u in (b - a, c - b, a - c)], axis=0)
    # height over the longest edge (about): below 1e-12 a sliver, left out of the search
    use = twice_area > 1e-12 * longest
    fn = np.zeros_like(cross)
    fn[use] = cross[use] / twice_area[use, None]
    directed = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1)  # (T,3,2)
    flat = directed.reshape(-1, 2)
    edges, inverse, counts = np.unique(np.sort(flat, axis=1), axis=0, return_inverse=True,
                                       return_counts=True)
    inverse = inverse.reshape(-1)
    if np.any(counts > 2):
        raise ValueError(f"surface: {int(np.sum(counts > 2))} edges shared by more than "
                         f"two triangles (not a manifold surface)")
    _, dcounts = np.unique(flat, axis=0, return_counts=True)
    if np.any(dcounts > 1):
        raise ValueError(f"surface: its triangles are not oriented consistently "
                         f"({int(np.sum(dcounts > 1))} edges run the same way in both "
                         f"triangles sharing them)")
    esum = np.zeros((edges.shape[0], 3))
    np.add.at(esum, inverse, np.repeat(fn, 3, axis=0))
    en = np.ascontiguousarray(esum[inverse].reshape(-1, 3, 3))
    eb = np.ascontiguousarray((counts[inverse] == 1).reshape(-1, 3))
    vn = np.zeros_like(p)
    for k, (u, w) in enumerate(((b - a, c - a), (c - b, a - b), (a - c, b - c))):
        angle = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.einsum("ij,ij->i", u, w))
        np.add.at(vn, tri[:, k], angle[:, None] * fn)
    vb = np.zeros(p.shape[0], dtype=bool)
    vb[edges[counts == 1].reshape(-1)] = True
    return use, fn, en, eb, vn, vb, int(np.sum(counts == 1))


@dataclass(frozen=True, eq=False)  # arrays: compared by identity
class PreparedSurface:
    """A triangle surface with the pseudo-normals of its features (prepare_surface), for
    repeated distance queries (distance) without recomputing them."""
    points: np.ndarray  # (P, 3)
    triangles: np.ndarray  # (T, 3), normal (p1 - p0) x (p2 - p0) to the front
    use: np.ndarray  # (T,) not degenerate (zero area: left out of the search)
    fn: np.ndarray  # (T, 3) unit normals
    en: np.ndarray  # (T, 3, 3) the pseudo-normal of each triangle's edge k (k to k + 1)
    eb: np.ndarray  # (T, 3) the edge is a border edge
    vn: np.ndarray  # (P, 3) the angle weighted vertex pseudo-normals
    vb: np.ndarray  # (P,) the vertex lies on a border edge
    tlo: np.ndarray  # (T, 3) triangle bounding boxes
    thi: np.ndarray
    border_edges: int  # edges used by one triangle (0: closed)

    def distance(self, x, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """(d, border) of the points x (3, n): as surface_distance."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] != 3:
            raise ValueError(f"surface_distance: points must be (3, n), got shape {x.shape}")
        reach = float(reach)
        if not (reach > 0.0 and math.isfinite(reach)):
            raise ValueError(f"surface_distance: reach must be finite and > 0, got {reach}")
        lo = self.tlo.min(axis=0) - reach
        h, nc = _grid(self.thi.max(axis=0) + reach - lo, reach,
                      min(_MAX_CELLS, max(_MIN_CELLS, 8 * (x.shape[1] + self.use.size))))
        pstart, pidx = _bin_points(x, lo, h, nc)
        tstart, tidx = _bin_triangles(self.tlo, self.thi, self.use, reach, lo, h, nc)
        return _surface_distance(x, self.points, self.triangles, self.tlo, self.thi, self.fn,
                                 self.en, self.eb, self.vn, self.vb, reach, pstart, pidx,
                                 tstart, tidx)


def _grid(ext: np.ndarray, reach: float, max_cells: int) -> tuple[float, np.ndarray]:
    """The cell side h (>= reach) and the cells per axis (floor(ext / h) + 1: the far face
    of the box inside the last cell) of a grid over a box of sides ext, at most max_cells
    cells (h grows beyond reach to keep to it)."""
    def cells(h):
        return np.floor(ext / h).astype(np.int64) + 1

    h = reach
    if np.prod(cells(h).astype(float)) > max_cells:
        h = max(reach, float(np.prod(ext) / max_cells) ** (1.0 / 3.0))
        while np.prod(cells(h).astype(float)) > max_cells:
            h *= 1.05
    return h, cells(h)


def prepare_surface(points, triangles) -> PreparedSurface:
    """The triangle surface points (P, 3), triangles (T, 3) (consistently oriented, open or
    closed, manifold) with its features' pseudo-normals and bounding boxes, for
    PreparedSurface.distance. Raises ValueError for bad shapes, indices out of range, edges
    shared by more than two triangles or inconsistent orientation."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    if p.ndim != 2 or p.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3 or \
            tri.shape[0] == 0:
        raise ValueError(f"surface: points must be (P, 3) and triangles (T, 3) with T >= 1, "
                         f"got shapes {p.shape} and {tri.shape}")
    if tri.min() < 0 or tri.max() >= p.shape[0]:
        raise ValueError(f"surface: triangle indices must lie in [0, {p.shape[0] - 1}], got "
                         f"[{tri.min()}, {tri.max()}]")
    if not np.all(np.isfinite(p)):
        raise ValueError("surface: points must be finite")
    use, fn, en, eb, vn, vb, border_edges = _surface_features(p, tri)
    tlo = np.ascontiguousarray(np.min(p[tri], axis=1))
    thi = np.ascontiguousarray(np.max(p[tri], axis=1))
    return PreparedSurface(p, tri, use, fn, en, eb, vn, vb, tlo, thi, border_edges)


def surface_distance(x, points, triangles, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of points x (3, n) to the triangle surface points (P, 3), triangles
    (T, 3) (consistently oriented, normal (p1 - p0) x (p2 - p0); open or closed, manifold).
    Returns (d, border): d (n,) positive on the front side (where the normals point; for a
    closed mesh oriented outwards: outside), the sign that of the pseudo-normal of the
    nearest feature (a triangle's normal, at an edge the sum of its two triangles' normals,
    at a vertex the angle weighted sum of its triangles' normals), exact for every point
    within `reach` of the surface, NaN farther; border (n,) True where the nearest point
    lies on a border edge (used by one triangle) or border vertex, i.e. the point is beyond
    the rim of an open surface (on a tie another feature wins). Points on the surface get
    d = 0. The points are binned into cells of side >= reach; each point is compared with
    the triangles whose bounding box padded by reach overlaps its cell (parallel over the
    cells). Zero-area triangles are left out of the search (their points lie on their
    neighbours' edges); near them the edge pseudo-normals and border flags follow the
    mesh's topology (edge use counts), which may misjudge the sign or the rim there.
    Raises ValueError for bad shapes, reach <= 0, indices out of range, edges
    shared by more than two triangles or inconsistent orientation. For repeated queries
    against one surface: prepare_surface(points, triangles).distance(x, reach)."""
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[0] != 3:  # before the surface's checks
        raise ValueError(f"surface_distance: points must be (3, n), got shape {x.shape}")
    return prepare_surface(points, triangles).distance(x, reach)
