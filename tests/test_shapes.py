"""Fluid regions of any shape ([[blocks]] shape, subtract; sphcli.geometry): filled volumes
against the exact ones, inside tests against brute force, box blocks filled as before,
every error the loader gives, `check`'s report and short runs through `sphcli run`."""
from __future__ import annotations

import functools
import json
import math
import subprocess
import sys

import meshio
import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from sphcli.case import CaseError, case_to_toml, load_case, load_case_text
from sphcli.case.schema import Region
from sphcli.geometry import block_sites, region_volumes, solid_of
from sphcli.geometry.mesh import load_mesh, rotation_xyz, winding_number
from sphcli.geometry.polygon import inside_polygon
from sphcli.report import check_report, format_check
from sphcli.state import _block_particles, block_lattice, initial_state
from timeouts import scaled

HEAD_2D = """\
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [2.0, 2.0]
[particles]
dx = 0.02
[fluid]
clamp_negative_pressure = true
[viscosity.monaghan]
alpha = 0.02
[forces]
gravity = [0.0, -9.81]
[time]
end = 0.01
max_steps = 3
[output]
every = 0.005
"""

HEAD_3D = """\
[domain]
dimension = 3
lower = [0.0, 0.0, 0.0]
upper = [2.0, 2.0, 2.0]
[particles]
dx = 0.05
[time]
end = 0.01
"""


def write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(tmp_path, text) -> CaseError:
    with pytest.raises(CaseError) as info:
        load_case(write(tmp_path, text))
    return info.value


def icosphere(radius: float, centre, levels: int = 3):
    """A closed triangle mesh of a sphere: the icosahedron, each triangle split in four
    `levels` times, the points pushed onto the sphere."""
    t = (1.0 + 5 ** 0.5) / 2.0
    p = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    pts = [np.array(q, dtype=float) / np.linalg.norm(q) for q in p]
    tri = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
           (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
           (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(levels):
        mid = {}

        def middle(a, b, mid=mid):
            key = (min(a, b), max(a, b))
            if key not in mid:
                m = pts[a] + pts[b]
                pts.append(m / np.linalg.norm(m))
                mid[key] = len(pts) - 1
            return mid[key]

        new = []
        for a, b, c in tri:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        tri = new
    return np.array(pts) * radius + np.asarray(centre, dtype=float), np.array(tri)


L_POLYGON = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])


def prism(polygon: np.ndarray, height: float, fan_from: int):
    """A closed, outward-oriented triangle mesh of a counter-clockwise polygon extruded
    along z over [0, height]; caps fanned from a vertex that sees all others."""
    m = polygon.shape[0]
    pts = np.concatenate([np.c_[polygon, np.zeros(m)], np.c_[polygon, np.full(m, height)]])
    tri = []
    for i in range(m):
        j = (i + 1) % m
        tri += [(i, j, m + j), (i, m + j, m + i)]
    order = [(fan_from + k) % m for k in range(m)]
    for a, b in zip(order[1:-1], order[2:]):
        tri.append((m + fan_from, m + a, m + b))  # top, normal +z
        tri.append((fan_from, b, a))  # bottom, normal -z
    return pts, np.array(tri)


def write_mesh(path, pts, tri):
    meshio.write(str(path), meshio.Mesh(pts, [("triangle", tri)]))
    return path


# --- volumes -------------------------------------------------------------------------------

def filled_fraction(region: Region, dim: int, dx: float) -> float:
    """count x dx^dim over the exact volume."""
    from sphcli.case.schema import Block

    fields = {k: getattr(region, k) for k in Region.__dataclass_fields__}
    n = block_sites(Block(**fields), dim, dx).shape[1]
    return n * dx ** dim / solid_of(region, dim).volume


@pytest.mark.parametrize("region, dim, dx", [
    (Region(shape="circle", centre=(0.7, 0.9), radius=0.5), 2, 0.05),  # 20 across
    (Region(shape="circle", centre=(0.7, 0.9), radius=0.5), 2, 0.03),
    (Region(shape="sphere", centre=(1.0, 1.0, 1.0), radius=0.5), 3, 0.05),
    (Region(shape="sphere", centre=(1.0, 1.0, 1.0), radius=0.5), 3, 0.04),
    (Region(shape="cylinder", axis=((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), radius=0.5), 3, 0.05),
    (Region(shape="cylinder", axis=((0.1, 0.2, 0.3), (0.9, 0.7, 1.1)), radius=0.5), 3, 0.05),
    (Region(shape="polygon", vertices=((0.0, 0.0), (1.0, 0.3), (0.4, 0.5), (0.2, 1.1))), 2,
     0.02),
])
def test_filled_volume_within_one_percent(region, dim, dx):
    assert filled_fraction(region, dim, dx) == pytest.approx(1.0, abs=0.01)


def test_mesh_filled_volume_within_one_percent(tmp_path):
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0))
    path = write_mesh(tmp_path / "ball.stl", pts, tri)
    region = Region(shape="mesh", file=str(path))
    mesh = solid_of(region, 3).mesh
    assert mesh.triangles.shape[0] == 1280
    assert mesh.volume == pytest.approx(4 / 3 * math.pi * 0.125, rel=0.02)  # inscribed
    # 33 across (every resolution from 20 across: the test below)
    assert filled_fraction(region, 3, 0.03) == pytest.approx(1.0, abs=0.01)


