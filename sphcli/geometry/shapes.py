"""The shapes of fluid regions (`[[blocks]] shape`, and the regions a block subtracts),
registered by name: each one's keys, dimensions, inside test, exact volume, bounding box
and surface (for ParaView).

A solid's `inside(x)` takes points (dim, n) and returns a boolean mask; `volume` is exact
(analytic, or the mesh's enclosed volume); `lower` / `upper` bound it; `surface()` gives
(points (m, 3), connectivity, offsets, VTK cell types) of its outline: line segments in 2D,
triangles in 3D.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import mesh as _mesh
from . import polygon as _polygon

VTK_LINE = 3
VTK_TRIANGLE = 5
_SEGMENTS = 128  # of a circle's outline (the output's only; the inside test is exact)

# Every shape key of a region (sphcli.case.schema.Region): a shape takes some of them, the
# others must be left out.
SHAPE_KEYS = ("lower", "upper", "centre", "radius", "axis", "vertices", "file", "scale",
              "translate", "rotate")


class RegionError(ValueError):
    """A region whose keys do not make a shape: `key` names the key at fault."""

    def __init__(self, key: str, message: str, allowed: str | None = None):
        self.key = key
        self.allowed = allowed
        super().__init__(message)


def _vec(region, key: str, dim: int) -> np.ndarray:
    v = np.asarray(getattr(region, key), dtype=np.float64)
    if v.shape != (dim,):
        raise RegionError(key, f"expected {dim} components, got {v.size}",
                          f"a {dim}-vector")
    return v


def _polyline(points2d: np.ndarray):
    """A closed outline as line segments (VTK_LINE: ParaView and meshio read them; meshio
    does not read VTK_POLY_LINE)."""
    m = points2d.shape[0]
    pts = np.zeros((m, 3), dtype="<f8")
    pts[:, :2] = points2d
    conn = np.stack([np.arange(m), (np.arange(m) + 1) % m], axis=1).reshape(-1).astype("<i8")
    return (pts, conn, (2 * np.arange(1, m + 1)).astype("<i8"),
            np.full(m, VTK_LINE, dtype=np.uint8))


def _triangles(points: np.ndarray, tri: np.ndarray):
    return (np.ascontiguousarray(points, dtype="<f8"), tri.reshape(-1).astype("<i8"),
            (3 * np.arange(1, tri.shape[0] + 1)).astype("<i8"),
            np.full(tri.shape[0], VTK_TRIANGLE, dtype=np.uint8))


@dataclass(frozen=True)
class Box:
    lower: np.ndarray
    upper: np.ndarray

    @property
    def volume(self) -> float:
        return float(np.prod(self.upper - self.lower))

    def inside(self, x):
        """The half-open box [lower, upper) (where an earlier box block's fluid is)."""
        return np.all((x >= self.lower[:, None]) & (x < self.upper[:, None]), axis=0)

    def surface(self):
        lo, hi = self.lower, self.upper
        if lo.size == 2:
            return _polyline(np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]],
                                       [lo[0], hi[1]]]))
        c = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)])
        quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2),
                 (1, 3, 7, 5)]
        tri = np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
        return _triangles(c, tri)


def _box(region, dim: int) -> Box:
    lo, hi = _vec(region, "lower", dim), _vec(region, "upper", dim)
    if not np.all(lo < hi):
        raise RegionError("upper", f"must exceed lower in every component (lower = "
                          f"{lo.tolist()}, upper = {hi.tolist()})")
    return Box(lo, hi)


@dataclass(frozen=True)
class Ball:
    """A disc (2D) or a ball (3D): |x - centre| < radius."""
    centre: np.ndarray
    radius: float

    @property
    def lower(self):
        return self.centre - self.radius

    @property
    def upper(self):
        return self.centre + self.radius

    @property
    def volume(self) -> float:
        r = self.radius
        return math.pi * r * r if self.centre.size == 2 else 4.0 / 3.0 * math.pi * r ** 3

    def inside(self, x):
        return np.sum((x - self.centre[:, None]) ** 2, axis=0) < self.radius ** 2

    def surface(self):
        c, r = self.centre, self.radius
        if c.size == 2:
            t = 2.0 * math.pi * np.arange(_SEGMENTS) / _SEGMENTS
            return _polyline(c + r * np.stack([np.cos(t), np.sin(t)], axis=1))
        return _triangles(*_sphere_mesh(c, r))


