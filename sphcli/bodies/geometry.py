"""Convex polytopes: planes (n, d) with inward normals (the inside is n . x >= d), from a
box, a 2D polygon's vertices, a 3D polyhedron's vertices (its convex hull) or the planes
themselves; and the shape's area or volume, centroid and inertia, for free bodies."""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np


class GeometryError(ValueError):
    """A shape that is not a proper convex polytope (message says why)."""


@dataclass(frozen=True)
class Polytope:
    planes: np.ndarray  # (P, dim + 1) rows (n_1 .. n_dim, d), |n| = 1, inside: n . x >= d
    vertices: np.ndarray  # (V, dim)
    faces: tuple[tuple[int, ...], ...]  # vertex loops: 2D one loop, 3D one per face
    measure: float  # area (2D) or volume (3D)
    centroid: np.ndarray  # (dim,)
    inertia: np.ndarray  # second moment about the centroid per unit density: (1, 1) in 2D
    #                      (polar, about z), (3, 3) tensor in 3D
    open: bool = False  # a wall's open outline (sphcli.bodies.walls): a polyline, a surface

    @property
    def dim(self) -> int:
        return self.vertices.shape[1]


def box(lower, upper) -> Polytope:
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if not np.all(hi > lo):
        raise GeometryError("upper must exceed lower in every component")
    corners = np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)
    if lo.size == 2:
        return polygon(corners[[0, 2, 3, 1]])
    return polyhedron(corners)


def is_convex(vertices) -> bool:
    """Whether a 2D polygon's vertices, in order (either sense), never turn against its
    orientation: a convex polygon (polygon() then builds it; it refuses other faults)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        return True  # polygon() says what is wrong
    x, y = v[:, 0], v[:, 1]
    if (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() < 0:
        v = v[::-1]
    scale = np.ptp(v, axis=0).max()
    e = np.roll(v, -1, axis=0) - v
    turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return not np.any(turn < -1e-12 * scale * scale)


def polygon(vertices) -> Polytope:
    """A convex polygon from its vertices in order (either sense)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise GeometryError("a polygon needs at least 3 vertices of 2 components")
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area2 = cross.sum()
    if area2 < 0:  # make the loop counter-clockwise
        v = v[::-1].copy()
        return polygon(v)
    scale = np.ptp(v, axis=0).max()
    if not area2 > 1e-12 * scale * scale:
        raise GeometryError("the vertices enclose no area")
    e = np.roll(v, -1, axis=0) - v
    turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if np.any(turn < -1e-12 * scale * scale):
        raise GeometryError("the polygon is not convex (or its vertices are out of order)")
    length = np.linalg.norm(e, axis=1)
    if np.any(length < 1e-12 * scale):
        raise GeometryError("two consecutive vertices coincide")
    # Counter-clockwise loop: the inward normal of edge e is (-e_y, e_x) / |e|.
    n = np.stack([-e[:, 1], e[:, 0]], axis=1) / length[:, None]
    planes = np.concatenate([n, (n * v).sum(axis=1, keepdims=True)], axis=1)
    area, centroid, inertia = polygon_moments(v)
    return Polytope(np.ascontiguousarray(planes), v, (tuple(range(len(v))),), area,
                    centroid, inertia)