# Shapes 1 m across (a circle's or a sphere's diameter, a cylinder's; the z-aligned
# cylinder 1 m long, so its flat ends lie on the lattice at each resolution), placed off
# any lattice of their own. On the corner lattice (fill = "corner") the circle errs by up
# to 1.7 %, the sphere 2.0 %, the icosphere 1.7 % over these resolutions (docs/geometry.md).
ROUND_REGIONS = {
    "circle": (Region(shape="circle", centre=(0.7, 0.9), radius=0.5), 2, 60),
    "sphere": (Region(shape="sphere", centre=(1.0, 1.0, 1.0), radius=0.5), 3, 60),
    "z cylinder": (Region(shape="cylinder", axis=((0.31, 0.27, 0.1), (0.31, 0.27, 1.1)),
                          radius=0.5), 3, 60),
    "oblique cylinder": (Region(shape="cylinder", axis=((0.1, 0.2, 0.3), (0.9, 0.7, 1.1)),
                                radius=0.5), 3, 40),  # 20 to 40 across: 3x the sites
}


def fractions_over_resolutions(region: Region, dim: int, last: int) -> np.ndarray:
    return np.array([filled_fraction(region, dim, 1.0 / n) for n in range(20, last + 1)])


@pytest.mark.parametrize("name", list(ROUND_REGIONS))
def test_filled_volume_within_one_percent_at_every_resolution_from_20_across(name):
    region, dim, last = ROUND_REGIONS[name]
    err = fractions_over_resolutions(region, dim, last) - 1.0
    worst = int(np.argmax(np.abs(err)))
    assert abs(err[worst]) <= 0.01, f"{name}: {err[worst]:+.2%} at {20 + worst} across"


def test_mesh_filled_volume_within_one_percent_at_every_resolution_from_20_across(tmp_path):
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0))
    region = Region(shape="mesh", file=str(write_mesh(tmp_path / "ball.stl", pts, tri)))
    err = fractions_over_resolutions(region, 3, 40) - 1.0  # 20 to 40 across
    worst = int(np.argmax(np.abs(err)))
    assert abs(err[worst]) <= 0.01, f"{err[worst]:+.2%} at {20 + worst} across"


def corner_sites(region: Region, dim: int, dx: float) -> np.ndarray:
    """The sites lo + (k + 1/2) dx of the region's bounding box [lo, hi) inside it, from
    scratch: the corner lattice (fill = "corner"; every shape's before fill existed)."""
    s = solid_of(region, dim)
    lo, hi = np.asarray(s.lower), np.asarray(s.upper)
    n = np.maximum(np.ceil((hi - lo) / dx - 0.5), 0).astype(int)  # the sites below hi
    axes = [lo[k] + (np.arange(n[k]) + 0.5) * dx for k in range(dim)]
    x = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    return x[:, s.inside(x)]


def block_of(region: Region, **keys):
    from sphcli.case.schema import Block

    return Block(**{k: getattr(region, k) for k in Region.__dataclass_fields__}, **keys)


def test_fill_corner_and_boundary_blocks_keep_the_corner_lattice(tmp_path):
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=2)
    mesh = Region(shape="mesh", file=str(write_mesh(tmp_path / "ball.stl", pts, tri)))
    circle, dx = ROUND_REGIONS["circle"][0], 1.0 / 26  # the circle's worst: +1.71 %
    for region, dim in ((circle, 2), (ROUND_REGIONS["sphere"][0], 3), (mesh, 3)):
        want = corner_sites(region, dim, dx)
        fitted = block_sites(block_of(region), dim, dx)
        assert not np.array_equal(fitted, want), region.shape  # shifted: else no test
        for keys in ({"fill": "corner"}, {"kind": "boundary"},
                     {"kind": "boundary", "fill": "corner"}):
            got = block_sites(block_of(region, **keys), dim, dx)
            assert np.array_equal(got, want), (region.shape, keys)
    # the loader's default for a boundary block: the corner lattice too
    case = load_case_text(block_2d('kind = "boundary"\nshape = "circle"\n'
                                   'centre = [0.7, 0.9]\nradius = 0.5\n'))
    assert case.blocks[0].fill is None
    assert np.array_equal(block_sites(case.blocks[0], 2, 0.02), corner_sites(circle, 2, 0.02))


def test_the_fitted_sites_are_the_same_for_the_run_check_and_resources():
    """One filling for the whole chain: the run's initial positions, `check`'s region count
    and the count sphcli.resources and the loader take (site_count); fill survives the
    resolved case's round trip."""
    from sphcli.geometry import site_count

    text = block_2d('shape = "circle"\ncentre = [0.7, 0.9]\nradius = 0.5\n'
                    'pressure = "hydrostatic"\n').replace("dx = 0.02", f"dx = {1 / 26!r}")
    case = load_case_text(text)
    x = block_sites(case.blocks[0], 2, 1 / 26)
    assert x.shape[1] != corner_sites(ROUND_REGIONS["circle"][0], 2, 1 / 26).shape[1]
    s = initial_state(case)
    assert np.array_equal(s.pos[0], x[0])  # a hydrostatic start compresses along y only
    assert (region_volumes(case)["blocks.0"]["particles"] == site_count(case.blocks[0], 2, 1 / 26)
            == x.shape[1] == s.pos.shape[1])
    corner = load_case_text(text.replace('pressure = "hydrostatic"\n', 'fill = "corner"\n'))
    assert corner.blocks[0].fill == "corner"
    assert load_case_text(case_to_toml(corner)) == corner


