"""Signed distances to polylines and triangle surfaces (sphcli.geometry.distance) against
brute-force references: the distance to every segment / triangle by numpy, the sign from
the closed shape's inside test (or, for open ones, the side of the nearest feature); and
the loader of open surfaces (sphcli.geometry.mesh.load_surface)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from sphcli.geometry.distance import polyline_distance, prepare_surface, surface_distance
from sphcli.geometry.mesh import MeshError, TriangleMesh, inside_mesh, load_surface
from sphcli.geometry.polygon import inside_polygon
from test_shapes import L_POLYGON, icosphere, prism, write_mesh

RNG_SEED = 20261217


def star(points: int = 5, outer: float = 1.0, inner: float = 0.4) -> np.ndarray:
    """A counter-clockwise star: concave and convex corners."""
    a = np.pi / 2 + np.arange(2 * points) * np.pi / points
    r = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    return np.c_[r * np.cos(a), r * np.sin(a)]


# --- 2D: brute-force reference ---------------------------------------------------------------

def segment_table(x: np.ndarray, v: np.ndarray, closed: bool):
    """Per point and segment: the projection parameter t (unclamped) and the distance to
    the closed segment; shapes (n, segments)."""
    a = v if closed else v[:-1]
    b = np.roll(v, -1, axis=0) if closed else v[1:]
    e = b - a
    r = x.T[:, None, :] - a[None, :, :]
    t = np.einsum("nsk,sk->ns", r, e) / np.einsum("sk,sk->s", e, e)
    foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * e[None]
    dist = np.linalg.norm(x.T[:, None, :] - foot, axis=2)
    return t, dist


def random_points(lo, hi, n, seed=RNG_SEED):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return lo[:, None] + (hi - lo)[:, None] * rng.random((lo.size, n))


CLOSED_POLYGONS = [
    ("ccw L", L_POLYGON, 1.0),
    ("cw L", L_POLYGON[::-1], -1.0),
    ("ccw star", star(), 1.0),
    ("cw star", star()[::-1], -1.0),
]


@pytest.mark.parametrize("name, poly, inside_sign", CLOSED_POLYGONS,
                         ids=[c[0] for c in CLOSED_POLYGONS])
def test_closed_polygon_distance_and_sign(name, poly, inside_sign):
    lo, hi = poly.min(axis=0) - 0.5, poly.max(axis=0) + 0.5
    x = random_points(lo, hi, 4000)
    d, end = polyline_distance(x, poly, closed=True)
    _, dist = segment_table(x, poly, closed=True)
    want = dist.min(axis=1)
    assert np.abs(np.abs(d) - want).max() < 1e-12
    inside = inside_polygon(poly, x)
    sure = want > 1e-9
    # positive on the left of travel: inside for counter-clockwise, outside for clockwise
    assert np.array_equal(d[sure] > 0, (inside[sure] if inside_sign > 0 else ~inside[sure]))
    assert not end.any()


@pytest.mark.parametrize("poly", [L_POLYGON, star()], ids=["L", "star"])
def test_closed_polygon_sign_near_every_corner(poly):
    """Points close to each vertex in every direction: the vertex pseudo-normal decides
    (concave and convex corners alike)."""
    ang = np.linspace(0.0, 2 * np.pi, 64, endpoint=False) + 0.013  # none on an edge
    ring = 1e-3 * np.c_[np.cos(ang), np.sin(ang)]
    x = (poly[:, None, :] + ring[None]).reshape(-1, 2).T
    d, _ = polyline_distance(x, poly, closed=True)
    assert np.array_equal(d > 0, inside_polygon(poly, x))
    _, dist = segment_table(x, poly, closed=True)
    assert np.abs(np.abs(d) - dist.min(axis=1)).max() < 1e-12


def test_points_on_the_polyline_are_at_zero():
    poly = star()
    mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
    x = np.concatenate([poly, mid]).T
    d, _ = polyline_distance(x, poly, closed=True)
    assert np.abs(d).max() < 1e-15
    d, _ = polyline_distance(x[:, :-1], poly, closed=False)  # no closing segment
    assert np.abs(d).max() < 1e-15


# An open zigzag: left and right turns, its ends inside the sampled box.
OPEN_LINE = np.array([[0.0, 0.0], [1.0, 0.5], [1.5, -0.3], [2.2, 0.4], [2.0, 1.2]])


def open_reference(x: np.ndarray, v: np.ndarray):
    """(distance, side, end): side +1/-1 the left / right of travel where the nearest
    feature is a segment's interior (the sign of e x r) or an interior vertex (the outer
    side of the turn there: left where the line turns right), 0 where it is an end vertex;
    end: the nearest point is the first or last vertex."""
    t, dist = segment_table(x, v, closed=False)
    e = v[1:] - v[:-1]
    interior = np.where((t > 0) & (t < 1), dist, np.inf)
    d_vertex = np.linalg.norm(x.T[:, None, :] - v[None], axis=2)  # (n, V)
    d_end = np.minimum(d_vertex[:, 0], d_vertex[:, -1])
    d_inner_vertex = d_vertex[:, 1:-1].min(axis=1)
    best_seg = interior.min(axis=1)
    end = d_end < np.minimum(best_seg, d_inner_vertex)
    side = np.zeros(x.shape[1])
    on_seg = (~end) & (best_seg <= d_inner_vertex)
    k = interior.argmin(axis=1)
    r = x.T - v[k]
    cross = e[k, 0] * r[:, 1] - e[k, 1] * r[:, 0]
    side[on_seg] = np.sign(cross[on_seg])
    on_vertex = (~end) & (d_inner_vertex < best_seg)
    q = d_vertex[:, 1:-1].argmin(axis=1) + 1
    turn = e[q - 1, 0] * e[q, 1] - e[q - 1, 1] * e[q, 0]
    side[on_vertex] = -np.sign(turn[on_vertex])
    return dist.min(axis=1), side, end


@pytest.mark.parametrize("reverse", [False, True], ids=["forward", "reversed"])
def test_open_polyline_distance_side_and_ends(reverse):
    v = OPEN_LINE[::-1] if reverse else OPEN_LINE
    x = random_points([-0.8, -1.0], [3.0, 2.0], 6000)
    d, end = polyline_distance(x, v, closed=False)
    want, side, want_end = open_reference(x, v)
    assert np.abs(np.abs(d) - want).max() < 1e-12
    assert np.array_equal(end, want_end)
    assert 200 < want_end.sum() < 5000  # both kinds sampled
    sure = (side != 0) & (want > 1e-9)
    assert sure.sum() > 1000
    assert np.array_equal(np.sign(d[sure]), side[sure])
    # reversing the direction of travel flips the sign and keeps the ends
    d_back, end_back = polyline_distance(x, v[::-1], closed=False)
    assert np.abs(d_back + d).max() < 1e-12
    assert np.array_equal(end_back, end)


def test_open_two_vertex_segment():
    v = np.array([[0.0, 0.0], [1.0, 0.0]])
    x = np.array([[0.5, 0.5, 0.5, -1.0, 2.0, 1.0],
                  [0.2, -0.3, 0.0, 0.0, 1.0, 0.0]])
    d, end = polyline_distance(x, v, closed=False)
    # on the line beyond an end: the sign is 0 there, taken as +
    np.testing.assert_allclose(d, [0.2, -0.3, 0.0, 1.0, np.sqrt(2.0), 0.0], atol=1e-15)
    assert end.tolist() == [False, False, False, True, True, True]


def test_open_end_vertex_yields_on_a_tie():
    """(1, 1) is 1 from both ends of the U and from its bottom's interior: not beyond an
    end (lattice points meet such ties), the bottom's side (left of travel: +)."""
    u = np.array([[0.0, 1.0], [0.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    d, end = polyline_distance(np.array([[1.0], [1.0]]), u, closed=False)
    assert d.tolist() == [1.0] and end.tolist() == [False]


def test_empty_points():
    d, end = polyline_distance(np.zeros((2, 0)), L_POLYGON, closed=True)
    assert d.shape == (0,) and end.shape == (0,)


@pytest.mark.parametrize("x, v, closed, match", [
    (np.zeros((2, 3)), np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), False,
     r"polyline: segment 1 has zero length \(vertices 1 and 2 coincide\)"),
    (np.zeros((2, 3)), np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), True,
     r"polyline: segment 3 has zero length \(vertices 3 and 0 coincide\)"),
    (np.zeros((2, 3)), np.array([[0.0, 0.0]]), False,
     r"polyline: vertices must be \(V, 2\) with V >= 2, got shape \(1, 2\)"),
    (np.zeros((2, 3)), np.array([[0.0, 0.0], [1.0, 0.0]]), True,
     "polyline: a closed polyline needs at least 3 vertices, got 2"),
    (np.zeros((3, 3)), L_POLYGON, True,
     r"polyline_distance: points must be \(2, n\), got shape \(3, 3\)"),
    (np.zeros((2, 3)), np.array([[0.0, 0.0], [np.nan, 1.0]]), False,
     "polyline: vertices must be finite"),
])
def test_polyline_errors(x, v, closed, match):
    with pytest.raises(ValueError, match=match):
        polyline_distance(x, v, closed)


# --- 3D: brute-force reference ---------------------------------------------------------------

def point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x (n, 3), a, b (m, 3): (n, m) distances to the closed segments."""
    e = b - a
    r = x[:, None, :] - a[None]
    t = np.clip(np.einsum("nmk,mk->nm", r, e) / np.einsum("mk,mk->m", e, e), 0.0, 1.0)
    return np.linalg.norm(r - t[..., None] * e[None], axis=2)


def triangle_distances(x: np.ndarray, p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(n, T): the distance of each point x (3, n) to each triangle: to its plane where the
    foot lies inside it (the three edge tests), else to the nearest of its edges."""
    xs = x.T
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    h = np.einsum("nmk,mk->nm", xs[:, None, :] - a[None], nrm)
    foot = xs[:, None, :] - h[..., None] * nrm[None]
    inside = np.ones(h.shape, dtype=bool)
    for u, w in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("nmk,mk->nm", np.cross(w - u, foot - u[None]), nrm) >= 0.0
    edge = np.minimum(np.minimum(point_segment_distance(xs, a, b),
                                 point_segment_distance(xs, b, c)),
                      point_segment_distance(xs, c, a))
    return np.where(inside, np.abs(h), edge)


def border_segments(p: np.ndarray, tri: np.ndarray):
    """The ends (a, b) of the edges used by one triangle."""
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    u, counts = np.unique(e, axis=0, return_counts=True)
    u = u[counts == 1]
    return p[u[:, 0]], p[u[:, 1]]


def check_closed(x, p, tri, reach):
    """Distances and signs against brute force and the winding-number inside test; NaN
    exactly where the distance exceeds reach. Returns the reference distances."""
    d, border = surface_distance(x, p, tri, reach)
    want = triangle_distances(x, p, tri).min(axis=1)
    near = want <= reach
    clear = np.abs(want - reach) > 1e-12
    assert np.array_equal(np.isnan(d)[clear], ~near[clear])
    assert np.abs(np.abs(d[near]) - want[near]).max() < 1e-12
    outside = ~inside_mesh(TriangleMesh(p, tri, 1.0), x)
    sure = near & (want > 1e-9)
    assert np.array_equal(d[sure] > 0, outside[sure])  # outward normals: + outside
    assert not border.any()
    return want


def test_icosphere_distance_and_sign():
    pts, tri = icosphere(0.5, (0.1, -0.2, 0.3), levels=2)
    x = random_points([-0.6, -0.9, -0.4], [0.8, 0.5, 1.0], 3000)
    want = check_closed(x, pts, tri, 0.2)
    assert 500 < np.sum(want <= 0.2) < 2900  # near points on both sides, far ones NaN


def test_icosphere_inwards_flips_the_sign():
    pts, tri = icosphere(0.5, (0.0, 0.0, 0.0), levels=1)
    x = random_points([-0.7] * 3, [0.7] * 3, 1000)
    d_out, _ = surface_distance(x, pts, tri, 0.3)
    d_in, _ = surface_distance(x, pts, tri[:, ::-1], 0.3)
    near = ~np.isnan(d_out)
    assert near.sum() > 300
    assert np.abs(d_in[near] + d_out[near]).max() < 1e-12


def test_l_prism_distance_and_sign():
    """Non-convex: the concave edge and its end vertices decide the sign near it."""
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    x = random_points([-0.4, -0.4, -0.4], [2.4, 2.4, 1.4], 3000)
    check_closed(x, pts, tri, 0.5)


def test_l_prism_sign_near_every_vertex_and_edge():
    pts, tri = prism(L_POLYGON, 1.0, fan_from=3)
    e = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                          axis=1), axis=0)
    centres = np.concatenate([pts, 0.5 * (pts[e[:, 0]] + pts[e[:, 1]])])
    rng = np.random.default_rng(RNG_SEED)
    u = rng.normal(size=(60, 3))
    u = 1e-3 * u / np.linalg.norm(u, axis=1)[:, None]
    x = (centres[:, None, :] + u[None]).reshape(-1, 3).T
    check_closed(x, pts, tri, 0.01)


