"""Walls of any shape made of boundary particles ([[bodies]] that are not convex polytopes,
and open ones: sphcli.bodies.walls): their layers against brute force, moments, errors,
moving and free walls, the penetration count and the bodies' output."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from sphcli.bodies import boundary_layer_sites, resolve_bodies, slip_normals
from sphcli.bodies.geometry import polygon_moments
from sphcli.bodies.walls import _mesh_moments
from sphcli.case import CaseError, load_case_text
from sphcli.geometry.mesh import inside_mesh, load_mesh
from sphcli.geometry.polygon import inside_polygon
from sphcli.io import read_vtkhdf
from sphcli.model import derive
from sphcli.solver import Solver
from sphcli.state import initial_state
from test_bodies import body_rows, diagnostics, run
from test_distance import triangle_distances
from test_shapes import L_POLYGON, prism, write_mesh

REPO = Path(__file__).resolve().parents[1]

BASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
[particles]
dx = {dx}
kernel = "wendland_c2"
h_over_dx = 2.0
[fluid]
v_ref = 2.0
clamp_negative_pressure = true
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
"""

# A U-shaped (non-convex) paddle: its notch opens upwards.
U_PADDLE = [[0.3, 0.2], [0.7, 0.2], [0.7, 0.45], [0.6, 0.45], [0.6, 0.3], [0.4, 0.3],
            [0.4, 0.45], [0.3, 0.45]]


def case_with(body: str, dx: float = 0.01, extra: str = ""):
    return load_case_text(BASE.format(dx=dx) + extra + "\n[[bodies]]\nname = \"wall\"\n"
                          + body)


def lattice(dx: float, lo=(0.0, 0.0), hi=(1.0, 1.0)) -> np.ndarray:
    axes = [np.arange(a - 10 * dx, b + 10 * dx, dx) + 0.5 * dx for a, b in zip(lo, hi)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g])


def segment_distance(x: np.ndarray, v: np.ndarray, closed: bool) -> np.ndarray:
    """Unsigned distance of points (2, n) to the polyline v (independent numpy form)."""
    segs = list(zip(v[:-1], v[1:])) + ([(v[-1], v[0])] if closed else [])
    best = np.full(x.shape[1], np.inf)
    for a, b in segs:
        e = b - a
        t = np.clip(((x.T - a) @ e) / (e @ e), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(x.T - (a + t[:, None] * e), axis=1))
    return best


def same_sites(a: np.ndarray, b: np.ndarray, dx: float) -> bool:
    ka = {tuple(k) for k in np.round(a.T / dx - 0.5).astype(int)}
    kb = {tuple(k) for k in np.round(b.T / dx - 0.5).astype(int)}
    return ka == kb