def test_without_a_candidate_within_tolerance_the_closest_is_taken(monkeypatch):
    """No tolerance at all: every candidate is filled and the first closest one taken."""
    import sphcli.geometry.fill as fill

    circle, dx = ROUND_REGIONS["circle"][0], 1.0 / 26
    b = block_of(circle)
    key, region = fill._key(b), dict(zip(fill._REGION_KEYS, fill._key(b)))
    target = solid_of(circle, 2).volume / dx ** 2
    fills = [fill._fill(region, key, (), 2, dx, f) for f in fill.offsets((True, True))]
    errors = [abs(int(k.sum()) - target) for _, _, k, _ in fills]
    best = int(np.argmin(errors))
    assert len(errors) == fill.N_OFFSETS and errors[best] < 0.5 < errors[0]
    monkeypatch.setattr(fill, "FIT_TOLERANCE", 0.0)
    monkeypatch.setattr(fill, "FIT_FLOOR", 0.0)
    monkeypatch.setattr(fill, "_sites_of", functools.lru_cache(maxsize=4)(
        fill._sites_of.__wrapped__))  # a cache of its own: the tolerance changes the sites
    lo, counts, keep, _ = fills[best]
    assert np.array_equal(block_sites(b, 2, dx), fill._grid(lo, counts, dx)[:, keep])


def test_flat_faces_keep_the_dx_over_2_offset():
    """A z-aligned cylinder's ends and a polygon's horizontal bottom edge lie half a spacing
    from their nearest sites, as a box's faces do, while the lattice shifts along the axes
    without a flat face (the fit changes the count there)."""
    dx = 1.0 / 26
    cyl = ROUND_REGIONS["z cylinder"][0]
    x = block_sites(block_of(cyl), 3, dx)
    assert x[2].min() == pytest.approx(0.1 + dx / 2, abs=1e-12)
    assert x[2].max() == pytest.approx(1.1 - dx / 2, abs=1e-12)  # 1 m: 26 spacings
    assert x.shape[1] != corner_sites(cyl, 3, dx).shape[1]  # shifted across the axis
    tri = Region(shape="polygon", vertices=((0.13, 0.21), (1.13, 0.21), (0.5, 1.08)))
    for dx in (1.0 / 20, 1.0 / 23, 1.0 / 37):
        x = block_sites(block_of(tri), 2, dx)
        assert x[1].min() == pytest.approx(0.21 + dx / 2, abs=1e-12)
        assert x.shape[1] * dx ** 2 == pytest.approx(0.435, rel=0.01)


def test_flat_face_registry_covers_every_shape_and_finds_the_flat_faces(tmp_path):
    from sphcli.geometry.fill import FLAT_FACES, flat_axes
    from sphcli.geometry.shapes import REGION_SHAPES

    assert set(FLAT_FACES) == set(REGION_SHAPES)

    def flat(region, dim, dx=0.02, subtract=()):
        b = block_of(region, subtract=subtract)
        from sphcli.geometry.fill import _key

        return flat_axes(_key(b), tuple(_key(r) for r in subtract), dim, dx).tolist()

    cyl = lambda a, b: Region(shape="cylinder", axis=(a, b), radius=0.3)  # noqa: E731
    assert flat(ROUND_REGIONS["circle"][0], 2) == [False, False]
    assert flat(ROUND_REGIONS["sphere"][0], 3) == [False, False, False]
    assert flat(cyl((0.5, 0.5, 0.1), (0.5, 0.5, 0.9)), 3) == [False, False, True]
    assert flat(cyl((0.1, 0.5, 0.5), (0.9, 0.5, 0.5)), 3) == [True, False, False]
    assert flat(cyl((0.1, 0.2, 0.3), (0.9, 0.7, 1.1)), 3) == [False, False, False]
    assert flat(cyl((0.1, 0.5, 0.5), (0.9, 0.6, 0.5)), 3) == [False, False, False]
    assert flat(Region(shape="box", lower=(0, 0), upper=(1, 1)), 2) == [True, True]
    slanted = ((0.0, 0.0), (1.0, 0.3), (0.4, 0.5), (0.2, 1.1))
    assert flat(Region(shape="polygon", vertices=slanted), 2) == [False, False]
    bottom = ((0.13, 0.21), (1.13, 0.21), (0.5, 1.08))
    assert flat(Region(shape="polygon", vertices=bottom), 2) == [False, True]
    side = ((0.13, 0.21), (0.13, 1.21), (0.9, 0.5))
    assert flat(Region(shape="polygon", vertices=side), 2) == [True, False]
    assert flat(Region(shape="polygon", vertices=tuple(map(tuple, L_POLYGON))), 2) == [True,
                                                                                         True]
    # a step shorter than dx (one site next to it at most) is not a flat face
    step = ((0.0, 0.0), (1.0, 0.3), (0.4, 0.5), (0.4 + 0.01, 0.5), (0.2, 1.1))
    assert flat(Region(shape="polygon", vertices=step), 2) == [False, False]
    assert flat(Region(shape="polygon", vertices=step), 2, dx=0.005) == [False, True]
    # a circle less a box: the box's faces are the block's
    box = Region(shape="box", lower=(0.5, 0.5), upper=(0.6, 0.6))
    assert flat(ROUND_REGIONS["circle"][0], 2, subtract=(box,)) == [True, True]
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=2)
    ball = Region(shape="mesh", file=str(write_mesh(tmp_path / "ball.stl", pts, tri)))
    assert flat(ball, 3) == [False, False, False]
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    path = str(write_mesh(tmp_path / "l.stl", pts, tri))
    assert flat(Region(shape="mesh", file=path), 3) == [True, True, True]
    # turned by 1e-7 degrees (its faces tilt by 2e-9 of their size: flat), then by 10
    assert flat(Region(shape="mesh", file=path, rotate=(1e-7, 1e-7, 1e-7)), 3) == [True] * 3
    assert flat(Region(shape="mesh", file=path, rotate=(0.0, 0.0, 10.0)), 3) == [False, False,
                                                                                 True]