def polygon_moments(v: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Area, centroid and polar second moment about the centroid (unit density, (1, 1)) of
    a simple polygon, counter-clockwise: the shoelace sums, which hold for non-convex
    polygons too (the walls of sphcli.bodies.walls)."""
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    cx = ((x + xn) * cross).sum() / (6 * area)
    cy = ((y + yn) * cross).sum() / (6 * area)
    # Polar second moment about the origin, then shifted to the centroid.
    jo = ((x * x + x * xn + xn * xn + y * y + y * yn + yn * yn) * cross).sum() / 12.0
    return float(area), np.array([cx, cy]), np.array([[jo - area * (cx * cx + cy * cy)]])


def polyhedron(vertices) -> Polytope:
    """The convex hull of the given points (all of them must be hull vertices)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise GeometryError("a polyhedron needs at least 4 vertices of 3 components")
    scale = np.ptp(v, axis=0).max()
    tol = 1e-9 * scale
    planes: list[np.ndarray] = []
    faces: list[tuple[int, ...]] = []
    inner = v.mean(axis=0)
    # Brute force over vertex triples (bodies have few vertices): a triple spans a face
    # plane when every vertex lies on one side of it.
    for a, b, c in itertools.combinations(range(len(v)), 3):
        n = np.cross(v[b] - v[a], v[c] - v[a])
        norm = np.linalg.norm(n)
        if norm < 1e-12 * scale * scale:
            continue
        n /= norm
        if np.dot(n, inner - v[a]) < 0:
            n = -n
        s = (v - v[a]) @ n
        if s.min() < -tol:
            continue
        d = float(n @ v[a])
        if any(np.allclose(n, p[:3], atol=1e-9) and abs(d - p[3]) < tol for p in planes):
            continue
        on = np.nonzero(np.abs(s) <= tol)[0]
        planes.append(np.append(n, d))
        # Order the face's vertices around its centre (counter-clockwise seen from outside).
        c0 = v[on].mean(axis=0)
        u = v[on[0]] - c0
        u /= np.linalg.norm(u)
        w = np.cross(-n, u)
        ang = np.arctan2((v[on] - c0) @ w, (v[on] - c0) @ u)
        faces.append(tuple(int(k) for k in on[np.argsort(ang)]))
    if len(planes) < 4:
        raise GeometryError("the vertices span no volume")
    used = sorted({k for f in faces for k in f})
    if len(used) != len(v):
        raise GeometryError("some vertices lie inside the hull: give only its corners")
    P = np.ascontiguousarray(np.array(planes))
    vol, cen, inertia = _solid_moments(v, faces)
    return Polytope(P, v, tuple(faces), vol, cen, inertia)


def _solid_moments(v, faces):
    """Volume, centroid and inertia tensor (unit density, about the centroid) of a convex
    polyhedron, summed over tetrahedra (interior point, fan triangle of a face)."""
    o = v.mean(axis=0)
    vol = 0.0
    first = np.zeros(3)
    second = np.zeros((3, 3))  # integral of x x^T
    canon = (np.ones((4, 4)) + np.eye(4)) / 20.0  # int over unit-volume tetra of l_i l_j
    for f in faces:
        for k in range(1, len(f) - 1):
            p = np.array([o, v[f[0]], v[f[k]], v[f[k + 1]]])
            dv = abs(np.linalg.det(p[1:] - p[0])) / 6.0
            vol += dv
            first += dv * p.mean(axis=0)
            second += dv * p.T @ canon @ p
    cen = first / vol
    cov = second - vol * np.outer(cen, cen)
    inertia = np.trace(cov) * np.eye(3) - cov
    return vol, cen, inertia


def from_planes(rows, dim: int) -> Polytope:
    """A polytope from its planes [n_1 .. n_dim, d] (inside: n . x >= d, n normalised
    here); its vertices are the feasible intersections of dim planes."""
    P = np.asarray(rows, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != dim + 1 or P.shape[0] < dim + 1:
        raise GeometryError(f"need at least {dim + 1} planes of {dim + 1} numbers "
                            f"(n_1 .. n_{dim}, d)")
    norm = np.linalg.norm(P[:, :dim], axis=1)
    if np.any(norm == 0):
        raise GeometryError("a plane has a zero normal")
    P = P / norm[:, None]
    pts = []
    for idx in itertools.combinations(range(len(P)), dim):
        A = P[list(idx), :dim]
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        x = np.linalg.solve(A, P[list(idx), dim])
        if np.all(P[:, :dim] @ x - P[:, dim] >= -1e-9 * (1 + np.abs(x).max())):
            if not any(np.allclose(x, q, atol=1e-9) for q in pts):
                pts.append(x)
    if len(pts) < dim + 1:
        raise GeometryError("the planes enclose no bounded region")
    pts = np.array(pts)
    if dim == 2:
        c = pts.mean(axis=0)
        order = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))
        return polygon(pts[order])
    return polyhedron(pts)


def rotation_matrix(dim: int, angle: float, axis=None) -> np.ndarray:
    """Rotation by angle (rad) about z (2D) or about the unit axis (3D, Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    if dim == 2:
        return np.array([[c, -s], [s, c]])
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K
