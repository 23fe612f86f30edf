"""Walls of any shape, made of boundary particles only: bodies whose shape is not a convex
polytope (a circle, sphere or cylinder, a non-convex polygon, a closed mesh) or not closed
at all (an open polyline in 2D, an open triangle surface in 3D).

A convex body keeps its collision planes (sphcli.bodies.collide); a wall has none and holds
the fluid back through its layers of boundary particles alone, which take part in the
density, pressure and viscous sums like any body's. Its particles are the lattice sites on
its solid side within `boundary_layers * dx` of its surface (the signed distance, from
sphcli.geometry.distance for polygons, polylines and meshes, analytic for the rest); they
move with the body's motion like a convex body's.

Which side is solid: for a closed shape its role (an obstacle's inside, a container's
outside); for an open one the key `side` (a polyline: "left" or "right" of its direction
of travel, vertex 0 to the last; a surface: "front", where its triangles' normals
(p1 - p0) x (p2 - p0) point, or "back"). An open wall's solid is the band behind it
`boundary_layers` spacings thick: fluid may fill the space beyond the band, and beyond its
rim (its end points, its border edges) there is no wall.

A fluid particle is counted as a penetration where it lies deeper than dx/2 into a wall's
solid (past the centres of its outer layer of particles); an open wall's solid being its
band, only within the band.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphcli.bodies.geometry import Polytope, polygon_moments

# Shapes of walls: the region shapes of sphcli.geometry that are not convex polytopes, and
# the open ones.
CLOSED = ("circle", "sphere", "cylinder", "polygon", "mesh")
OPEN = ("polyline", "surface")
SIDES = {"polyline": ("left", "right"), "surface": ("front", "back")}


class WallError(ValueError):
    """A wall's key that is wrong: `key` names it, the message says why."""

    def __init__(self, key: str, message: str, allowed: str | None = None):
        super().__init__(message)
        self.key = key
        self.allowed = allowed


@dataclass(frozen=True)
class Wall:
    """The solid side of a wall, in the body's frame at t = 0.

    region_distance(x, reach) is the signed distance to the surface, positive inside the
    region (closed), on the left (polyline) or in front (surface); NaN where unknown (a
    mesh's points farther than reach, an open wall's points beyond its rim)."""
    shape: str
    closed: bool
    solid_positive: bool  # the solid is where region_distance > 0
    region_distance: Callable[[np.ndarray, float], np.ndarray]
    inside: Callable[[np.ndarray], np.ndarray] | None  # closed: the region's inside test
    layers: int
    lower: np.ndarray  # the surface's exact bounding box (a circle's, not its outline's)
    upper: np.ndarray

    def depth(self, x: np.ndarray, reach: float) -> np.ndarray:
        """Depth of points (dim, n) into the solid (> 0: solid), exact within reach of
        the surface; a closed wall's farther points +-inf, an open wall's beyond the rim
        NaN."""
        d = np.asarray(self.region_distance(np.ascontiguousarray(x), reach), dtype=np.float64)
        if self.closed:
            far = np.isnan(d)
            if far.any():
                d = d.copy()
                d[far] = np.where(self.inside(np.ascontiguousarray(x[:, far])), np.inf, -np.inf)
        return d if self.solid_positive else -d

    def layer_sites(self, pts: np.ndarray, dx: float) -> np.ndarray:
        """Which of the lattice sites pts are the wall's boundary particles."""
        d = self.depth(pts, (self.layers + 1) * dx)
        return (d > 0.0) & (d < self.layers * dx)

    def removes(self, pts: np.ndarray, dx: float) -> np.ndarray:
        """Which fluid sites the wall takes at t = 0: those in its solid or closer than
        dx/2 to it (a convex body's rule); an open wall's solid is its band."""
        d = self.depth(pts, (self.layers + 1) * dx)
        keep_out = d > -0.499 * dx
        if not self.closed:
            keep_out &= d < (self.layers + 0.499) * dx
        return keep_out

    def penetrated(self, pts: np.ndarray, dx: float) -> np.ndarray:
        """Which points (fluid particles, in the body's frame at t = 0) lie deeper than
        dx/2 into the solid."""
        d = self.depth(pts, (self.layers + 1) * dx)
        hit = d > 0.5 * dx
        if not self.closed:
            hit &= d < self.layers * dx
        return hit

    def normals(self, pts: np.ndarray, dx: float) -> np.ndarray:
        """Unit normals (dim, n) into the fluid at points of the solid (its boundary
        particles): minus the depth's gradient by central differences (a point as far from
        two faces, on a corner's diagonal, gets their bisector)."""
        dim, n = pts.shape
        h = 1e-3 * dx
        g = np.zeros((dim, n))
        reach = (self.layers + 2) * dx
        for k in range(dim):
            e = np.zeros((dim, 1))
            e[k] = h
            dp = self.depth(pts + e, reach)
            dm = self.depth(pts - e, reach)
            g[k] = np.where(np.isfinite(dp) & np.isfinite(dm), (dp - dm) / (2 * h), 0.0)
        size = np.linalg.norm(g, axis=0)
        return np.where(size > 1e-6, -g / np.maximum(size, 1e-300), 0.0)