def test_subtracted_regions_not_inside_the_block_keep_the_corner_lattice():
    """The exact volume the fit aims at assumes the subtracted regions inside the block
    and apart: where a site shows otherwise, the corner lattice."""
    circle, dx = ROUND_REGIONS["circle"][0], 1.0 / 26
    out = Region(shape="circle", centre=(1.2, 0.9), radius=0.1)  # half outside the circle
    inner = Region(shape="circle", centre=(0.7, 0.9), radius=0.1)
    for subtract, fitted in (((out,), False), ((inner,), True), ((inner, inner), False)):
        got = block_sites(block_of(circle, subtract=subtract), 2, dx)
        corner = corner_sites(circle, 2, dx)
        for r in subtract:
            corner = corner[:, ~solid_of(r, 2).inside(corner)]
        assert np.array_equal(got, corner) != fitted, subtract


def test_error_fill_invalid_or_volume_for_a_boundary_block(tmp_path):
    circle = 'shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
    err = error_of(tmp_path, block_2d(circle + 'fill = "centre"\n'))
    assert str(err).endswith('case.toml:22: blocks.0.fill: invalid value "centre" '
                             '(allowed: corner, volume)')
    err = error_of(tmp_path, block_2d(circle + 'kind = "boundary"\nfill = "volume"\n'))
    assert str(err).endswith(
        "case.toml:23: blocks.0.fill: a boundary block is filled on the lattice of its "
        "bounding box's corner (sites lower + (k + 1/2) dx), never shifted to fit its volume: "
        "walls stay where they are drawn, next to the fluid (allowed: \"corner\" (or leave it "
        "out) for a boundary block)")
    assert err.key == "blocks.0.fill"


def test_cli_refuses_a_bad_fill_with_exit_2(tmp_path):
    case = write(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
                                    'fill = 1\n'))
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "check", str(case)],
                          capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (f"sphcli: error: {case}:22: blocks.0.fill: expected a "
                                   "string, got integer")


def test_mesh_placement_scale_rotate_translate(tmp_path):
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    path = write_mesh(tmp_path / "l.obj", pts, tri)
    mesh = load_mesh(path, scale=0.5, translate=(1.0, 0.0, 0.2), rotate=(0.0, 0.0, 90.0))
    # the L's area 3, height 1, scaled by 1/2 along each axis
    assert mesh.volume == pytest.approx(3.0 / 8.0, rel=1e-12)
    want = 0.5 * pts @ rotation_xyz((0, 0, 90)).T + [1.0, 0.0, 0.2]
    assert np.allclose(np.sort(mesh.points, axis=0), np.sort(want, axis=0))
    # 90 degrees about z takes x to y
    assert np.allclose(rotation_xyz((0, 0, 90)) @ [1, 0, 0], [0, 1, 0])
    # about x first, then z: (0, 1, 0) -> (0, 0, 1) -> (0, 0, 1)
    assert np.allclose(rotation_xyz((90, 0, 90)) @ [0, 1, 0], [0, 0, 1])


# --- inside tests against brute force ----------------------------------------------------------

@pytest.mark.parametrize("name, vertices", [
    ("ccw triangle", [[0.1, 0.1], [0.9, 0.2], [0.4, 0.8]]),
    ("cw triangle", [[0.1, 0.1], [0.4, 0.8], [0.9, 0.2]]),
    ("ccw L", L_POLYGON.tolist()),
    ("cw L", L_POLYGON[::-1].tolist()),
    ("star", [[math.cos(a) * (1.0 if k % 2 == 0 else 0.4), math.sin(a) * (1.0 if k % 2 == 0
              else 0.4)] for k, a in enumerate(np.linspace(0, 2 * math.pi, 10, endpoint=False))]),
])
def test_polygon_inside_matches_brute_force(name, vertices):
    v = np.array(vertices)
    rng = np.random.default_rng(1)
    lo, hi = v.min(axis=0) - 0.1, v.max(axis=0) + 0.1
    x = rng.uniform(lo, hi, size=(20000, 2)).T
    want = MplPath(v).contains_points(x.T)
    got = inside_polygon(v, x)
    assert got.sum() > 1000
    assert np.array_equal(got, want), name


def test_mesh_inside_matches_brute_force_for_a_non_convex_rotated_prism(tmp_path):
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    path = write_mesh(tmp_path / "l.stl", pts, tri)
    R = rotation_xyz((30.0, -20.0, 45.0))
    mesh = load_mesh(path, scale=1.5, translate=(0.2, 0.3, 0.4), rotate=(30.0, -20.0, 45.0))
    rng = np.random.default_rng(2)
    x = rng.uniform(mesh.points.min(axis=0) - 0.2, mesh.points.max(axis=0) + 0.2,
                    size=(20000, 3)).T
    # back to the L's own frame: inside the L and 0 <= z <= 1
    local = R.T @ (x - np.array([0.2, 0.3, 0.4])[:, None]) / 1.5
    want = (MplPath(L_POLYGON).contains_points(local[:2].T)
            & (local[2] > 0.0) & (local[2] < 1.0))
    w = winding_number(mesh, x)
    assert want.sum() > 2000
    assert np.array_equal(w > 0.5, want)
    # a closed mesh: 1 inside, 0 outside (away from the surface)
    assert np.allclose(w[want], 1.0, atol=1e-6) and np.allclose(w[~want], 0.0, atol=1e-6)
    region = solid_of(Region(shape="mesh", file=str(path), scale=1.5, translate=(0.2, 0.3, 0.4),
                             rotate=(30.0, -20.0, 45.0)), 3)
    assert np.array_equal(region.inside(x), want)