# ---- layers against brute force -----------------------------------------------------------
def test_circle_obstacle_layers_are_the_sites_within_layers_dx_inside():
    dx, r, c = 0.01, 0.1, np.array([0.5, 0.7])
    case = case_with(f'role = "obstacle"\nshape = "circle"\ncentre = [0.5, 0.7]\n'
                     f'radius = {r}\nboundary_layers = 3\n')
    spec = resolve_bodies(case, (False, False))[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    x = lattice(dx)
    rho = np.linalg.norm(x - c[:, None], axis=0)
    want = x[:, (rho < r) & (rho > r - 3 * dx)]
    assert same_sites(got, want, dx)
    # an annulus of area pi (r^2 - (r - 3 dx)^2), one site per dx^2
    annulus = math.pi * (r * r - (r - 3 * dx) ** 2) / dx ** 2
    assert abs(got.shape[1] / annulus - 1.0) < 0.05


@pytest.mark.parametrize("role", ["obstacle", "container"])
@pytest.mark.parametrize("flip", [False, True], ids=["ccw", "cw"])
def test_nonconvex_polygon_layers_match_brute_force(role, flip):
    dx, layers = 0.01, 3
    v = np.array(U_PADDLE[::-1] if flip else U_PADDLE)
    case = case_with(f'role = "{role}"\nshape = "polygon"\nvertices = {v.tolist()}\n'
                     f'boundary_layers = {layers}\n')
    spec = resolve_bodies(case, (False, False))[1]
    assert spec.wall is not None and spec.planes.shape[0] == 0  # no collision planes
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    x = lattice(dx, (0.2, 0.1), (0.8, 0.55))
    inside = inside_polygon(v, x)
    solid = inside if role == "obstacle" else ~inside
    want = x[:, solid & (segment_distance(x, v, True) < layers * dx)]
    assert same_sites(got, want, dx)


@pytest.mark.parametrize("side", ["left", "right"])
def test_open_polyline_layers_on_its_side_and_not_beyond_its_ends(side):
    dx, layers = 0.01, 2
    v = np.array([[0.2, 0.6], [0.5, 0.4], [0.8, 0.6]])  # a V, travelled left to right
    case = case_with(f'role = "obstacle"\nshape = "polyline"\nvertices = {v.tolist()}\n'
                     f'side = "{side}"\nboundary_layers = {layers}\n')
    spec = resolve_bodies(case, (False, False))[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    x = lattice(dx, (0.1, 0.3), (0.9, 0.7))
    d = segment_distance(x, v, False)
    # brute force: the side of the V (below it is the right of the travel), and the nearest
    # point not an end vertex (within the two end segments' perpendicular slabs)
    below = x[1] < np.interp(x[0], v[:, 0], v[:, 1])
    e0, e1 = v[1] - v[0], v[2] - v[1]
    within = (((x.T - v[0]) @ e0) > 0) & (((x.T - v[2]) @ e1) < 0)
    on_side = below if side == "right" else ~below
    want = x[:, on_side & within & (d < layers * dx) & (d > 0)]
    assert same_sites(got, want, dx)
    assert got.shape[1] > 0


# ---- moments of the outlines (free walls) -------------------------------------------------
def test_polygon_and_mesh_moments_of_an_l_shape():
    # The L of tests/test_shapes (unit squares: [0,2]x[0,1] and [0,1]x[1,2]) by composite
    # rectangles: area 3, centroid (5/6, 5/6), polar moment about it.
    v = np.asarray(L_POLYGON, dtype=float)
    area, cen, j = polygon_moments(v if _signed(v) > 0 else v[::-1])
    rects = [((0, 2), (0, 1)), ((0, 1), (1, 2))]
    a = sum((x1 - x0) * (y1 - y0) for (x0, x1), (y0, y1) in rects)
    c = sum(np.array([(x0 + x1) / 2, (y0 + y1) / 2]) * (x1 - x0) * (y1 - y0)
            for (x0, x1), (y0, y1) in rects) / a
    jo = sum((x1 - x0) * (y1 - y0) * (((x1 - x0) ** 2 + (y1 - y0) ** 2) / 12
                                      + ((x0 + x1) / 2) ** 2 + ((y0 + y1) / 2) ** 2)
             for (x0, x1), (y0, y1) in rects)
    assert area == pytest.approx(a)
    np.testing.assert_allclose(cen, c)
    assert j[0, 0] == pytest.approx(jo - a * c @ c)
    # the L extruded by 1 along z: the same centroid in x, y; I_zz = the polar moment x 1
    pts, tri = prism(v, 1.0, fan_from=3)
    vol, cen3, inertia = _mesh_moments(pts, tri)
    assert vol == pytest.approx(a)
    np.testing.assert_allclose(cen3, [c[0], c[1], 0.5], atol=1e-12)
    assert inertia[2, 2] == pytest.approx(jo - a * c @ c)


def _signed(v):
    x, y = v[:, 0], v[:, 1]
    return 0.5 * (x * np.roll(y, -1) - np.roll(x, -1) * y).sum()


# ---- errors ---------------------------------------------------------------------------------
@pytest.mark.parametrize("body, key, words", [
    ('role = "obstacle"\nshape = "circle"\ncentre = [0.5, 0.7]\nradius = 0.1\n',
     "bodies.0.boundary_layers", "boundary particles alone"),
    (f'role = "obstacle"\nshape = "polygon"\nvertices = {U_PADDLE}\n',
     "bodies.0.boundary_layers", "non-convex polygon"),
    ('shape = "polyline"\nvertices = [[0.2, 0.6], [0.8, 0.6]]\nboundary_layers = 2\n',
     "bodies.0.side", "missing"),
    ('shape = "polyline"\nvertices = [[0.2, 0.6], [0.8, 0.6]]\nside = "front"\n'
     'boundary_layers = 2\n', "bodies.0.side", "not a side of a polyline"),
    ('role = "obstacle"\nshape = "circle"\ncentre = [0.5, 0.7]\nradius = 0.1\nside = "left"\n'
     'boundary_layers = 2\n', "bodies.0.side", "not used by shape"),
    ('shape = "polyline"\nvertices = [[0.2, 0.6], [0.8, 0.6]]\nside = "left"\n'
     'boundary_layers = 2\n[bodies.motion]\nkind = "free"\ndensity = 500.0\n',
     "bodies.0.motion.kind", "encloses no volume"),
    ('shape = "polyline"\nvertices = [[0.2, 0.6], [0.2, 0.6]]\nside = "left"\n'
     'boundary_layers = 2\n', "bodies.0.vertices", "coincide"),
    ('role = "obstacle"\nshape = "polygon"\nvertices = [[0.2, 0.6], [0.6, 0.9], [0.6, 0.6], '
     '[0.2, 0.9]]\nboundary_layers = 2\n', "bodies.0.vertices", "intersects itself"),
    ('role = "obstacle"\nshape = "sphere"\ncentre = [0.5, 0.7]\nradius = 0.1\n'
     'boundary_layers = 2\n', "bodies.0.shape", "3D shape"),
    ('role = "obstacle"\nshape = "circle"\ncentre = [0.5, 0.7]\nradius = 0.1\n'
     'lower = [0.0, 0.0]\nboundary_layers = 2\n', "bodies.0.lower", "not used by shape"),
])
def test_wall_errors_name_the_key(body, key, words):
    with pytest.raises(CaseError) as e:
        case_with(body)
    assert e.value.key == key
    assert words in str(e.value)


def test_cli_refuses_a_wall_without_layers_with_exit_2_and_writes_nothing(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text(BASE.format(dx=0.02) + '[[bodies]]\nname = "log"\nrole = "obstacle"\n'
                    'shape = "circle"\ncentre = [0.5, 0.7]\nradius = 0.1\n')
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "c.toml:" in p.stderr and "bodies.0.boundary_layers" in p.stderr
    assert not out.exists()


# ---- moving walls, penetrations -------------------------------------------------------------
def paddle_solver(kind_table: str, dx: float = 0.02):
    case = case_with(f'role = "obstacle"\nshape = "polygon"\nvertices = {U_PADDLE}\n'
                     f'boundary_layers = 2\n' + kind_table, dx=dx)
    model = derive(case)
    init = initial_state(case, model.bodies)
    s = Solver(model, init.pos.copy(), init.vel.copy(), init.kind.copy(), threads=1,
               body_of=init.body_of.copy())
    return s, init


def test_rotating_nonconvex_paddle_carries_its_particles_and_keeps_the_fluid_out():
    s, init = paddle_solver('[bodies.motion]\nkind = "rotation"\nomega = 2.0\n')
    assert init.removed["wall"] > 0  # the fluid in the paddle's solid was left out
    for _ in range(200):
        s.step()
    B = s.bodies
    pose = B.poses[1]
    spec = B.specs[1]
    mine = init.body_of[s.ids] == 1  # by slot (the solver sorts particles by cell)
    ref = init.pos[:, s.ids[mine]]  # their sites at t = 0
    # every boundary particle is its site turned by omega t about the paddle's centroid
    want = pose.X[:, None] + pose.R @ (ref - spec.motion.pivot[:, None])
    ang = math.atan2(pose.R[1, 0], pose.R[0, 0])
    assert ang == pytest.approx(2.0 * s.t, rel=1e-9)
    np.testing.assert_allclose(s.pos[:, mine], want, atol=1e-12)
    assert s.wall_penetrations() == 0


def test_penetration_count_sees_a_particle_inside_a_wall():
    s, init = paddle_solver("")
    assert s.wall_penetrations() == 0
    fluid = np.nonzero(s.kind == 0)[0]
    s.pos[:, fluid[0]] = [0.35, 0.35]  # in the U's left arm, 0.05 m (2.5 dx) deep
    s.pos[:, fluid[1]] = [0.5, 0.4]  # in the notch: fluid side, not a penetration
    assert s.wall_penetrations() == 1
    s.pos[:, fluid[1]] = [0.5, 0.3 - 0.4 * 0.02]  # 0.4 dx into the notch's floor: not yet
    assert s.wall_penetrations() == 1
    s.pos[:, fluid[1]] = [0.5, 0.3 - 0.6 * 0.02]  # 0.6 dx: past the outer layer's centres
    assert s.wall_penetrations() == 2


def test_free_slip_wall_normals_are_the_circle_radials():
    dx = 0.01
    case = case_with('role = "obstacle"\nshape = "circle"\ncentre = [0.5, 0.7]\n'
                     'radius = 0.1\nboundary_layers = 3\nslip = "free"\n')
    model = derive(case)
    init = initial_state(case, model.bodies)
    n = slip_normals(model.bodies, init.pos, init.body_of, [0, 0], [1, 1], [False, False], dx)
    mine = init.body_of == 1
    radial = init.pos[:, mine] - np.array([[0.5], [0.7]])
    radial /= np.linalg.norm(radial, axis=0)
    np.testing.assert_allclose(n[:, mine], radial, atol=1e-6)  # outwards: into the fluid
    assert not n[:, ~mine].any()


def test_floating_circle_is_half_submerged(tmp_path):
    # A log of density 500 kg/m^3 (half the water's) floats with half its area under water:
    # a free wall of boundary particles alone (no collision planes), its mass and inertia
    # from the circle. Bound as the floating box's (tests/test_bodies.py): within 10 %.
    # Measured: 0.475 at dx = 0.02, 0.498 at dx = 0.01.
    case = tmp_path / "log.toml"
    case.write_text(BASE.format(dx=0.02).replace("upper = [1.0, 0.5]", "upper = [1.0, 0.4]")
                    .replace("end = 0.1", "end = 3.0")
                    + '[viscosity.monaghan]\nalpha = 0.05\n[output]\nevery = 0.1\n'
                    '[[bodies]]\nname = "log"\nrole = "obstacle"\nshape = "circle"\n'
                    'centre = [0.5, 0.42]\nradius = 0.1\nboundary_layers = 2\n'
                    '[bodies.motion]\nkind = "free"\ndensity = 500.0\n')
    out = run(case, tmp_path / "run", threads=2)
    r = read_vtkhdf(out / "particles.vtkhdf")
    rows = body_rows(out, "log")
    frac = []
    for k, t in enumerate(r.times):
        if t < 1.5:
            continue
        pts, f = r.frame(k)
        x, y = pts[f["kind"] == 0, 0], pts[f["kind"] == 0, 1]
        far = np.abs(x - 0.5) > 0.2
        col = np.floor(x[far] / 0.02).astype(int)
        level = float(np.median([y[far][col == c].max() for c in np.unique(col)])) + 0.01
        h = np.clip(level - float(rows[k]["y"]), -0.1, 0.1)  # the level above the centre
        a = math.acos(-h / 0.1)  # the submerged segment's half angle
        frac.append((a - math.sin(2 * a) / 2) / math.pi)
    assert abs(np.mean(frac) - 0.5) < 0.05
    assert diagnostics(out)["penetrations"].max() == 0


def test_open_wall_outline_is_a_poly_line_in_the_bodies_output(tmp_path):
    case = tmp_path / "baffle.toml"
    case.write_text(BASE.format(dx=0.04).replace("end = 0.1", "end = 0.02")
                    + '[output]\nevery = 0.01\n[[bodies]]\nname = "baffle"\n'
                    'shape = "polyline"\nvertices = [[0.5, 0.2], [0.5, 0.7]]\nside = "left"\n'
                    'boundary_layers = 2\n[bodies.motion]\nkind = "oscillation"\n'
                    'translation_amplitude = [0.02, 0.0]\nperiod = 0.5\n')
    out = run(case, tmp_path / "run")
    m = meshio.read(out / "bodies" / "baffle_000002.vtu")
    assert [c.type for c in m.cells] == ["line"]  # a segment, not a closed polygon
    assert m.cells[0].data.tolist() == [[0, 1]]
    x = m.points[:, 0]
    assert np.allclose(x, 0.5 + 0.02 * math.sin(2 * math.pi * 0.02 / 0.5))


# ---- 3D: analytic shapes --------------------------------------------------------------------
BASE_3D = """
[domain]
dimension = 3
lower = [0.0, 0.0, 0.0]
upper = [1.0, 1.0, 1.0]
[particles]
dx = 0.04
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0, 0.0]
upper = [1.0, 1.0, 0.3]
[[bodies]]
name = "wall"
"""


def test_sphere_obstacle_layers_are_the_sites_within_layers_dx_inside():
    dx = 0.04
    case = load_case_text(BASE_3D + 'role = "obstacle"\nshape = "sphere"\n'
                          'centre = [0.5, 0.5, 0.5]\nradius = 0.3\nboundary_layers = 2\n')
    spec = resolve_bodies(case, (False,) * 3)[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    axes = np.arange(-5, 30) * dx + 0.5 * dx
    x = np.stack([g.ravel() for g in np.meshgrid(axes, axes, axes, indexing="ij")])
    rho = np.linalg.norm(x - 0.5, axis=0)
    want = x[:, (rho < 0.3) & (rho > 0.3 - 2 * dx)]
    assert same_sites(got, want, dx)


@pytest.mark.parametrize("role", ["obstacle", "container"])
def test_oblique_cylinder_layers_match_brute_force(role):
    dx, R, layers = 0.04, 0.2, 2
    a, b = np.array([0.3, 0.35, 0.3]), np.array([0.7, 0.6, 0.75])
    case = load_case_text(BASE_3D + f'role = "{role}"\nshape = "cylinder"\n'
                          f'axis = [{a.tolist()}, {b.tolist()}]\nradius = {R}\n'
                          f'boundary_layers = {layers}\n')
    spec = resolve_bodies(case, (False,) * 3)[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    axes = np.arange(-2, 27) * dx + 0.5 * dx
    x = np.stack([g.ravel() for g in np.meshgrid(axes, axes, axes, indexing="ij")])
    e = (b - a) / np.linalg.norm(b - a)
    L = np.linalg.norm(b - a)
    t = e @ (x - a[:, None])
    rho = np.linalg.norm(x - a[:, None] - np.outer(e, t), axis=0)
    inside = (t > 0) & (t < L) & (rho < R)
    # outside: the distance to the nearest point of the solid (t and rho clamped);
    # inside: to the nearest of the mantle and the two ends
    out_d = np.hypot(t - np.clip(t, 0, L), rho - np.minimum(rho, R))
    in_d = np.minimum(R - rho, np.minimum(t, L - t))
    solid = inside if role == "obstacle" else ~inside
    d = np.where(inside, in_d, out_d)
    want = x[:, solid & (d < layers * dx) & (d > 0)]
    assert same_sites(got, want, dx)


# ---- 3D: meshes and open surfaces -----------------------------------------------------------
def _lattice_3d(dx, lo, hi):
    axes = [np.arange(a, b, dx) + 0.5 * dx for a, b in zip(lo, hi)]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])


def test_mesh_obstacle_layers_match_brute_force(tmp_path):
    dx, layers = 0.04, 2
    # a non-convex L prism, its faces half a spacing from the sites (none on a face)
    pts, tri = prism(L_POLYGON * 0.2 + 0.28, 0.4, fan_from=3)
    pts[:, 2] += 0.28
    path = write_mesh(tmp_path / "l.stl", pts, tri)
    case = load_case_text(BASE_3D + f'role = "obstacle"\nshape = "mesh"\nfile = "{path}"\n'
                          f'boundary_layers = {layers}\n')
    spec = resolve_bodies(case, (False,) * 3)[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    x = _lattice_3d(dx, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    m = load_mesh(path)
    inside = inside_mesh(m, x)
    d = triangle_distances(x, m.points, m.triangles).min(axis=1)
    want = x[:, inside & (d < layers * dx)]
    assert same_sites(got, want, dx)
    assert got.shape[1] > 100


@pytest.mark.parametrize("side", ["front", "back"])
def test_open_surface_layers_on_its_side_and_within_its_rim(tmp_path, side):
    dx, layers = 0.04, 2
    # a flat square at z = 0.64 over [0.28, 0.68]^2, normals up: front is above; its plane
    # and rim half a spacing from the sites
    pts = np.array([[0.28, 0.28, 0.64], [0.68, 0.28, 0.64], [0.68, 0.68, 0.64],
                    [0.28, 0.68, 0.64]])
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    path = write_mesh(tmp_path / "plate.stl", pts, tri)
    case = load_case_text(BASE_3D + f'shape = "surface"\nfile = "{path}"\nside = "{side}"\n'
                          f'boundary_layers = {layers}\n')
    spec = resolve_bodies(case, (False,) * 3)[1]
    got = boundary_layer_sites(spec, case.domain.lower, dx)
    x = _lattice_3d(dx, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    over = np.all((x[:2] > 0.28) & (x[:2] < 0.68), axis=0)
    h = x[2] - 0.64 if side == "front" else 0.64 - x[2]
    want = x[:, over & (h > 0) & (h < layers * dx)]
    assert same_sites(got, want, dx)
    assert got.shape[1] == 10 * 10 * 2


def test_penetration_count_inside_a_mesh_wall(tmp_path):
    pts, tri = prism(L_POLYGON * 0.2 + 0.3, 0.4, fan_from=3)
    pts[:, 2] += 0.3
    path = write_mesh(tmp_path / "l.stl", pts, tri)
    case = load_case_text(BASE_3D.replace("dx = 0.04", "dx = 0.05")
                          + f'role = "obstacle"\nshape = "mesh"\nfile = "{path}"\n'
                          'boundary_layers = 2\n')
    model = derive(case)
    init = initial_state(case, model.bodies)
    s = Solver(model, init.pos.copy(), init.vel.copy(), init.kind.copy(), threads=1,
               body_of=init.body_of.copy())
    assert s.wall_penetrations() == 0
    fluid = np.nonzero(s.kind == 0)[0]
    s.pos[:, fluid[0]] = [0.4, 0.4, 0.5]  # deep in the L's corner square (0.1 m from faces)
    s.pos[:, fluid[1]] = [0.62, 0.62, 0.5]  # in the L's notch: outside, not counted
    assert s.wall_penetrations() == 1