def star_prism(height: float = 1.0):
    """The counter-clockwise star extruded over [0, height], caps fanned from their centres:
    closed, outward; sharp edges at the tips (36 degrees), concave ones between them."""
    poly = star()
    m = poly.shape[0]
    pts = np.concatenate([np.c_[poly, np.zeros(m)], np.c_[poly, np.full(m, height)],
                          [[0.0, 0.0, 0.0], [0.0, 0.0, height]]])
    tri = []
    for i in range(m):
        j = (i + 1) % m
        tri += [(i, j, m + j), (i, m + j, m + i), (2 * m + 1, m + i, m + j), (2 * m, j, i)]
    return pts, np.array(tri)


def fanned_pyramid(fan: int = 24):
    """A tall square pyramid (apex 3 above a unit base), one side split into `fan` thin
    triangles meeting at the apex: the angle weights, not the triangle counts, must decide
    the apex's pseudo-normal."""
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    apex = np.array([[0.5, 0.5, 3.0]])
    s = np.linspace(0.0, 1.0, fan + 1)[1:-1]
    side = np.c_[s, np.zeros_like(s), np.zeros_like(s)]  # on the edge 0-1
    pts = np.concatenate([base, apex, side])
    chain = [0] + list(range(5, 5 + side.shape[0])) + [1]
    tri = [(a, b, 4) for a, b in zip(chain[:-1], chain[1:])]  # the fanned side, -y
    tri += [(1, 2, 4), (2, 3, 4), (3, 0, 4)]
    # the base, -z: fanned from vertex 3 over the chain 0 .. 1 and vertex 2
    rim = chain + [2]
    tri += [(3, b, a) for a, b in zip(rim[:-1], rim[1:])]
    return pts, np.array(tri)


