"""Signed distances to polylines and triangle surfaces (sphcli.geometry.distance) against
brute-force references: the distance to every segment / triangle by numpy, the sign from
the closed shape's inside test (or, for open ones, the side of the nearest feature)."""
from __future__ import annotations

import numpy as np
import pytest

from sphcli.geometry.distance import polyline_distance
from sphcli.geometry.polygon import inside_polygon
from test_shapes import L_POLYGON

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
