"""Rigid bodies (spec section 7): containers and obstacles as convex polytopes, fixed, on a
prescribed motion or free, colliding with the fluid and, through layers of boundary
particles, taking part in its sums.

`resolve_bodies` turns the case's [container] and [[bodies]] into frozen BodySpecs;
`BodySet` is their state during a run."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphcli.bodies import geometry
from sphcli.bodies.collide import attached_loads, collide_body, depth_into_solid
from sphcli.bodies.collide import place_attached as place_attached  # re-exported for the solver
from sphcli.bodies.collide import place_normals as place_normals  # likewise
from sphcli.bodies.geometry import Polytope, rotation_matrix
from sphcli.bodies.motion import MOTIONS, MotionSpec, Pose, cross, moment
from sphcli.bodies.walls import Wall, build_wall
from sphcli.containers import box_planes, container_box


@dataclass(frozen=True)
class Shape:
    name: str
    keys: tuple[str, ...]  # the Body keys it is built from (required)
    build: Callable[..., tuple[Polytope, Wall | None]]  # (body, dim) -> (outline, wall)
    optional: tuple[str, ...] = ()  # Body keys it may take
    doc: str = ""


def _convex(build):
    return lambda b, dim: (build(b, dim), None)


def _dim_only(dim, b, build):
    if len(b.vertices[0]) != dim:
        raise geometry.GeometryError(f"shape {b.shape!r} is for {dim}D")
    return build(b.vertices)


def _polygon_body(b, dim):
    """A convex polygon keeps its collision planes; any other simple polygon is a wall of
    boundary particles."""
    _dim_only(2, b, lambda v: None)
    if geometry.is_convex(b.vertices):
        return geometry.polygon(b.vertices), None
    wall, outline = build_wall(b, dim)
    return outline, wall


def _wall(b, dim):
    wall, outline = build_wall(b, dim)
    return outline, wall


_PLACE = ("scale", "rotate", "translate")
SHAPES = {
    s.name: s
    for s in (
        Shape("box", ("lower", "upper"), _convex(lambda b, dim: geometry.box(b.lower, b.upper)),
              doc="box (lower, upper)"),
        Shape("polygon", ("vertices",), _polygon_body,
              doc="polygon (2D vertices in order; convex: collision planes, else a wall of "
              "boundary particles)"),
        Shape("polyhedron", ("vertices",),
              _convex(lambda b, dim: _dim_only(3, b, geometry.polyhedron)),
              doc="polyhedron (3D vertices, their convex hull)"),
        Shape("planes", ("planes",), _convex(lambda b, dim: geometry.from_planes(b.planes, dim)),
              doc="planes (rows n_1 .. n_d, d, inside n . x >= d)"),
        Shape("circle", ("centre", "radius"), _wall, doc="circle (2D: centre, radius)"),
        Shape("sphere", ("centre", "radius"), _wall, doc="sphere (3D: centre, radius)"),
        Shape("cylinder", ("axis", "radius"), _wall, doc="cylinder (3D: axis end points, "
              "radius)"),
        Shape("mesh", ("file",), _wall, _PLACE, doc="mesh (3D: a closed triangle mesh file)"),
        Shape("polyline", ("vertices", "side"), _wall,
              doc="polyline (2D: an open wall through vertices, side left or right)"),
        Shape("surface", ("file", "side"), _wall, _PLACE,
              doc="surface (3D: an open triangle surface file, side front or back)"),
    )
}
# Every Body key that some shape takes (a shape refuses the others).
SHAPE_KEYS = tuple(dict.fromkeys(k for s in SHAPES.values() for k in s.keys + s.optional))


def body_shape(b, dim: int) -> tuple[Polytope, Wall | None]:
    """The body's outline (a convex polytope with its planes, or a wall's outline without
    any) and its wall (None for a convex body)."""
    return SHAPES[b.shape].build(b, dim)


def body_polytope(b, dim: int) -> Polytope:
    return body_shape(b, dim)[0]


@dataclass(frozen=True)
class BodySpec:
    name: str
    container: bool  # True: fluid inside; False: obstacle
    planes: np.ndarray  # reference planes (inward normals), world frame at t = 0
    polytope: Polytope | None  # None for the [container] box with periodic axes dropped
    elasticity: float
    layers: int
    motion: MotionSpec
    slip: str = "no"  # the boundary layers' wall condition: "no" or "free"
    wall: Wall | None = None  # a wall of boundary particles only (no planes), else None

    @property
    def free(self) -> bool:
        return MOTIONS[self.motion.kind].pose is None  # integrated, not prescribed

    @property
    def moving(self) -> bool:
        return MOTIONS[self.motion.kind].moves


def _motion_spec(m, dim: int, poly: Polytope) -> MotionSpec:
    """The case's motion table as a MotionSpec: the fields every kind has, plus the kind's
    own (its registry entry's params)."""
    pivot = np.asarray(m.pivot if m.pivot is not None else poly.centroid, dtype=np.float64)
    axis = np.array([0.0, 0.0, 1.0]) if (dim == 2 or m.axis is None) else np.asarray(m.axis, float)
    axis = axis / np.linalg.norm(axis)
    return MotionSpec(
        kind=m.kind, dim=dim, pivot=pivot, axis=axis, omega=m.omega,
        angle_amplitude=m.angle_amplitude,
        translation_amplitude=(np.asarray(m.translation_amplitude, dtype=np.float64)
                               if m.translation_amplitude is not None else None),
        period=m.period, phase=m.phase, **MOTIONS[m.kind].params(m, dim, poly))


def resolve_bodies(case, periodic) -> tuple[BodySpec, ...]:
    """The [container] box (planes along periodic axes dropped) and the [[bodies]]."""
    dim = case.domain.dimension
    out = []
    c = case.container
    if c.enabled:
        lower, upper = container_box(case)
        poly = geometry.box(lower, upper)
        planes = box_planes(lower, upper)  # rows: lower x, upper x, lower y, ...
        keep = [i for i in range(planes.shape[0]) if not periodic[i // 2]]
        planes = np.ascontiguousarray(planes[keep]) if keep else np.zeros((0, dim + 1))
        fixed = MotionSpec("fixed", dim, poly.centroid, np.array([0.0, 0.0, 1.0]))
        out.append(BodySpec("container", True, planes, poly if len(keep) == 2 * dim
                            else None, c.elasticity, c.boundary_layers, fixed, c.slip))
    for b in case.bodies:
        poly, wall = body_shape(b, dim)
        out.append(BodySpec(b.name, b.role == "container", poly.planes, poly, b.elasticity,
                            b.boundary_layers, _motion_spec(b.motion, dim, poly), b.slip,
                            wall))
    return tuple(out)


# ---- particles that belong to bodies ----------------------------------------------------
def depth(spec: BodySpec, pts: np.ndarray) -> np.ndarray:
    """Depth of points (dim, n) into a convex body's solid side at t = 0 (> 0: solid)."""
    return depth_into_solid(np.ascontiguousarray(pts), spec.planes, spec.container)


def takes_fluid(spec: BodySpec, pts: np.ndarray, dx: float) -> np.ndarray:
    """Which fluid sites (dim, n) the body takes at t = 0: those in its solid or closer than
    dx/2 to it (a wall: sphcli.bodies.walls.Wall.removes)."""
    if spec.wall is not None:
        return spec.wall.removes(np.ascontiguousarray(pts), dx)
    if spec.planes.shape[0] == 0:
        return np.zeros(pts.shape[1], dtype=bool)
    return depth(spec, pts) > -0.499 * dx


def layer_box(spec: BodySpec, lower, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """The lattice index range k0..k1 (per axis, inclusive) of the box that
    boundary_layer_sites searches: the body's bounding box padded by layers + 1 dx."""
    pad = (spec.layers + 1) * dx
    if spec.wall is not None:  # the surface's exact box: a round outline is inscribed in it
        lo, hi = spec.wall.lower - pad, spec.wall.upper + pad
    else:
        lo = spec.polytope.vertices.min(axis=0) - pad
        hi = spec.polytope.vertices.max(axis=0) + pad
    lower = np.asarray(lower, dtype=np.float64)
    return np.floor((lo - lower) / dx - 0.5), np.ceil((hi - lower) / dx - 0.5)


def boundary_layer_sites(spec: BodySpec, lower, dx: float) -> np.ndarray:
    """Sites of the domain's particle lattice (lower + (k + 1/2) dx) on the body's solid
    side within layers * dx of its faces: the body's boundary particles."""
    dim = spec.polytope.dim
    lower = np.asarray(lower, dtype=np.float64)
    k0, k1 = layer_box(spec, lower, dx)
    axes = [lower[k] + (np.arange(k0[k], k1[k] + 1) + 0.5) * dx for k in range(dim)]
    pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    if spec.wall is not None:
        keep = spec.wall.layer_sites(pts, dx)
    else:
        d = depth(spec, pts)
        keep = (d > 0.0) & (d < spec.layers * dx)
    return np.ascontiguousarray(pts[:, keep])


def slip_normals(specs, pos: np.ndarray, body_of: np.ndarray, lower, upper,
                 periodic, dx: float) -> np.ndarray:
    """The wall normals (dim, n), in the bodies' reference frame (t = 0), of the boundary
    particles of free-slip bodies, pointing into the fluid; zero for every other particle.
    pos: the particles at t = 0, body_of: their body (or -1).

    A particle takes the normal of the face it belongs to: for a container (solid outside
    its faces) the face it lies farthest behind, for an obstacle (solid inside) the face it
    lies nearest to, inside. The particles of a corner (behind two faces) so take the face
    they lie deeper behind, the one whose wall they continue; those on the corner's diagonal
    (as deep behind both) the bisector of the two. A face on a periodic axis's
    seam (perpendicular to it, at the domain's bound) is no wall: the fluid flows through
    it into the periodic image, so it is never chosen. A wall's particle takes minus
    the gradient of its depth into the wall's solid."""
    dim = pos.shape[0]
    out = np.zeros_like(pos)
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    for b, spec in enumerate(specs):
        sel = np.nonzero(body_of == b)[0]
        if spec.slip != "free" or sel.size == 0:
            continue
        if spec.wall is not None:  # minus the gradient of the depth into its solid
            out[:, sel] = spec.wall.normals(np.ascontiguousarray(pos[:, sel]), dx)
            continue
        n, d = spec.planes[:, :dim], spec.planes[:, dim]
        seam = np.zeros(n.shape[0], dtype=bool)
        for k in range(dim):
            if not periodic[k]:
                continue
            along = np.abs(np.abs(n[:, k]) - 1.0) < 1e-9
            at = np.where(along, d / np.where(along, n[:, k], 1.0), np.nan)
            tol = 1e-9 * (upper[k] - lower[k])
            seam |= along & ((np.abs(at - lower[k]) < tol) | (np.abs(at - upper[k]) < tol))
        # signed distances (particles, faces), > 0 on a face's inner side: a container's
        # particle is farthest behind the face of least (most negative) distance, an
        # obstacle's (inside every face) nearest to the face of least distance; the fluid
        # is on the inner side of a container's faces, on the outer side of an obstacle's
        signed = np.where(seam, np.inf, pos[:, sel].T @ n.T - d)
        # A particle as deep behind two faces (a corner's diagonal) takes their bisector:
        # the corner's own normal, whatever order the faces are listed in.
        # (Opposite faces, as deep for the middle layer of a thin plate, cancel: there the
        # first face serves; the ghost velocity is even in n.)
        tie = signed <= signed.min(axis=1, keepdims=True) + 1e-9 * np.abs(d).max(initial=1.0)
        m = tie.astype(np.float64) @ n
        size = np.linalg.norm(m, axis=1, keepdims=True)
        m = np.where(size > 1e-6, m / np.maximum(size, 1e-300), n[np.argmin(signed, axis=1)])
        out[:, sel] = (m if spec.container else -m).T
    return np.ascontiguousarray(out)


# ---- the bodies during a run -------------------------------------------------------------
class BodySet:
    """Poses, velocities and the loads the fluid puts on each body. Free bodies integrate
    Newton-Euler: gravity, the forces on their boundary particles, and the opposite of
    every collision impulse (spec 7), so fluid + body momentum is exchanged exactly."""

    def __init__(self, specs: tuple[BodySpec, ...], dim: int, gravity: np.ndarray,
                 particle_mass: float):
        self.specs = specs
        self.dim = dim
        self.g = np.asarray(gravity, dtype=np.float64)
        self.m = particle_mass
        B = len(specs)
        self.poses = [self._prescribed(s, 0.0) if not s.free else self._initial_free(s)
                      for s in specs]
        self.L = [None] * B  # 3D free bodies: angular momentum
        for b, s in enumerate(specs):
            if s.free and dim == 3:
                self.L[b] = self._inertia_world(b) @ self.poses[b].omega
        self.Xs = np.zeros((B, dim))
        self.Rs = np.zeros((B, dim, dim))
        self.Vs = np.zeros((B, dim))
        self.Ws = np.zeros((B, 3))
        self._pack()
        # Loads since the last frame (impulses: N s; boundary-particle forces: N, summed
        # per step times dt), for the output's mean force and torque over the interval.
        self.impulse = np.zeros((B, dim))
        self.angular_impulse = np.zeros((B, 3))
        self.elapsed = 0.0
        self.last_force = np.zeros((B, dim))
        self.last_torque = np.zeros((B, 3))
        self.penetrations = 0

    # poses
    @staticmethod
    def _prescribed(spec: BodySpec, t: float) -> Pose:
        return MOTIONS[spec.motion.kind].pose(spec.motion, t)

    def _initial_free(self, spec: BodySpec) -> Pose:
        m = spec.motion
        return Pose(m.pivot.copy(), np.eye(self.dim), m.velocity.copy(),
                    m.angular_velocity.copy(), 0.0)

    def _inertia_world(self, b: int) -> np.ndarray:
        p = self.poses[b]
        I0 = self.specs[b].motion.inertia
        return p.R @ I0 @ p.R.T if self.dim == 3 else I0

    def _pack(self):
        for b, p in enumerate(self.poses):
            self.Xs[b] = p.X
            self.Rs[b] = p.R
            self.Vs[b] = p.V
            self.Ws[b] = p.omega

    def world_planes(self, b: int) -> np.ndarray:
        """n_w = R n, d_w = d - n . pivot + n_w . X (the inside test n . r >= d - n . pivot
        in body coordinates r = x_ref - pivot)."""
        s = self.specs[b]
        p = self.poses[b]
        dim = self.dim
        n = s.planes[:, :dim] @ p.R.T
        d = s.planes[:, dim] - s.planes[:, :dim] @ s.motion.pivot + n @ p.X
        return np.ascontiguousarray(np.concatenate([n, d[:, None]], axis=1))

    # one step
    def advance(self, t_new: float, dt: float, loads: tuple[np.ndarray, np.ndarray] | None):
        """Poses at t_new: prescribed ones exactly; free ones kicked by gravity and the
        boundary-particle loads (force, torque about X) of the last force evaluation."""
        dim = self.dim
        self.elapsed += dt
        for b, s in enumerate(self.specs):
            tq = np.zeros(3)
            fl = np.zeros(dim)
            if loads is not None:
                fl, tq = loads[0][b], loads[1][b]
                self.impulse[b] += dt * fl
                self.angular_impulse[b] += dt * tq
            if not s.free:
                if s.moving:
                    self.poses[b] = self._prescribed(s, t_new)
                continue
            p = self.poses[b]
            M = s.motion.mass
            f = M * self.g + fl
            p.V = p.V + dt * f / M
            self._spin(b, dt * tq)
            p.X = p.X + dt * p.V
            w = p.omega
            if dim == 2:
                p.angle += dt * w[2]
                p.R = rotation_matrix(2, p.angle)
            else:
                wn = float(np.linalg.norm(w))
                if wn > 0.0:
                    p.R = rotation_matrix(3, wn * dt, w / wn) @ p.R
                p.omega = np.linalg.solve(self._inertia_world(b), self.L[b])
        self._pack()

    def _spin(self, b: int, dL: np.ndarray):
        """Add an angular impulse dL (about X) to free body b."""
        p = self.poses[b]
        if self.dim == 2:
            p.omega = p.omega + np.array([0.0, 0.0, dL[2] / self.specs[b].motion.inertia[0, 0]])
        else:
            self.L[b] = self.L[b] + dL
            p.omega = np.linalg.solve(self._inertia_world(b), self.L[b])

    def collide(self, pos, vel, kind) -> int:
        """Every body's collision pass; the opposite of the impulses goes to free bodies and
        into every body's load record. Then free bodies against containers."""
        bad = 0
        m = self.m
        for b, s in enumerate(self.specs):
            if s.planes.shape[0] == 0:
                continue
            p = self.poses[b]
            X3 = np.zeros(3)
            X3[:self.dim] = p.X
            k, dv, dl = collide_body(pos, vel, kind, self.world_planes(b), s.container,
                                     s.elasticity, X3, p.V, p.omega)
            bad += k
            J = -m * dv[:self.dim]
            if not np.any(J):
                continue
            dL = -m * dl
            self.impulse[b] += J
            self.angular_impulse[b] += dL
            if s.free:
                p.V = p.V + J / s.motion.mass
                self._spin(b, dL)
        self._contacts()
        self._pack()
        self.penetrations = bad
        return bad

    def _contacts(self):
        """Free bodies against containers: a vertex found behind a container face moves the
        body back onto it and an impulse along the face normal turns the vertex's approach
        speed v_n into -e v_n (up to 3 rounds). Free bodies do not collide with each other
        or with obstacles."""
        dim = self.dim
        for b, s in enumerate(self.specs):
            if not s.free:
                continue
            p = self.poses[b]
            M = s.motion.mass
            ref = s.polytope.vertices - s.motion.pivot
            for _ in range(3):
                verts = p.X + ref @ p.R.T
                worst = None
                for c, cs in enumerate(self.specs):
                    if c == b or not cs.container or cs.planes.shape[0] == 0:
                        continue
                    wp = self.world_planes(c)
                    sd = verts @ wp[:, :dim].T - wp[:, dim]
                    k, q = np.unravel_index(np.argmin(sd), sd.shape)
                    if sd[k, q] < 0 and (worst is None or sd[k, q] < worst[0]):
                        worst = (sd[k, q], k, wp[q, :dim], c)
                if worst is None:
                    break
                depth_, k, n, c = worst
                p.X = p.X - depth_ * n
                cp = self.poses[c]
                x = p.X + ref[k] @ p.R.T
                r = x - p.X
                vrel = (p.V + cross(dim, p.omega, r)) - (cp.V + cross(dim, cp.omega, x - cp.X))
                vn = float(vrel @ n)
                if vn >= 0.0:
                    continue
                rn = moment(dim, r, n)
                Iw = self._inertia_world(b)
                if dim == 2:
                    k_rot = rn[2] ** 2 / Iw[0, 0]
                else:
                    k_rot = float(np.cross(np.linalg.solve(Iw, rn), r) @ n)
                # the contact's elasticity: the smaller of the two bodies'
                e = min(self.specs[c].elasticity, s.elasticity)
                j = -(1.0 + e) * vn / (1.0 / M + k_rot)
                p.V = p.V + j * n / M
                self._spin(b, j * rn)
                self.impulse[c] -= j * n
                self.angular_impulse[c] -= moment(dim, x - cp.X, j * n)

    # output
    def frame_loads(self):
        """Mean force and torque the fluid (and contacts) put on each body since the last
        call: impulses over the elapsed time."""
        if self.elapsed > 0:
            self.last_force = self.impulse / self.elapsed
            self.last_torque = self.angular_impulse / self.elapsed
        self.impulse[:] = 0.0
        self.angular_impulse[:] = 0.0
        self.elapsed = 0.0
        return self.last_force, self.last_torque

    def world_vertices(self, b: int) -> np.ndarray | None:
        s = self.specs[b]
        if s.polytope is None:
            return None
        p = self.poses[b]
        return p.X + (s.polytope.vertices - s.motion.pivot) @ p.R.T


def wall_penetrations(bodies: BodySet, pos: np.ndarray, fluid: np.ndarray, dx: float) -> int:
    """How many fluid particles (indices `fluid` into pos) lie deeper than dx/2 into a
    wall's solid (sphcli.bodies.walls), each wall at its pose now."""
    n = 0
    for b, s in enumerate(bodies.specs):
        if s.wall is None or fluid.size == 0:
            continue
        p = bodies.poses[b]
        # body frame at t = 0: x_ref = pivot + R^T (x - X)
        ref = s.motion.pivot[:, None] + p.R.T @ (pos[:, fluid] - p.X[:, None])
        n += int(np.count_nonzero(s.wall.penetrated(np.ascontiguousarray(ref), dx)))
    return n


def attached_particle_loads(bodies: BodySet, pos, acc, ids, body_of, gravity):
    """Force and torque (about X) of the fluid on each body's boundary particles:
    m (a_i - g) summed over them (a_i from the last force evaluation)."""
    B = len(bodies.specs)
    f = np.zeros((B, bodies.dim))
    t = np.zeros((B, 3))
    attached_loads(pos, acc, ids, body_of, bodies.Xs, np.asarray(gravity, dtype=np.float64),
                   bodies.m, f, t)
    return f, t