@pytest.mark.parametrize("shape", ["star prism", "fanned pyramid"])
def test_sharp_edges_and_tips(shape):
    """Near every vertex and edge midpoint, in all directions: at a 36 degree edge one face
    normal is not enough, at the pyramid's apex triangle counts would tip the vertex normal."""
    pts, tri = star_prism() if shape == "star prism" else fanned_pyramid()
    e = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                          axis=1), axis=0)
    centres = np.concatenate([pts, 0.5 * (pts[e[:, 0]] + pts[e[:, 1]])])
    rng = np.random.default_rng(RNG_SEED)
    u = rng.normal(size=(80, 3))
    u = 1e-2 * u / np.linalg.norm(u, axis=1)[:, None]
    x = (centres[:, None, :] + u[None]).reshape(-1, 3).T
    check_closed(x, pts, tri, 0.05)
    lo, hi = pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3
    check_closed(random_points(lo, hi, 2000), pts, tri, 0.3)


SQUARE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
SQUARE_TRI = np.array([[0, 1, 2], [0, 2, 3]])  # normal +z


def bent(angle_deg: float):
    """The square above, then a second unit square rising from its edge x = 1 (the crease,
    along y) at `angle_deg` to it (90: upright, less: leaning back over it), oriented on
    from the first: the front is the inside of the bend. Returns (points, triangles,
    front(x)) with front the wedge between them."""
    phi = np.radians(angle_deg)
    ux, uz = -np.cos(phi), np.sin(phi)  # the second square's direction from the crease
    pts = np.concatenate([SQUARE, [[1.0 + ux, 0.0, uz], [1.0 + ux, 1.0, uz]]])
    tri = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])

    def front(x):
        return (x[2] > 0.0) & (ux * x[2] - uz * (x[0] - 1.0) > 0.0)

    return pts, tri, front