# ---- the shapes -------------------------------------------------------------------------
def _ball_distance(c: np.ndarray, r: float):
    def f(x, reach):
        return r - np.sqrt(np.sum((x - c[:, None]) ** 2, axis=0))
    return f


def _cylinder_distance(start: np.ndarray, end: np.ndarray, r: float):
    e = end - start
    length = float(np.linalg.norm(e))
    e = e / length

    def f(x, reach):
        rel = x - start[:, None]
        t = e @ rel
        rho = np.sqrt(np.maximum(np.sum(rel * rel, axis=0) - t * t, 0.0))
        qr, qt = rho - r, np.abs(t - 0.5 * length) - 0.5 * length
        out = np.sqrt(np.maximum(qr, 0.0) ** 2 + np.maximum(qt, 0.0) ** 2)
        return -(out + np.minimum(np.maximum(qr, qt), 0.0))
    return f


def _polyline_distance(vertices: np.ndarray, closed: bool):
    from sphcli.geometry.distance import polyline_distance

    v = np.ascontiguousarray(vertices, dtype=np.float64)

    def f(x, reach):
        d, end = polyline_distance(np.ascontiguousarray(x, dtype=np.float64), v, closed)
        return np.where(end, np.nan, d)
    return f


def _surface_distance(points: np.ndarray, triangles: np.ndarray, sign: float):
    from sphcli.geometry.distance import prepare_surface

    # pseudo-normals once, not at every frame's penetration count
    surface = prepare_surface(np.ascontiguousarray(points, dtype=np.float64),
                              np.ascontiguousarray(triangles, dtype=np.int64))

    def f(x, reach):
        d, border = surface.distance(np.ascontiguousarray(x, dtype=np.float64), float(reach))
        return np.where(border, np.nan, sign * d)
    return f


def _ccw(v: np.ndarray) -> np.ndarray:
    from sphcli.geometry.polygon import signed_area

    return v if signed_area(v) > 0 else v[::-1].copy()