def test_mesh_with_inward_normals_is_turned_out(tmp_path):
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    path = write_mesh(tmp_path / "inward.ply", pts, tri[:, ::-1])
    mesh = load_mesh(path)
    assert mesh.volume == pytest.approx(3.0)
    assert winding_number(mesh, np.array([[0.5], [0.5], [0.5]]))[0] == pytest.approx(1.0)


def test_sphere_and_cylinder_inside_tests():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 2.0, size=(3, 20000))
    s = solid_of(Region(shape="sphere", centre=(0.5, 0.5, 0.5), radius=0.7), 3)
    assert np.array_equal(s.inside(x), np.linalg.norm(x - 0.5, axis=0) < 0.7)
    a, b = np.array([0.0, 0.2, 0.1]), np.array([1.0, 1.0, 1.2])
    c = solid_of(Region(shape="cylinder", axis=(tuple(a), tuple(b)), radius=0.3), 3)
    e = (b - a) / np.linalg.norm(b - a)
    t = e @ (x - a[:, None])
    foot = a[:, None] + t * e[:, None]
    want = (t >= 0) & (t < np.linalg.norm(b - a)) & (np.linalg.norm(x - foot, axis=0) < 0.3)
    assert want.sum() > 200
    assert np.array_equal(c.inside(x), want)
    # the bounding box holds every inside point
    assert np.all(x[:, want] >= c.lower[:, None]) and np.all(x[:, want] <= c.upper[:, None])


# --- box blocks as before -------------------------------------------------------------------

def old_block_positions(case):
    """The positions sphcli.state filled before shapes existed (boxes only)."""
    dx = case.particles.dx
    rng = np.random.default_rng(case.particles.seed)
    out = []
    for i, b in enumerate(case.blocks):
        x = block_lattice(b.lower, b.upper, dx)
        covered = np.zeros(x.shape[1], dtype=bool)
        for a in case.blocks[:i]:
            covered |= np.all((x >= np.asarray(a.lower)[:, None])
                              & (x < np.asarray(a.upper)[:, None]), axis=0)
        x = np.ascontiguousarray(x[:, ~covered])
        if case.particles.jitter > 0.0 and b.kind == "fluid":
            x += case.particles.jitter * dx * rng.uniform(-1.0, 1.0, size=x.shape)
        out.append(x)
    return np.concatenate(out, axis=1)


BOXES = HEAD_2D + """\
[[blocks]]
lower = [0.0, 0.0]
upper = [0.71, 0.5]
[[blocks]]
lower = [0.5, 0.2]
upper = [1.33, 0.9]
[[blocks]]
kind = "boundary"
lower = [1.5, 0.0]
upper = [1.6, 1.0]
"""


@pytest.mark.parametrize("extra", ["", "[particles]\njitter = 0.2\nseed = 7\n"])
def test_box_blocks_fill_exactly_as_before(extra):
    text = BOXES.replace("[particles]\ndx = 0.02\n", "[particles]\ndx = 0.02\n"
                         + extra.replace("[particles]\n", ""))
    case = load_case_text(text)
    pos = _block_particles(case, None)[0]
    assert np.array_equal(pos, old_block_positions(case))  # bit for bit


def test_box_block_of_the_example_case_is_its_lattice():
    from pathlib import Path

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "dam_break_2d.toml")
    b = case.blocks[0]
    assert b.shape == "box"
    pos = _block_particles(case, None)[0]
    assert np.array_equal(pos, block_lattice(b.lower, b.upper, case.particles.dx))
    assert region_volumes(case) == {}


# --- subtract, overlaps, pressure --------------------------------------------------------------

POLY_MINUS_CIRCLE = HEAD_2D + """\
[[blocks]]
shape = "polygon"
vertices = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.4], [0.4, 0.4], [0.4, 1.0], [0.0, 1.0]]
subtract = [{ shape = "circle", centre = [0.2, 0.2], radius = 0.1 }]
"""


def test_subtract_inline_and_as_tables_are_the_same():
    tables = POLY_MINUS_CIRCLE.replace(
        'subtract = [{ shape = "circle", centre = [0.2, 0.2], radius = 0.1 }]\n',
        '[[blocks.subtract]]\nshape = "circle"\ncentre = [0.2, 0.2]\nradius = 0.1\n')
    a, b = load_case_text(POLY_MINUS_CIRCLE), load_case_text(tables)
    assert a == b
    x = block_sites(a.blocks[0], 2, 0.02)
    assert not np.any(np.linalg.norm(x - np.array([[0.2], [0.2]]), axis=0) < 0.1)
    r = region_volumes(a)["blocks.0"]
    assert r["volume"] == pytest.approx(0.64 - math.pi * 0.01)
    assert r["filled_volume"] == pytest.approx(r["volume"], rel=0.01)
    assert r["particles"] == x.shape[1]
    assert load_case_text(case_to_toml(a)) == a  # the resolved case round-trips