def check_open(x, p, tri, reach, front):
    """Against brute force: |d|; border where the nearest point lies on a border edge; the
    sign `front(x)` elsewhere. Returns (d, border)."""
    d, border = surface_distance(x, p, tri, reach)
    want = triangle_distances(x, p, tri).min(axis=1)
    near = want <= reach
    assert np.array_equal(np.isnan(d), ~near)
    assert np.abs(np.abs(d[near]) - want[near]).max() < 1e-12
    a, b = border_segments(p, tri)
    to_border = point_segment_distance(x.T, a, b).min(axis=1)
    want_border = near & (to_border <= want + 1e-12)
    assert np.array_equal(border, want_border)
    sure = near & ~want_border & (want > 1e-9)
    assert sure.sum() > 100
    assert np.array_equal(d[sure] > 0, front(x)[sure])
    return d, border


def test_open_flat_square():
    x = random_points([-0.5, -0.5, -0.5], [1.5, 1.5, 0.5], 3000)
    _, border = check_open(x, SQUARE, SQUARE_TRI, 0.4, lambda x: x[2] > 0)
    assert border.sum() > 300
    # over its interior: exactly the height, beyond its rim: the border flag
    d, border = surface_distance(np.array([[0.3, 0.4, 0.25], [0.7, 0.2, -0.1],
                                           [1.2, 0.5, 0.1], [0.5, 0.5, 0.0]]).T,
                                 SQUARE, SQUARE_TRI, 0.4)
    np.testing.assert_allclose(d, [0.25, -0.1, np.hypot(0.2, 0.1), 0.0], atol=1e-15)
    assert border.tolist() == [False, False, True, False]


