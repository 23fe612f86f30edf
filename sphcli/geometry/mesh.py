"""Closed triangle meshes (3D): reading (meshio: STL, OBJ, PLY and meshio's other formats),
placing (scale, rotate, translate), the closedness check, the enclosed volume and the inside
test by the generalized winding number (Jacobson et al. 2013), compiled with numba; and
open (or closed) oriented triangle surfaces, read as they are (load_surface)."""
from __future__ import annotations

import functools
import math
import os
import warnings
from dataclasses import dataclass

import numba
import numpy as np


class MeshError(ValueError):
    """A mesh file that cannot be used (the message says why)."""


@dataclass(frozen=True)
class TriangleMesh:
    points: np.ndarray  # (P, 3)
    triangles: np.ndarray  # (T, 3) indices into points, oriented outwards
    volume: float  # enclosed volume (> 0)


@dataclass(frozen=True, eq=False)  # arrays: compared by identity
class TriangleSurface:
    points: np.ndarray  # (P, 3)
    triangles: np.ndarray  # (T, 3) indices into points, as oriented in the file: the normals
    # (p1 - p0) x (p2 - p0) point to the front side
    border_edges: int  # edges used by one triangle (0: a closed surface)


def rotation_xyz(degrees) -> np.ndarray:
    """R = Rz Ry Rx: a rotation by degrees[0] about x, then degrees[1] about y, then
    degrees[2] about z (fixed axes, right-handed)."""
    ax, ay, az = (math.radians(float(a)) for a in degrees)
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _read_triangles(path: str) -> tuple[np.ndarray, np.ndarray]:
    import meshio  # 0.1-0.4 s to import: only when a mesh is used

    if not os.path.isfile(path):
        raise MeshError(f"cannot read mesh file {path}: no such file")
    try:
        with warnings.catch_warnings():  # meshio's STL size test overflows on ASCII files
            warnings.simplefilter("ignore", RuntimeWarning)
            m = meshio.read(path)
    except Exception as e:  # meshio raises ReadError, ValueError, KeyError... by format
        raise MeshError(f"cannot read mesh file {path}: {type(e).__name__}: {e}") from None
    tris = []
    for block in m.cells:
        if block.type == "triangle":
            tris.append(np.asarray(block.data, dtype=np.int64))
        elif block.type == "quad":
            q = np.asarray(block.data, dtype=np.int64)
            tris += [q[:, [0, 1, 2]], q[:, [0, 2, 3]]]
    if not tris:
        kinds = ", ".join(sorted({b.type for b in m.cells})) or "none"
        raise MeshError(f"mesh file {path} holds no triangles (cells: {kinds})")
    pts = np.asarray(m.points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MeshError(f"mesh file {path}: expected 3D points, got shape {pts.shape}")
    return pts, np.concatenate(tris)


def _edge_counts(tri: np.ndarray) -> tuple[int, int, int]:
    """(open edges: used by one triangle, non-manifold edges: by more than two, directed
    edges used twice: neighbours oriented against each other)."""
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    undirected = np.sort(directed, axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    _, dcounts = np.unique(directed, axis=0, return_counts=True)
    return int(np.sum(counts == 1)), int(np.sum(counts > 2)), int(np.sum(dcounts > 1))


def _merge_points(pts: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One point per position (STL repeats them per facet), degenerate triangles dropped."""
    pts, inverse = np.unique(pts, axis=0, return_inverse=True)
    tri = inverse.reshape(-1)[tri]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0])]
    return pts, tri


def signed_volume(points: np.ndarray, tri: np.ndarray) -> float:
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime: float, scale: float, translate: tuple, rotate: tuple
          ) -> TriangleMesh:
    pts, tri = _merge_points(*_read_triangles(path))
    if tri.shape[0] < 4:
        raise MeshError(f"mesh file {path}: {tri.shape[0]} triangles, a closed surface "
                        f"needs at least 4")
    open_edges, nonmanifold, flipped = _edge_counts(tri)
    if open_edges or nonmanifold:
        what = "; ".join(t for t in (f"{open_edges} open edges (used by one triangle)"
                                     if open_edges else "",
                                     f"{nonmanifold} edges shared by more than two triangles"
                                     if nonmanifold else "") if t)
        raise MeshError(f"mesh file {path} is not a closed surface: {what}; fill holes "
                        f"first (e.g. MeshLab, Blender's 3D print toolbox)")
    if flipped:
        raise MeshError(f"mesh file {path}: its triangles are not oriented consistently "
                        f"({flipped} edges run the same way in both triangles sharing them)")
    pts = pts * scale @ rotation_xyz(rotate).T + np.asarray(translate, dtype=np.float64)
    vol = signed_volume(pts, tri)
    if vol < 0.0:  # normals inwards: turn them out, the winding number is then +1 inside
        tri, vol = tri[:, [0, 2, 1]], -vol
    if not vol > 0.0:
        raise MeshError(f"mesh file {path} encloses no volume")
    return TriangleMesh(np.ascontiguousarray(pts), np.ascontiguousarray(tri), vol)


def load_mesh(path, scale: float = 1.0, translate=(0.0, 0.0, 0.0),
              rotate=(0.0, 0.0, 0.0)) -> TriangleMesh:
    """The closed triangle mesh in `path`, each point p placed at R (scale p) + translate,
    R = rotation_xyz(rotate). Raises MeshError for a missing or unreadable file, or a
    surface that is not closed and consistently oriented. Cached (path, mtime, placement)."""
    path = str(path)
    try:
        mtime = os.path.getmtime(path)
    except OSError:
        mtime = -1.0
    return _load(path, mtime, float(scale), tuple(map(float, translate)),
                 tuple(map(float, rotate)))


@functools.lru_cache(maxsize=8)
def _load_surface(path: str, mtime: float, scale: float, translate: tuple, rotate: tuple
                  ) -> TriangleSurface:
    pts, tri = _merge_points(*_read_triangles(path))
    if tri.shape[0] < 1:
        raise MeshError(f"mesh file {path}: no triangles with three distinct points")
    open_edges, nonmanifold, flipped = _edge_counts(tri)
    if nonmanifold:
        raise MeshError(f"mesh file {path} is not a manifold surface: {nonmanifold} edges "
                        f"shared by more than two triangles")
    if flipped:
        raise MeshError(f"mesh file {path}: its triangles are not oriented consistently "
                        f"({flipped} edges run the same way in both triangles sharing them)")
    pts = pts * scale @ rotation_xyz(rotate).T + np.asarray(translate, dtype=np.float64)
    return TriangleSurface(np.ascontiguousarray(pts), np.ascontiguousarray(tri), open_edges)


def load_surface(path, scale: float = 1.0, translate=(0.0, 0.0, 0.0),
                 rotate=(0.0, 0.0, 0.0)) -> TriangleSurface:
    """The triangle surface in `path`, open or closed, placed as load_mesh places a mesh
    (R (scale p) + translate). Its triangles keep the file's orientation (never flipped:
    for an open surface the normals (p1 - p0) x (p2 - p0) choose the front side), which must
    be consistent; each edge may be used by one triangle (a border edge, counted in
    border_edges) or two. Raises MeshError for a missing or unreadable file, edges shared by
    more than two triangles or an inconsistent orientation, ValueError for scale <= 0 (a
    mirror would swap the sides). Cached (path, mtime, placement)."""
    path = str(path)
    if not float(scale) > 0.0:
        raise ValueError(f"load_surface: scale must be > 0 (a mirror would swap the "
                         f"surface's sides), got {scale}")
    try:
        mtime = os.path.getmtime(path)
    except OSError:
        mtime = -1.0
    return _load_surface(path, mtime, float(scale), tuple(map(float, translate)),
                         tuple(map(float, rotate)))


@numba.njit(cache=True)
def _winding_at(x0, x1, x2, p, tri):  # pragma: no cover - compiled
    """Generalized winding number of the point (x0, x1, x2): the sum over the triangles of
    their solid angle seen from it (Van Oosterom & Strackee 1983), over 4 pi."""
    total = 0.0
    for t in range(tri.shape[0]):
        ax = p[tri[t, 0], 0] - x0
        ay = p[tri[t, 0], 1] - x1
        az = p[tri[t, 0], 2] - x2
        bx = p[tri[t, 1], 0] - x0
        by = p[tri[t, 1], 1] - x1
        bz = p[tri[t, 1], 2] - x2
        cx = p[tri[t, 2], 0] - x0
        cy = p[tri[t, 2], 1] - x1
        cz = p[tri[t, 2], 2] - x2
        la = math.sqrt(ax * ax + ay * ay + az * az)
        lb = math.sqrt(bx * bx + by * by + bz * bz)
        lc = math.sqrt(cx * cx + cy * cy + cz * cz)
        det = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx)
               + az * (bx * cy - by * cx))
        den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
               + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
        total += 2.0 * math.atan2(det, den)
    return total / (4.0 * math.pi)


@numba.njit(cache=True, parallel=True)
def _winding(x, p, tri):  # pragma: no cover - compiled
    """The winding number of every point x (n, 3)."""
    n = x.shape[0]
    out = np.empty(n)
    for i in numba.prange(n):
        out[i] = _winding_at(x[i, 0], x[i, 1], x[i, 2], p, tri)
    return out


@numba.njit(cache=True)
def _column_bins(lo, counts, dx, p, tri):  # pragma: no cover - compiled
    """The triangles whose bounding box in (x, y) holds each lattice column (i, j), column
    i * counts[1] + j: CSR offsets (columns + 1) and triangle indices."""
    n0, n1 = counts[0], counts[1]
    start = np.zeros(n0 * n1 + 1, dtype=np.int64)
    for rep in range(2):
        if rep == 1:
            for c in range(n0 * n1):
                start[c + 1] += start[c]
            fill = start[:-1].copy()
            idx = np.empty(start[-1], dtype=np.int64)
        for t in range(tri.shape[0]):
            i0 = j0 = 0
            i1 = j1 = -1
            for a in range(2):
                mn = min(p[tri[t, 0], a], p[tri[t, 1], a], p[tri[t, 2], a])
                mx = max(p[tri[t, 0], a], p[tri[t, 1], a], p[tri[t, 2], a])
                k0 = max(int(math.ceil((mn - lo[a]) / dx - 0.5)) - 1, 0)
                k1 = min(int(math.floor((mx - lo[a]) / dx - 0.5)) + 1, counts[a] - 1)
                if a == 0:
                    i0, i1 = k0, k1
                else:
                    j0, j1 = k0, k1
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    c = i * n1 + j
                    if rep == 0:
                        start[c + 1] += 1
                    else:
                        idx[fill[c]] = t
                        fill[c] += 1
    return start, idx


@numba.njit(cache=True, parallel=True)
def _lattice_inside(lo, counts, dx, p, tri, start, idx, tol, tol_z):  # pragma: no cover
    """Which sites lo + (k + 1/2) dx (k < counts, C order) lie inside the closed, outward
    oriented mesh. Along each column (i, j) the vertical line crosses the triangles whose
    projection holds it; a site's winding number is the sum, over the crossings above it,
    of +1 for a triangle facing up and -1 for one facing down (for a closed mesh this is
    the generalized winding number). Where this is not clear cut (the line within tol of a
    projected edge or vertex, or a site within tol_z of a crossing) the winding number is
    summed over all triangles instead (_winding_at)."""
    n0, n1, n2 = counts[0], counts[1], counts[2]
    out = np.zeros((n0 * n1, n2), dtype=np.bool_)
    for c in numba.prange(n0 * n1):
        i, j = c // n1, c % n1
        x = lo[0] + (i + 0.5) * dx
        y = lo[1] + (j + 0.5) * dx
        m = start[c + 1] - start[c]
        zs = np.empty(m)
        sg = np.empty(m)
        nz = 0
        unclear = False
        for q in range(start[c], start[c + 1]):
            t = idx[q]
            a, b, d = tri[t, 0], tri[t, 1], tri[t, 2]
            ax, ay = p[a, 0] - x, p[a, 1] - y
            bx, by = p[b, 0] - x, p[b, 1] - y
            dx_, dy_ = p[d, 0] - x, p[d, 1] - y
            e0 = bx * dy_ - by * dx_  # weight of a (the edge opposite it)
            e1 = dx_ * ay - dy_ * ax  # of b
            e2 = ax * by - ay * bx  # of d
            area = e0 + e1 + e2  # twice the signed projected area: > 0 facing up
            if abs(area) <= tol:  # seen edge on: unclear if the line lies in its plane
                if abs(e0) <= tol and abs(e1) <= tol and abs(e2) <= tol:
                    unclear = True
                    break
                continue
            if area > 0.0:
                hit = e0 >= -tol and e1 >= -tol and e2 >= -tol
            else:
                hit = e0 <= tol and e1 <= tol and e2 <= tol
            if not hit:
                continue
            if abs(e0) <= tol or abs(e1) <= tol or abs(e2) <= tol:
                unclear = True  # through a projected edge or vertex
                break
            zs[nz] = (e0 * p[a, 2] + e1 * p[b, 2] + e2 * p[d, 2]) / area
            sg[nz] = 1.0 if area > 0.0 else -1.0
            nz += 1
        if unclear:
            for k in range(n2):
                out[c, k] = _winding_at(x, y, lo[2] + (k + 0.5) * dx, p, tri) > 0.5
            continue
        order = np.argsort(zs[:nz])
        zs_sorted = zs[:nz][order]
        sg_sorted = sg[:nz][order]
        # walk down from the top: the sum of the signs above the site
        q = nz - 1
        above = 0.0
        for k in range(n2 - 1, -1, -1):
            z = lo[2] + (k + 0.5) * dx
            while q >= 0 and zs_sorted[q] > z + tol_z:
                above += sg_sorted[q]
                q -= 1
            if q >= 0 and abs(zs_sorted[q] - z) <= tol_z:
                out[c, k] = _winding_at(x, y, z, p, tri) > 0.5
            else:
                out[c, k] = above > 0.5
    return out.reshape(n0 * n1 * n2)


def winding_number(mesh: TriangleMesh, x: np.ndarray) -> np.ndarray:
    """The winding number of points x (3, n): 1 inside a closed mesh, 0 outside."""
    pts = np.ascontiguousarray(np.asarray(x, dtype=np.float64).T)
    return _winding(pts, mesh.points, mesh.triangles)


def inside_mesh(mesh: TriangleMesh, x: np.ndarray) -> np.ndarray:
    """Which points x (3, n) lie inside the mesh (winding number > 1/2). Points outside its
    bounding box are not summed. O(points x triangles)."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    near = np.all((x >= lo[:, None]) & (x <= hi[:, None]), axis=0)
    out = np.zeros(x.shape[1], dtype=bool)
    if near.any():
        out[near] = winding_number(mesh, x[:, near]) > 0.5
    return out


def lattice_inside(mesh: TriangleMesh, lower, counts, dx: float) -> np.ndarray:
    """Which sites of the lattice lower + (k + 1/2) dx, k < counts (in meshgrid "ij"
    order, flattened) lie inside the mesh: the answers of inside_mesh, from the crossings
    of each lattice column with the triangles (the winding number summed in full only
    where a column grazes an edge or a site lies on the surface). O(triangles x the
    columns each covers + sites)."""
    lo = np.asarray(lower, dtype=np.float64)
    counts = np.asarray(counts, dtype=np.int64)
    start, idx = _column_bins(lo, counts, float(dx), mesh.points, mesh.triangles)
    size = float(np.ptp(mesh.points, axis=0).max())
    return _lattice_inside(lo, counts, float(dx), mesh.points, mesh.triangles, start, idx,
                           1e-10 * size * size, 1e-9 * size)