def test_box_minus_region_and_overlap_with_a_shape():
    # fill = "corner": the circle's bounding box's corner lattice is the box's, so that the
    # box's sites in the circle are the circle's own (a fitted offset would shift them)
    text = HEAD_2D + """\
[[blocks]]
shape = "circle"
centre = [0.5, 0.5]
radius = 0.3
fill = "corner"
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
subtract = [{ lower = [0.0, 0.0], upper = [0.2, 0.2] }]
"""
    case = load_case_text(text)
    s = initial_state(case)
    circle = solid_of(case.blocks[0], 2)
    n_circle = block_sites(case.blocks[0], 2, 0.02).shape[1]
    assert s.merged == {"blocks.1": n_circle}  # the box's sites in the circle are left out
    assert s.pos.shape[1] == 50 * 50 - 10 * 10
    assert np.sum(circle.inside(s.pos)) == n_circle  # no site twice
    assert region_volumes(case)["blocks.1"]["particles"] == 50 * 50 - 10 * 10


def test_hydrostatic_start_of_a_shape_uses_its_top():
    case = load_case_text(HEAD_2D + """\
[[blocks]]
shape = "circle"
centre = [1.0, 0.6]
radius = 0.5
pressure = "hydrostatic"
""")
    x = block_sites(case.blocks[0], 2, 0.02)
    s = initial_state(case)
    rho0, g = case.fluid.rho0, 9.81
    top = x[1].max() + 0.01  # the highest site, half a spacing below the free surface
    depth = top - x[1]
    from sphcli.model import derive

    want = derive(case).hydrostatics.density_of(rho0 * g * depth)
    assert np.allclose(s.rho, want, rtol=1e-12)
    assert s.rho.max() > rho0 * 1.0005  # pressurised at the bottom


# --- errors -------------------------------------------------------------------------------

def block_2d(body: str) -> str:
    return HEAD_2D + "[[blocks]]\n" + body


def block_3d(body: str) -> str:
    return HEAD_3D + "[[blocks]]\n" + body


def test_error_polygon_self_intersecting(tmp_path):
    err = error_of(tmp_path, block_2d(
        'shape = "polygon"\nvertices = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]\n'))
    assert str(err).endswith(
        "case.toml:20: blocks.0.vertices: the polygon intersects itself: edge 0 (vertices "
        "0-1) meets edge 2 (vertices 2-3) (allowed: a simple polygon, vertices in order "
        "around it)")


def test_error_polygon_too_few_vertices(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "polygon"\nvertices = [[0.0, 0.0], [1.0, 1.0]]\n'))
    assert str(err).endswith("case.toml:20: blocks.0.vertices: a polygon needs at least 3 "
                             "vertices, got 2 (allowed: >= 3 vertices)")


def test_polygon_closed_by_repeating_its_first_vertex_is_the_same():
    a = solid_of(Region(shape="polygon", vertices=((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))), 2)
    b = solid_of(Region(shape="polygon", vertices=((0.0, 0.0), (1.0, 0.0), (0.0, 1.0),
                                                   (0.0, 0.0))), 2)
    assert np.array_equal(a.vertices, b.vertices) and a.volume == pytest.approx(0.5)


def test_error_polygon_without_area(tmp_path):
    err = error_of(tmp_path, block_2d(
        'shape = "polygon"\nvertices = [[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]]\n'))
    assert err.key == "blocks.0.vertices"


def test_error_mesh_not_closed(tmp_path):
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=1)
    write_mesh(tmp_path / "holey.stl", pts, tri[:-2])  # two triangles off: 4 open edges
    err = error_of(tmp_path, block_3d('shape = "mesh"\nfile = "holey.stl"\n'))
    assert err.key == "blocks.0.file" and err.line == 11
    assert "is not a closed surface: 4 open edges (used by one triangle)" in str(err)
    assert str(err).startswith(f"{tmp_path / 'case.toml'}:11: blocks.0.file: mesh file "
                               f"{tmp_path / 'holey.stl'} is not a closed surface")


def test_error_mesh_missing_and_unreadable(tmp_path):
    err = error_of(tmp_path, block_3d('shape = "mesh"\nfile = "nope.stl"\n'))
    assert str(err) == (f"{tmp_path / 'case.toml'}:11: blocks.0.file: cannot read mesh file "
                        f"{tmp_path / 'nope.stl'}: no such file")
    (tmp_path / "bad.stl").write_text("this is no mesh\n")
    err = error_of(tmp_path, block_3d('shape = "mesh"\nfile = "bad.stl"\n'))
    assert err.key == "blocks.0.file"
    assert f"cannot read mesh file {tmp_path / 'bad.stl'}: " in str(err)


def test_error_mesh_inconsistent_orientation(tmp_path):
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    tri[0] = tri[0][::-1]
    write_mesh(tmp_path / "flip.stl", pts * 0.5, tri)
    err = error_of(tmp_path, block_3d('shape = "mesh"\nfile = "flip.stl"\n'))
    assert "not oriented consistently (3 edges" in str(err)


def test_error_region_outside_domain(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.9, 1.0]\nradius = 0.2\n'))
    assert str(err).endswith(
        "case.toml:20: blocks.0.centre: the circle lies outside the domain: its bounding box "
        "is lower = [1.7, 0.8], upper = [2.1, 1.2] and the domain's lower = [0.0, 0.0], "
        "upper = [2.0, 2.0]")