@pytest.mark.parametrize("angle", [90.0, 30.0])
def test_open_bent_surface_both_sides_of_the_crease(angle):
    pts, tri, front = bent(angle)
    x = random_points([-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 4000)
    check_open(x, pts, tri, 0.4, front)
    # around the crease, away from the rim: the inner (front) and outer (back) sides
    ang = np.linspace(0.0, 2 * np.pi, 72, endpoint=False) + 0.01
    ring = np.stack([1.0 + 0.05 * np.cos(ang), np.full(ang.size, 0.5), 0.05 * np.sin(ang)])
    d, border = surface_distance(ring, pts, tri, 0.1)
    assert np.array_equal(d > 0, front(ring))
    assert front(ring).sum() == round(72 * angle / 360) and not border.any()
    # beyond the crease's ends (y < 0, y > 1): border vertices
    d, border = surface_distance(np.array([[1.02, -0.05, -0.01], [0.98, 1.05, 0.01]]).T,
                                 pts, tri, 0.1)
    assert border.tolist() == [True, True]


def test_open_border_yields_on_a_tie():
    """A U of three squares (inside: the front), the walls listed first: (1, 0.5, 1) is 1
    from the bottom and from both walls' top edges (border edges): not beyond the rim
    (lattice points meet such ties), on the bottom's front side."""
    pts = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0], [0.0, 1.0, 0.0],
                    [0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [2.0, 0.0, 1.0], [2.0, 1.0, 1.0]])
    walls = [[0, 3, 4], [3, 5, 4], [1, 6, 2], [2, 6, 7]]
    bottom = [[0, 1, 2], [0, 2, 3]]
    x = np.array([[1.0], [0.5], [1.0]])
    for tri in (walls + bottom, bottom + walls):
        d, border = surface_distance(x, pts, np.array(tri), 1.5)
        assert d.tolist() == [1.0] and border.tolist() == [False]