def _sphere_mesh(c, r, n_theta=24, n_phi=48):
    """A UV sphere: poles plus (n_theta - 1) rings of n_phi points."""
    th = math.pi * np.arange(1, n_theta) / n_theta
    ph = 2.0 * math.pi * np.arange(n_phi) / n_phi
    t, p = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    pts = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * r + c
    south = pts.shape[0] - 1
    tri = []
    for j in range(n_phi):
        k = (j + 1) % n_phi
        tri.append((0, 1 + j, 1 + k))
        last = 1 + (n_theta - 2) * n_phi
        tri.append((south, last + k, last + j))
        for i in range(n_theta - 2):
            a, b = 1 + i * n_phi + j, 1 + i * n_phi + k
            tri += [(a, a + n_phi, b + n_phi), (a, b + n_phi, b)]
    return pts, np.array(tri)


def _radius(region) -> float:
    return float(region.radius)  # > 0 by the schema


def _circle(region, dim: int) -> Ball:
    return Ball(_vec(region, "centre", dim), _radius(region))


@dataclass(frozen=True)
class Cylinder:
    """Points within radius of the segment start-end, between its end planes."""
    start: np.ndarray
    end: np.ndarray
    radius: float

    @property
    def _axis(self):
        d = self.end - self.start
        return d / np.linalg.norm(d), float(np.linalg.norm(d))

    @property
    def lower(self):
        e, _ = self._axis
        pad = self.radius * np.sqrt(np.clip(1.0 - e * e, 0.0, 1.0))
        return np.minimum(self.start, self.end) - pad

    @property
    def upper(self):
        e, _ = self._axis
        pad = self.radius * np.sqrt(np.clip(1.0 - e * e, 0.0, 1.0))
        return np.maximum(self.start, self.end) + pad

    @property
    def volume(self) -> float:
        return math.pi * self.radius ** 2 * self._axis[1]

    def inside(self, x):
        e, length = self._axis
        rel = x - self.start[:, None]
        t = e @ rel
        radial = np.sum(rel * rel, axis=0) - t * t
        return (t >= 0.0) & (t < length) & (radial < self.radius ** 2)

    def surface(self):
        e, _ = self._axis
        u = np.cross(e, [1.0, 0.0, 0.0] if abs(e[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(e, u)
        n = _SEGMENTS // 2
        t = 2.0 * math.pi * np.arange(n) / n
        ring = self.radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        pts = np.concatenate([self.start + ring, self.end + ring, [self.start, self.end]])
        c0, c1 = 2 * n, 2 * n + 1
        tri = []
        for j in range(n):
            k = (j + 1) % n
            tri += [(j, k, n + k), (j, n + k, n + j), (c0, k, j), (c1, n + j, n + k)]
        return _triangles(pts, np.array(tri))


def _cylinder(region, dim: int) -> Cylinder:
    ends = region.axis
    if len(ends) != 2:
        raise RegionError("axis", f"expected the axis's two end points [[x, y, z], [x, y, "
                          f"z]], got {len(ends)} points", "2 points")
    start, end = (np.asarray(p, dtype=np.float64) for p in ends)
    if not np.linalg.norm(end - start) > 0.0:
        raise RegionError("axis", "the two end points coincide: the cylinder has no length")
    return Cylinder(start, end, _radius(region))


@dataclass(frozen=True)
class Polygon:
    vertices: np.ndarray  # (m, 2)

    @property
    def lower(self):
        return self.vertices.min(axis=0)

    @property
    def upper(self):
        return self.vertices.max(axis=0)

    @property
    def volume(self) -> float:
        return abs(_polygon.signed_area(self.vertices))

    def inside(self, x):
        return _polygon.inside_polygon(self.vertices, x)

    def surface(self):
        return _polyline(self.vertices)


def _polygon_shape(region, dim: int) -> Polygon:
    v = np.asarray(region.vertices, dtype=np.float64)
    if v.shape[0] > 1 and np.array_equal(v[0], v[-1]):
        v = v[:-1]  # closed by repeating the first vertex: the same polygon
    if v.shape[0] < 3:
        raise RegionError("vertices", f"a polygon needs at least 3 vertices, got "
                          f"{v.shape[0]}", ">= 3 vertices")
    hit = _polygon.self_intersection(v)
    if hit is not None:
        i, j = hit
        m = v.shape[0]
        raise RegionError("vertices", f"the polygon intersects itself: edge {i} (vertices "
                          f"{i}-{(i + 1) % m}) meets edge {j} (vertices {j}-{(j + 1) % m})",
                          "a simple polygon, vertices in order around it")
    if not abs(_polygon.signed_area(v)) > 0.0:
        raise RegionError("vertices", "the polygon has no area")
    return Polygon(v)


@dataclass(frozen=True)
class Mesh:
    mesh: _mesh.TriangleMesh

    @property
    def lower(self):
        return self.mesh.points.min(axis=0)

    @property
    def upper(self):
        return self.mesh.points.max(axis=0)

    @property
    def volume(self) -> float:
        return self.mesh.volume

    def inside(self, x):
        return _mesh.inside_mesh(self.mesh, x)

    def lattice_inside(self, lower, counts, dx: float):
        """inside() of the sites lower + (k + 1/2) dx, k < counts, flattened in meshgrid
        "ij" order; summed only where the answer can change (sphcli.geometry.mesh)."""
        return _mesh.lattice_inside(self.mesh, lower, counts, dx)

    def surface(self):
        return _triangles(self.mesh.points, self.mesh.triangles)


def _mesh_shape(region, dim: int) -> Mesh:
    if not Path(region.file).is_absolute():
        raise RegionError("file", "the loader resolves the mesh file against the case "
                          "file's folder first")  # a bug if ever seen
    for key in ("translate", "rotate"):
        if getattr(region, key) is not None:
            _vec(region, key, 3)
    try:
        m = _mesh.load_mesh(region.file, 1.0 if region.scale is None else region.scale,
                            region.translate or (0.0, 0.0, 0.0),
                            region.rotate or (0.0, 0.0, 0.0))
    except _mesh.MeshError as e:
        raise RegionError("file", str(e)) from None
    return Mesh(m)


@dataclass(frozen=True)
class RegionShape:
    name: str
    dims: tuple[int, ...]
    keys: tuple[str, ...]  # required
    optional: tuple[str, ...]
    build: Callable  # (region, dim) -> solid; raises RegionError
    doc: str


REGION_SHAPES = {
    s.name: s
    for s in (
        RegionShape("box", (2, 3), ("lower", "upper"), (), _box,
                    "the box [lower, upper), filled as before shapes existed (its lattice "
                    "holds round(extent / dx) sites along each axis)"),
        RegionShape("circle", (2,), ("centre", "radius"), (), _circle,
                    "the disc |x - centre| < radius"),
        RegionShape("sphere", (3,), ("centre", "radius"), (), _circle,
                    "the ball |x - centre| < radius"),
        RegionShape("cylinder", (3,), ("axis", "radius"), (), _cylinder,
                    "points within radius of the segment axis = [start, end], between the "
                    "end caps"),
        RegionShape("polygon", (2,), ("vertices",), (), _polygon_shape,
                    "a simple polygon (vertices in order, either way round, non-convex "
                    "allowed)"),
        RegionShape("mesh", (3,), ("file",), ("scale", "translate", "rotate"), _mesh_shape,
                    "a closed triangle mesh (STL, OBJ, PLY), placed at R (scale p) + "
                    "translate"),
    )
}


def build_solid(region, dim: int):
    """The solid of a region (sphcli.case.schema.Region or Block), its keys checked against
    its shape's; RegionError names the key at fault."""
    spec = REGION_SHAPES[region.shape]
    if dim not in spec.dims:
        other = [n for n, s in REGION_SHAPES.items() if dim in s.dims]
        raise RegionError("shape", f"{region.shape!r} is a {spec.dims[0]}D shape and the "
                          f"domain is {dim}D", ", ".join(other))
    for k in spec.keys:
        if getattr(region, k) is None:
            raise RegionError(k, f"missing: shape {region.shape!r} needs "
                              f"{' and '.join(spec.keys)}")
    for k in SHAPE_KEYS:
        if k not in spec.keys + spec.optional and getattr(region, k) is not None:
            takes = " and ".join(spec.keys + spec.optional)
            raise RegionError(k, f"not used by shape {region.shape!r} (it takes {takes})")
    return spec.build(region, dim)