def test_error_region_fills_no_particle(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.005\n'))
    assert str(err).endswith(
        "case.toml:20: blocks.0.centre: the circle fills no particle: no lattice site "
        "(spacing dx = 0.02 m, from its bounding box's lower corner, at any offset tried) lies "
        "inside it: make it larger or dx smaller")
    err = error_of(tmp_path, block_2d(
        'shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
        'subtract = [{ lower = [0.5, 0.5], upper = [1.5, 1.5] }]\n'))
    assert str(err).endswith("blocks.0.centre: the circle fills no particle: its regions in "
                             "subtract cover all of its sites")


def test_error_radius_not_positive(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.0\n'))
    assert str(err).endswith("case.toml:21: blocks.0.radius: must be > 0 (allowed: > 0)")
    err = error_of(tmp_path, block_3d(
        'shape = "cylinder"\naxis = [[0.5, 0.5, 0.5], [0.5, 0.5, 1.0]]\nradius = -1.0\n'))
    assert err.key == "blocks.0.radius"


def test_error_vector_lengths(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0, 1.0]\n'
                                      'radius = 0.2\n'))
    assert str(err).endswith("case.toml:20: blocks.0.centre: expected 2 components "
                             "(domain.dimension = 2), got 3")
    err = error_of(tmp_path, block_3d('shape = "cylinder"\naxis = [[0.5, 0.5, 0.5]]\n'
                                      'radius = 0.2\n'))
    assert str(err).endswith("blocks.0.axis: expected the axis's two end points [[x, y, z], "
                             "[x, y, z]], got 1 points (allowed: 2 points)")
    pts, tri = icosphere(0.2, (0.5, 0.5, 0.5), levels=1)
    write_mesh(tmp_path / "ball.stl", pts, tri)
    err = error_of(tmp_path, block_3d('shape = "mesh"\nfile = "ball.stl"\nrotate = [0.0, 90.0]\n'))
    assert str(err).endswith("blocks.0.rotate: expected 3 components, got 2 (allowed: a "
                             "3-vector)")


def test_error_keys_of_another_shape_and_dimension(tmp_path):
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
                                      'lower = [0.0, 0.0]\n'))
    assert str(err).endswith("case.toml:22: blocks.0.lower: not used by shape 'circle' (it "
                             "takes centre and radius)")
    err = error_of(tmp_path, block_2d('shape = "sphere"\ncentre = [1.0, 1.0]\nradius = 0.2\n'))
    assert str(err).endswith("case.toml:19: blocks.0.shape: 'sphere' is a 3D shape and the "
                             "domain is 2D (allowed: box, circle, polygon)")
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\n'))
    assert str(err).endswith("blocks.0.radius: missing: shape 'circle' needs centre and radius")
    err = error_of(tmp_path, block_2d('upper = [1.0, 1.0]\n'))
    assert str(err).endswith("blocks.0.lower: missing required key")
    err = error_of(tmp_path, block_2d(
        'shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
        'subtract = [{ shape = "circle", centre = [1.0, 1.0] }]\n'))
    assert str(err).endswith("blocks.0.subtract.0.radius: missing: shape 'circle' needs "
                             "centre and radius")
    err = error_of(tmp_path, block_2d('shape = "circle"\ncentre = [1.0, 1.0]\nradius = 0.2\n'
                                      'velocity_field = "standing_wave"\n'))
    assert err.key == "blocks.0.velocity_field" and "needs shape = \"box\"" in str(err)


def test_cli_refuses_a_bad_mesh_with_exit_2_and_writes_nothing(tmp_path):
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=1)
    write_mesh(tmp_path / "holey.stl", pts, tri[:-1])
    case = write(tmp_path, block_3d('shape = "mesh"\nfile = "holey.stl"\n'))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out)],
                          capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"sphcli: error: {case}:11: blocks.0.file: mesh file {tmp_path / 'holey.stl'} is not a "
        "closed surface: 3 open edges (used by one triangle); fill holes first (e.g. MeshLab, "
        "Blender's 3D print toolbox)"]
    assert not out.exists()


# --- check and run -------------------------------------------------------------------------

def test_check_reports_region_volumes():
    case = load_case_text(POLY_MINUS_CIRCLE)
    r = check_report(case, "case.toml")
    reg = r["regions"]["blocks.0"]
    assert reg["shape"] == "polygon" and reg["subtracted"] == ["circle"]
    text = format_check(r)
    assert (f"  blocks.0 (polygon - circle): volume {reg['volume']:.6g} m^2, filled "
            f"{reg['filled_volume']:.6g} m^2 by {reg['particles']} particles") in text
    assert r["particles"] == reg["particles"]


@pytest.mark.parametrize("body, n_cells", [
    ('shape = "circle"\ncentre = [0.5, 0.5]\nradius = 0.2\n', 128),
    (POLY_MINUS_CIRCLE.split("[[blocks]]\n")[1], 6 + 128),
])
def test_short_run_of_a_shaped_block(tmp_path, body, n_cells):
    import pyvista

    case = write(tmp_path, block_2d(body))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out), "--threads",
           "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode in (0, 1) and "max_steps" in proc.stderr + proc.stdout, proc.stderr
    info = json.loads((out / "run.json").read_text())
    want = block_sites(load_case(case).blocks[0], 2, 0.02).shape[1]
    assert info["particles"] == want
    grid = pyvista.read(out / "geometry" / "block_0.vtu")
    assert grid.n_cells == n_cells
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(60))
    assert again.returncode == 2 and "--overwrite" in again.stderr  # nothing overwritten
    from sphcli.io.runfiles import sphcli_files
    from sphcli.simulation import RUN_FILES

    assert out / "geometry" / "block_0.vtu" in sphcli_files(out, RUN_FILES)  # --overwrite's