def test_small_reach_many_cells():
    """reach 1e-4 over a unit square: 2e8 cells of side reach, more than the cap; the
    cells grow and the answers stay those of brute force."""
    rng = np.random.default_rng(RNG_SEED)
    x = np.concatenate([rng.random((2, 600)), 3e-4 * rng.random((1, 600)) - 1.5e-4])
    d, border = check_open(x, SQUARE, SQUARE_TRI, 1e-4, lambda x: x[2] > 0)
    assert 200 < np.isfinite(d).sum() < 600


def test_point_at_reach_is_kept():
    """Exactly reach from the square, on the grid's far faces: kept (d = +-reach)."""
    x = np.array([[0.5, 0.5, 0.25], [0.5, 0.5, -0.25], [1.25, 0.5, 0.0], [0.5, 0.5, 0.2500001]]).T
    d, border = surface_distance(x, SQUARE, SQUARE_TRI, 0.25)
    assert d[:3].tolist() == [0.25, -0.25, 0.25] and np.isnan(d[3])
    assert border.tolist() == [False, False, True, False]


def test_prepared_surface_answers_as_surface_distance():
    pts, tri, _ = bent(30.0)
    s = prepare_surface(pts, tri)
    assert s.border_edges == 6
    x = random_points([-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 500)
    for reach in (0.1, 0.7):
        d, border = s.distance(x, reach)
        d_once, border_once = surface_distance(x, pts, tri, reach)
        assert np.array_equal(d, d_once, equal_nan=True)
        assert np.array_equal(border, border_once)
    assert np.isnan(s.distance(x, 0.1)[0]).sum() > np.isnan(s.distance(x, 0.7)[0]).sum()


def test_zero_area_triangle_is_left_out():
    """A sliver (0, 4, 1), its vertex 4 on the square's edge 0-1: no NaN, no division by
    zero; distances those of the square, signs by z over its interior."""
    pts = np.concatenate([SQUARE, [[0.5, 0.0, 0.0]]])
    tri = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 1]])
    x = random_points([-0.5, -0.5, -0.5], [1.5, 1.5, 0.5], 1000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0 / 0 for its normal
        d, _ = surface_distance(x, pts, tri, 0.4)
    want = triangle_distances(x, SQUARE, SQUARE_TRI).min(axis=1)
    near = want <= 0.4
    assert np.array_equal(np.isnan(d), ~near)
    assert np.abs(np.abs(d[near]) - want[near]).max() < 1e-12
    over = near & (x[0] > 0) & (x[0] < 1) & (x[1] > 0) & (x[1] < 1)
    assert np.array_equal(d[over] > 0, x[2, over] > 0)


def test_surface_far_and_empty_points():
    pts, tri = icosphere(0.5, (0.0, 0.0, 0.0), levels=1)
    x = np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]).T
    d, border = surface_distance(x, pts, tri, 0.1)
    assert np.isnan(d).all() and not border.any()
    d, border = surface_distance(np.zeros((3, 0)), pts, tri, 0.1)
    assert d.shape == (0,) and border.shape == (0,)


# A third triangle on the square's diagonal edge 0-2: an edge of three triangles.
NONMANIFOLD = (np.concatenate([SQUARE, [[0.5, 0.5, 1.0]]]), np.array([[0, 1, 2], [0, 2, 3],
                                                                      [0, 2, 4]]))
FLIPPED = (SQUARE, np.array([[0, 1, 2], [0, 3, 2]]))