def _mesh_moments(p: np.ndarray, tri: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid and inertia tensor about it (unit density) of a closed mesh
    oriented outwards: signed tetrahedra from the origin (any closed shape, convex or
    not)."""
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    dv = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    vol = float(dv.sum())
    cen = (dv[:, None] * (a + b + c) / 4.0).sum(axis=0) / vol
    # int over a tetrahedron (0, a, b, c) of x x^T = dv / 20 (sum of the vertices' outer
    # products + the outer product of their sum)
    s = a + b + c
    second = (dv[:, None, None] / 20.0 * (np.einsum("ij,ik->ijk", a, a)
                                          + np.einsum("ij,ik->ijk", b, b)
                                          + np.einsum("ij,ik->ijk", c, c)
                                          + np.einsum("ij,ik->ijk", s, s))).sum(axis=0)
    cov = second - vol * np.outer(cen, cen)
    return vol, cen, np.trace(cov) * np.eye(3) - cov


def _outline(vertices, faces, measure, centroid, inertia, dim, open_=False) -> Polytope:
    return Polytope(np.zeros((0, dim + 1)), np.ascontiguousarray(vertices, dtype=np.float64),
                    tuple(tuple(int(i) for i in f) for f in faces), float(measure),
                    np.asarray(centroid, dtype=np.float64), np.asarray(inertia, dtype=float),
                    open=open_)


def _region_of(b, shape: str):
    from sphcli.case.schema import Region
    from sphcli.geometry.shapes import SHAPE_KEYS

    return Region(shape=shape, **{k: getattr(b, k) for k in SHAPE_KEYS if hasattr(b, k)})


def build_wall(b, dim: int) -> tuple[Wall, Polytope]:
    """The wall of a [[bodies]] table whose shape is in CLOSED or OPEN, and its outline (a
    Polytope without planes: the vertices and faces the output draws, the measure, centroid
    and inertia a free body needs). Raises WallError (or sphcli.geometry.RegionError)
    naming the key at fault."""
    from sphcli.geometry.shapes import _sphere_mesh, build_solid

    layers = int(b.boundary_layers)
    if b.shape in OPEN:
        return _build_open(b, dim, layers)
    if b.side is not None:
        raise WallError("side", f"not used by shape {b.shape!r}: a closed shape's solid side "
                        "is set by role (an obstacle's inside, a container's outside)")
    solid = build_solid(_region_of(b, b.shape), dim)
    obstacle = b.role == "obstacle"
    if b.shape in ("circle", "sphere"):
        c, r = solid.centre, solid.radius
        if dim == 2:
            n = 128
            t = 2.0 * math.pi * np.arange(n) / n
            outline = _outline(c + r * np.stack([np.cos(t), np.sin(t)], axis=1),
                               [range(n)], math.pi * r * r, c, [[0.5 * math.pi * r ** 4]], 2)
        else:
            pts, tri = _sphere_mesh(c, r)
            vol = 4.0 / 3.0 * math.pi * r ** 3
            outline = _outline(pts, tri, vol, c, 0.4 * vol * r * r * np.eye(3), 3)
        dist = _ball_distance(c, r)
    elif b.shape == "cylinder":
        e, length = solid._axis
        vol = math.pi * solid.radius ** 2 * length
        # about the centroid: axial M r^2 / 2, transverse M (3 r^2 + L^2) / 12
        ia = 0.5 * vol * solid.radius ** 2
        it = vol * (3 * solid.radius ** 2 + length ** 2) / 12.0
        inertia = it * np.eye(3) + (ia - it) * np.outer(e, e)
        pts, conn, offs, _ = solid.surface()
        tri = conn.reshape(-1, 3)
        outline = _outline(pts, tri, vol, 0.5 * (solid.start + solid.end), inertia, 3)
        dist = _cylinder_distance(solid.start, solid.end, solid.radius)
    elif b.shape == "polygon":
        v = _ccw(solid.vertices)
        area, cen, inertia = polygon_moments(v)
        outline = _outline(v, [range(v.shape[0])], area, cen, inertia, 2)
        dist = _polyline_distance(v, True)
    else:  # mesh, oriented outwards: its surface distance is positive outside
        m = solid.mesh
        vol, cen, inertia = _mesh_moments(m.points, m.triangles)
        outline = _outline(m.points, m.triangles, vol, cen, inertia, 3)
        dist = _surface_distance(m.points, m.triangles, -1.0)
    return Wall(b.shape, True, obstacle, dist, solid.inside, layers,
                np.asarray(solid.lower, dtype=np.float64),
                np.asarray(solid.upper, dtype=np.float64)), outline


def _build_open(b, dim: int, layers: int) -> tuple[Wall, Polytope]:
    want = 2 if b.shape == "polyline" else 3
    if dim != want:
        other = "polygon, circle or polyline" if dim == 2 else "mesh, sphere, cylinder or surface"
        raise WallError("shape", f"{b.shape!r} is a {want}D shape and the domain is {dim}D",
                        other)
    sides = SIDES[b.shape]
    if b.side is None:
        raise WallError("side", f"missing: an open {b.shape}'s solid side, "
                        f"{' or '.join(repr(s) for s in sides)}"
                        + (" of its direction of travel (vertex 0 to the last)"
                           if b.shape == "polyline" else
                           " of its triangles (front: where their normals point)"),
                        ", ".join(sides))
    if b.side not in sides:
        raise WallError("side", f"{b.side!r} is not a side of a {b.shape}", ", ".join(sides))
    positive = b.side == sides[0]
    if b.shape == "polyline":
        if b.vertices is None:
            raise WallError("vertices", "missing: a polyline needs vertices [[x, y], ...]")
        v = np.asarray(b.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
            raise WallError("vertices", "a polyline needs at least 2 vertices [x, y]",
                            ">= 2 vertices")
        seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
        if not np.all(seg > 0.0):
            k = int(np.argmin(seg))
            raise WallError("vertices", f"vertices {k} and {k + 1} coincide")
        outline = _outline(v, [range(v.shape[0])], 0.0, v.mean(axis=0), [[0.0]], 2, True)
        return Wall("polyline", False, positive, _polyline_distance(v, False), None,
                    layers, v.min(axis=0), v.max(axis=0)), outline
    if b.file is None:
        raise WallError("file", "missing: a surface needs file (STL, OBJ, PLY)")
    from sphcli.geometry.mesh import MeshError, load_surface

    try:
        s = load_surface(b.file, 1.0 if b.scale is None else b.scale,
                         b.translate or (0.0, 0.0, 0.0), b.rotate or (0.0, 0.0, 0.0))
    except MeshError as e:
        raise WallError("file", str(e)) from None
    pts, tri = s.points, s.triangles
    a = 0.5 * np.linalg.norm(np.cross(pts[tri[:, 1]] - pts[tri[:, 0]],
                                      pts[tri[:, 2]] - pts[tri[:, 0]]), axis=1)
    cen = (a[:, None] * pts[tri].mean(axis=1)).sum(axis=0) / a.sum()
    outline = _outline(pts, tri, 0.0, cen, np.zeros((3, 3)), 3, True)
    return Wall("surface", False, positive, _surface_distance(pts, tri, 1.0), None,
                layers, pts.min(axis=0), pts.max(axis=0)), outline