@pytest.mark.parametrize("mesh_name, rotate, dxs", [
    ("l", (10.0, 20.0, 30.0), (0.05, 0.13)),
    ("l", None, (0.1, 0.05, 0.25)),  # columns through projected edges and vertices
    ("ball", (5.0, 0.0, 0.0), (0.03, 0.05)),
])
def test_mesh_lattice_fill_matches_the_winding_number_at_every_site(tmp_path, mesh_name,
                                                                    rotate, dxs):
    """The fill counts each column's crossings with the triangles (the winding number in
    full where a column grazes an edge): the same sites as the winding number at each."""
    from sphcli.geometry.mesh import inside_mesh

    if mesh_name == "l":
        pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    else:
        pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=2)
    path = write_mesh(tmp_path / "m.stl", pts, tri)
    solid = solid_of(Region(shape="mesh", file=str(path), rotate=rotate,
                            translate=None if rotate is None else (1.0, 1.0, 1.0)), 3)
    for dx in dxs:
        lo = solid.lower
        counts = np.ceil((solid.upper - lo) / dx - 0.5).astype(np.int64)
        axes = [lo[k] + (np.arange(counts[k]) + 0.5) * dx for k in range(3)]
        x = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
        fast = solid.lattice_inside(lo, counts, dx)
        assert fast.sum() > 100
        assert np.array_equal(fast, inside_mesh(solid.mesh, x))


def test_shape_wholly_inside_an_earlier_block_fills_no_particle():
    from sphcli.state import EmptyBlock

    case = load_case_text(HEAD_2D + """\
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
[[blocks]]
shape = "circle"
centre = [0.5, 0.5]
radius = 0.2
""")
    with pytest.raises(EmptyBlock, match="blocks.1: fills no particle: earlier blocks cover "
                                         "all of it"):
        initial_state(case)


def test_block_surfaces_are_closed_outlines_paraview_reads(tmp_path):
    """geometry/block_N.vtu: triangles enclosing each 3D region (a mesh as placed), the
    subtracted regions as further cells; line segments around each 2D region."""
    import pyvista

    from sphcli.geometry import write_block_surfaces

    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=2)
    path = write_mesh(tmp_path / "ball.stl", pts, tri)
    case = load_case(write(tmp_path, HEAD_3D + f"""\
[[blocks]]
shape = "mesh"
file = "{path.name}"
scale = 0.5
[[blocks]]
lower = [1.0, 1.0, 1.0]
upper = [2.0, 2.0, 1.5]
subtract = [{{ shape = "sphere", centre = [1.5, 1.5, 1.5], radius = 0.2 }}]
[[blocks]]
shape = "cylinder"
axis = [[1.5, 0.5, 0.2], [1.5, 0.5, 0.9]]
radius = 0.3
"""))
    assert write_block_surfaces(tmp_path, case) == [f"geometry/block_{i}.vtu" for i in range(3)]
    volumes = []
    for i in range(3):
        grid = pyvista.read(tmp_path / "geometry" / f"block_{i}.vtu")
        assert set(grid.celltypes) == {5}  # VTK_TRIANGLE
        volumes.append(abs(grid.extract_surface(algorithm="dataset_surface").volume))
    assert volumes[0] == pytest.approx(solid_of(case.blocks[0], 3).volume, rel=1e-9)
    assert volumes[1] == pytest.approx(0.5 + 4 / 3 * math.pi * 0.008, rel=0.01)
    assert volumes[2] == pytest.approx(math.pi * 0.09 * 0.7, rel=0.01)
    case2 = load_case_text(POLY_MINUS_CIRCLE)
    (tmp_path / "2d").mkdir()
    write_block_surfaces(tmp_path / "2d", case2)
    m = meshio.read(tmp_path / "2d" / "geometry" / "block_0.vtu")
    assert [c.type for c in m.cells] == ["line"] and len(m.cells[0].data) == 6 + 128


def test_the_examples_in_the_geometry_docs_load(tmp_path):
    """docs/geometry.md's case-file examples are valid (a small mesh in millimetres stands
    in for the duck)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "geometry.md").read_text()
    examples = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(examples) == 2
    (tmp_path / "geometry").mkdir()
    pts, tri = icosphere(100.0, (0.0, 0.0, 0.0), levels=1)
    write_mesh(tmp_path / "geometry" / "duck.stl", pts, tri)
    c2 = load_case(write(tmp_path, HEAD_2D + examples[0], "a.toml"))
    c3 = load_case(write(tmp_path, HEAD_3D + examples[1], "b.toml"))
    assert [b.shape for b in c2.blocks] == ["circle", "polygon"]
    assert [b.shape for b in c3.blocks] == ["cylinder", "mesh", "box"]
    assert c3.blocks[2].subtract[0].shape == "sphere"
    assert initial_state(c2).pos.shape[1] > 0 and initial_state(c3).pos.shape[1] > 0


def test_box_minus_a_mesh_is_the_box_lattice_less_the_sites_inside_the_mesh(tmp_path):
    from sphcli.geometry.mesh import inside_mesh

    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    path = write_mesh(tmp_path / "l.stl", pts * 0.3 + 0.2, tri)
    case = load_case(write(tmp_path, HEAD_3D + f"""\
[[blocks]]
lower = [0.0, 0.0, 0.0]
upper = [1.0, 1.0, 0.6]
subtract = [{{ shape = "mesh", file = "{path.name}", rotate = [0.0, 0.0, 15.0] }}]
"""))
    b = case.blocks[0]
    box = block_lattice(b.lower, b.upper, 0.05)
    want = box[:, ~inside_mesh(solid_of(b.subtract[0], 3).mesh, box)]
    got = block_sites(b, 3, 0.05)
    assert 0 < got.shape[1] < box.shape[1]
    assert np.array_equal(got, want)