@pytest.mark.parametrize("x, p, tri, reach, match", [
    (np.zeros((3, 2)), *NONMANIFOLD, 0.1,
     r"surface: 1 edges shared by more than two triangles \(not a manifold surface\)"),
    (np.zeros((3, 2)), *FLIPPED, 0.1,
     r"surface: its triangles are not oriented consistently \(1 edges run the same way in "
     r"both triangles sharing them\)"),
    (np.zeros((3, 2)), SQUARE, SQUARE_TRI, 0.0,
     "surface_distance: reach must be finite and > 0, got 0.0"),
    (np.zeros((3, 2)), SQUARE, SQUARE_TRI, np.inf,
     "surface_distance: reach must be finite and > 0, got inf"),
    (np.zeros((3, 2)), SQUARE, np.array([[0, 1, 4]]), 0.1,
     r"surface: triangle indices must lie in \[0, 3\], got \[0, 4\]"),
    (np.zeros((2, 2)), SQUARE, SQUARE_TRI, 0.1,
     r"surface_distance: points must be \(3, n\), got shape \(2, 2\)"),
    (np.zeros((3, 2)), SQUARE[:, :2], SQUARE_TRI, 0.1,
     r"surface: points must be \(P, 3\) and triangles \(T, 3\) with T >= 1, got shapes "
     r"\(4, 2\) and \(2, 3\)"),
])
def test_surface_errors(x, p, tri, reach, match):
    with pytest.raises(ValueError, match=match):
        surface_distance(x, p, tri, reach)


# --- loading open surfaces ------------------------------------------------------------------

def test_load_open_surfaces(tmp_path):
    s = load_surface(write_mesh(tmp_path / "square.stl", SQUARE, SQUARE_TRI))
    assert s.border_edges == 4 and s.triangles.shape == (2, 3)
    a, b, c = s.points[s.triangles[:, 0]], s.points[s.triangles[:, 1]], s.points[s.triangles[:, 2]]
    assert np.all(np.cross(b - a, c - a)[:, 2] > 0)  # +z as written
    s = load_surface(write_mesh(tmp_path / "down.stl", SQUARE, SQUARE_TRI[:, ::-1]))
    a, b, c = s.points[s.triangles[:, 0]], s.points[s.triangles[:, 1]], s.points[s.triangles[:, 2]]
    assert np.all(np.cross(b - a, c - a)[:, 2] < 0)  # -z as written: not flipped
    pts, tri, _ = bent(90.0)
    s = load_surface(write_mesh(tmp_path / "bent.obj", pts, tri), scale=2.0,
                     translate=(1.0, 0.0, 0.0), rotate=(0.0, 0.0, 90.0))
    assert s.border_edges == 6
    # placed: 2 p, turned 90 degrees about z, moved 1 along x; same front side
    x = np.array([[1.0 - 2 * 0.5, 2 * 0.5, 0.3], [1.0 - 2 * 0.5, 2 * 0.5, -0.3]]).T
    d, border = surface_distance(x, s.points, s.triangles, 0.5)
    np.testing.assert_allclose(d, [0.3, -0.3], atol=1e-12)
    pts, tri = icosphere(0.5, (0.0, 0.0, 0.0), levels=1)
    s = load_surface(write_mesh(tmp_path / "ball.stl", pts, tri))
    assert s.border_edges == 0 and s.triangles.shape == (80, 3)


@pytest.mark.parametrize("p, tri, message", [
    (*NONMANIFOLD, "mesh file {} is not a manifold surface: 1 edges shared by more than two "
     "triangles"),
    (*FLIPPED, "mesh file {}: its triangles are not oriented consistently (1 edges run the "
     "same way in both triangles sharing them)"),
])
def test_load_surface_refuses(tmp_path, p, tri, message):
    path = write_mesh(tmp_path / "bad.obj", p, tri)
    with pytest.raises(MeshError) as info:
        load_surface(path)
    assert str(info.value) == message.format(path)


def test_load_surface_errors(tmp_path):
    with pytest.raises(MeshError, match="cannot read mesh file .*missing.stl: no such file"):
        load_surface(tmp_path / "missing.stl")
    path = write_mesh(tmp_path / "square.stl", SQUARE, SQUARE_TRI)
    with pytest.raises(ValueError, match=r"load_surface: scale must be > 0 \(a mirror would "
                       r"swap the surface's sides\), got -1.0"):
        load_surface(path, scale=-1.0)
