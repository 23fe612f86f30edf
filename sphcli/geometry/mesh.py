"""Closed triangle meshes (3D): reading (meshio: STL, OBJ, PLY and meshio's other formats),
placing (scale, rotate, translate), the closedness check, the enclosed volume and the inside
test by the generalized winding number (Jacobson et al. 2013), compiled with numba."""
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


def signed_volume(points: np.ndarray, tri: np.ndarray) -> float:
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime: float, scale: float, translate: tuple, rotate: tuple
          ) -> TriangleMesh:
    pts, tri = _read_triangles(path)
    # one point per position (STL repeats them per facet), degenerate triangles dropped
    pts, inverse = np.unique(pts, axis=0, return_inverse=True)
    tri = inverse.reshape(-1)[tri]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0])]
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


@numba.njit(cache=True, parallel=True)
def _lattice_inside(lo, counts, dx, p, tri):  # pragma: no cover - compiled
    """Which sites lo + (k + 1/2) dx (k < counts, C order) lie inside the mesh, summing the
    winding number only where it can change: at the sites near a triangle (within dx/2 of
    its bounding box, in each axis) and at the first site of each run of other sites along
    the last axis; the rest of a run shares its first site's answer (no triangle crosses
    the segment between two neighbouring sites that are both away from every triangle)."""
    n0, n1, n2 = counts[0], counts[1], counts[2]
    near = np.zeros((n0, n1, n2), dtype=np.bool_)
    pad = 0.51 * dx
    for t in range(tri.shape[0]):
        k0 = np.empty(3, dtype=np.int64)
        k1 = np.empty(3, dtype=np.int64)
        for a in range(3):
            mn = min(p[tri[t, 0], a], p[tri[t, 1], a], p[tri[t, 2], a]) - pad
            mx = max(p[tri[t, 0], a], p[tri[t, 1], a], p[tri[t, 2], a]) + pad
            k0[a] = max(int(math.floor((mn - lo[a]) / dx - 0.5)), 0)
            k1[a] = min(int(math.ceil((mx - lo[a]) / dx - 0.5)), counts[a] - 1)
        for i in range(k0[0], k1[0] + 1):
            for j in range(k0[1], k1[1] + 1):
                for k in range(k0[2], k1[2] + 1):
                    near[i, j, k] = True
    out = np.zeros((n0, n1, n2), dtype=np.bool_)
    for c in numba.prange(n0 * n1):
        i, j = c // n1, c % n1
        x0 = lo[0] + (i + 0.5) * dx
        x1 = lo[1] + (j + 0.5) * dx
        state = False
        for k in range(n2):
            if near[i, j, k] or k == 0 or near[i, j, k - 1]:
                state = _winding_at(x0, x1, lo[2] + (k + 0.5) * dx, p, tri) > 0.5
            out[i, j, k] = state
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
    order, flattened) lie inside the mesh: the same answers as inside_mesh, with the
    winding number summed only near the surface and once per run of sites away from it."""
    return _lattice_inside(np.asarray(lower, dtype=np.float64),
                           np.asarray(counts, dtype=np.int64), float(dx), mesh.points,
                           mesh.triangles)
