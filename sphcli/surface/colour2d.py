"""The 2D colour field on a grid and its iso-line (marching squares, VTK through pyvista).

c(x) = sum_j V_j W(|x - x_j|) with V_j = 1 / sum_k W(|x_j - x_k|) (m_j / rho_j, the particle's
own SPH volume, as splashsurf does in 3D) and W splashsurf's cubic spline of compact support
H: 1 in the bulk, falling to 0 over about H across the free surface.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

SIGMA_2D = 40.0 / (7.0 * math.pi)  # cubic spline, support R: W = SIGMA_2D / R^2 * f(r / R)


@nb.njit(cache=True, inline="always")
def _w(q):
    if q < 0.5:
        return 1.0 - 6.0 * q * q + 6.0 * q * q * q
    if q < 1.0:
        return 2.0 * (1.0 - q) ** 3
    return 0.0


@nb.njit(cache=True)
def _volumes(x, R, origin, nx, ny):
    """1 / sum_k W(|x_j - x_k|) for each particle (k = j included), by a cell list of
    cells R wide from origin."""
    n = x.shape[0]
    cell = np.empty(n, dtype=np.int64)
    for p in range(n):
        cell[p] = (int((x[p, 0] - origin[0]) / R) * ny + int((x[p, 1] - origin[1]) / R))
    order = np.argsort(cell)
    start = np.full(nx * ny + 1, -1, dtype=np.int64)
    start[nx * ny] = n
    for k in range(n - 1, -1, -1):
        start[cell[order[k]]] = k
    for c in range(nx * ny - 1, -1, -1):  # empty cells start where the next one does
        if start[c] < 0:
            start[c] = start[c + 1]
    vol = np.empty(n)
    norm = SIGMA_2D / (R * R)
    for p in range(n):
        ci = int((x[p, 0] - origin[0]) / R)
        cj = int((x[p, 1] - origin[1]) / R)
        s = 0.0
        for i in range(max(ci - 1, 0), min(ci + 2, nx)):
            for j in range(max(cj - 1, 0), min(cj + 2, ny)):
                c = i * ny + j
                for k in range(start[c], start[c + 1]):
                    q = order[k]
                    dx = x[q, 0] - x[p, 0]
                    dy = x[q, 1] - x[p, 1]
                    s += _w(math.sqrt(dx * dx + dy * dy) / R)
        vol[p] = 1.0 / (norm * s)
    return vol


@nb.njit(cache=True)
def _splat(x, vol, R, origin, h, nx, ny):
    """field[i, j] at origin + (i h, j h): sum over particles p of vol[p] W(r), W of
    support R."""
    field = np.zeros((nx, ny))
    norm = SIGMA_2D / (R * R)
    reach = int(math.ceil(R / h))
    for p in range(x.shape[0]):
        fx = (x[p, 0] - origin[0]) / h
        fy = (x[p, 1] - origin[1]) / h
        i0 = max(int(math.floor(fx)) - reach, 0)
        i1 = min(int(math.floor(fx)) + reach + 1, nx - 1)
        j0 = max(int(math.floor(fy)) - reach, 0)
        j1 = min(int(math.floor(fy)) + reach + 1, ny - 1)
        for i in range(i0, i1 + 1):
            dx = origin[0] + i * h - x[p, 0]
            for j in range(j0, j1 + 1):
                dy = origin[1] + j * h - x[p, 1]
                field[i, j] += vol[p] * norm * _w(math.sqrt(dx * dx + dy * dy) / R)
    return field


def colour_grid(x: np.ndarray, H: float, h: float):
    """The field of the particles x (N, 2) on a grid of spacing h that holds every point
    where it is non-zero, with one cell to spare: (field (nx, ny), origin (2,), h)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    pad = H + h
    lo = x.min(axis=0) - pad
    hi = x.max(axis=0) + pad
    cx, cy = (np.floor((hi - lo) / H).astype(np.int64) + 1).tolist()
    vol = _volumes(x, H, lo, cx, cy)
    nx, ny = (np.ceil((hi - lo) / h).astype(np.int64) + 1).tolist()
    return _splat(x, vol, H, lo, h, nx, ny), lo, h


def _sample(field, origin, h, pts):
    """Bilinear interpolation of field at pts (M, 2)."""
    f = (pts - origin) / h
    i = np.clip(np.floor(f[:, 0]).astype(np.int64), 0, field.shape[0] - 2)
    j = np.clip(np.floor(f[:, 1]).astype(np.int64), 0, field.shape[1] - 2)
    u, v = f[:, 0] - i, f[:, 1] - j
    return ((1 - u) * (1 - v) * field[i, j] + u * (1 - v) * field[i + 1, j]
            + (1 - u) * v * field[i, j + 1] + u * v * field[i + 1, j + 1])


def contour(field: np.ndarray, origin: np.ndarray, h: float, iso: float):
    """The iso-line of field as a SurfaceMesh of segments, each with the fluid (field > iso)
    on its left: counter-clockwise around fluid, clockwise around a bubble."""
    from sphcli.surface.reconstruct import SurfaceMesh

    pv = require_pyvista()
    nx, ny = field.shape
    grid = pv.ImageData(dimensions=(nx, ny, 1), spacing=(h, h, 1.0),
                        origin=(float(origin[0]), float(origin[1]), 0.0))
    grid.point_data["c"] = field.ravel(order="F")  # VTK: x varies fastest
    lines = grid.contour(isosurfaces=[iso], scalars="c")
    if lines.n_points == 0:
        return SurfaceMesh.empty(2)
    points = np.asarray(lines.points, dtype=np.float64).copy()
    points[:, 2] = 0.0
    segs = []
    conn = np.asarray(lines.lines)
    k = 0
    while k < len(conn):  # [n, id_0 .. id_n-1, n, ...]: polylines split into segments
        n = int(conn[k])
        ids = conn[k + 1:k + 1 + n]
        segs.extend(zip(ids[:-1], ids[1:]))
        k += n + 1
    cells = np.asarray(segs, dtype=np.int64).reshape(-1, 2)
    a, b = points[cells[:, 0], :2], points[cells[:, 1], :2]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    keep = length > 0
    cells, a, d, length = cells[keep], a[keep], d[keep], length[keep]
    left = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    mid = a + 0.5 * d
    flip = _sample(field, origin, h, mid + 0.25 * h * left) < _sample(
        field, origin, h, mid - 0.25 * h * left)
    cells[flip] = cells[flip][:, ::-1]
    return SurfaceMesh(points, cells)


def require_pyvista():
    """pyvista, or an ImportError that says how to install it (2D surfaces need it)."""
    try:
        import pyvista
    except ImportError as e:
        raise ImportError("2D surfaces are contoured by VTK through pyvista, which is not "
                          "installed: pip install 'sphcli[post]' (or pyvista)") from e
    return pyvista
