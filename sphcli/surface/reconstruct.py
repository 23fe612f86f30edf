"""One frame's free surface from its fluid particles: a triangle mesh in 3D (splashsurf),
a closed polyline in 2D (marching squares through VTK).

Both extract the iso-surface of the same colour field, c(x) = sum_j V_j W(x - x_j) with
V_j = m_j / rho_j the particle's own SPH volume (1 in the bulk of the fluid, 0 outside it)
and W splashsurf's cubic spline of compact support H (the run's kernel support), on a grid
of spacing cube * dx:

- 3D: `pysplashsurf.reconstruction_pipeline` (Löschner et al. 2023), which smooths the mesh
  with its volume-preserving weighted Laplacian. Its particle radius is dx/2 (splashsurf's
  particle volume is (2r)^3 = dx^3: measured, a lattice at spacing dx has density rho0).
  That its field is normalised by the particles' own densities was measured too: a lattice
  at 1.5 dx has densities 0.30 rho0, yet its surface encloses its volume within 0.6 %.
- 2D: the same field on a grid (sphcli.surface.colour2d, numba), contoured by VTK's
  marching squares (pyvista); segments are oriented with the fluid on their left, so the
  shoelace sum over them is the enclosed fluid area.

The defaults (iso 0.6, splashsurf's own; 10 smoothing iterations; cube_size dx/2) are
fractions of the run's dx and H, not of any one case: the volume of a resting lattice block
and the area of a sphere of particles are checked in tests/test_surface.py.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

DEFAULT_ISO = 0.6  # splashsurf's default threshold of the colour field (1 in the bulk)
DEFAULT_SMOOTHING = 10  # iterations of splashsurf's weighted Laplacian mesh smoothing
DEFAULT_CUBE = 0.5  # marching cubes / squares cell, in multiples of dx
RAYON_THREADS_ENV = "RAYON_NUM_THREADS"  # splashsurf's thread pool (Rust's rayon)


class SurfaceParamsError(ValueError):
    """A reconstruction parameter out of its range (the message names it and the range)."""


@dataclass(frozen=True)
class SurfaceParams:
    """What one reconstruction needs, in the run's units (m)."""

    dim: int
    dx: float  # particle spacing
    H: float  # kernel support radius of the colour field
    rho0: float = 1000.0  # rest density (splashsurf's; the iso value is a fraction of it)
    iso: float = DEFAULT_ISO
    smoothing: int = DEFAULT_SMOOTHING
    cube: float = DEFAULT_CUBE  # grid cell / dx
    threads: int = 1

    def __post_init__(self):
        if self.dim not in RECONSTRUCTORS:
            raise SurfaceParamsError(f"dimension {self.dim}: allowed {sorted(RECONSTRUCTORS)}")
        for name in ("dx", "H", "rho0"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SurfaceParamsError(f"{name} = {v}: must be a number > 0")
        if not (np.isfinite(self.iso) and 0.0 < self.iso < 1.0):
            raise SurfaceParamsError(f"iso = {self.iso}: allowed 0 < iso < 1 (the colour "
                                     f"field is 1 in the fluid's bulk; default {DEFAULT_ISO})")
        if not 0 <= self.smoothing <= 1000:
            raise SurfaceParamsError(f"smoothing = {self.smoothing}: allowed 0 to 1000 "
                                     f"iterations (default {DEFAULT_SMOOTHING})")
        if not (np.isfinite(self.cube) and 0.05 <= self.cube <= 2.0):
            raise SurfaceParamsError(f"cube = {self.cube}: allowed 0.05 to 2 (multiples of "
                                     f"dx; default {DEFAULT_CUBE})")
        if self.threads < 1:
            raise SurfaceParamsError(f"threads = {self.threads}: must be >= 1")
        if self.H < self.dx:
            raise SurfaceParamsError(f"H = {self.H} < dx = {self.dx}: the kernel support must "
                                     f"reach the neighbours")


@dataclass(frozen=True)
class SurfaceMesh:
    """points (M, 3) float64 (z = 0 in 2D); cells (K, dim) int64: triangles in 3D, line
    segments in 2D, indices into points."""

    points: np.ndarray
    cells: np.ndarray

    @classmethod
    def empty(cls, dim: int) -> SurfaceMesh:
        return cls(np.zeros((0, 3)), np.zeros((0, dim), dtype=np.int64))

    @property
    def dim(self) -> int:
        return int(self.cells.shape[1])

    def measure(self) -> float:
        """Enclosed volume (3D, outward-oriented triangles) or area (2D, fluid on the left
        of each segment): the divergence theorem over the cells."""
        if len(self.cells) == 0:
            return 0.0
        p = self.points[self.cells]
        if self.dim == 3:
            return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6)
        a, b = p[:, 0], p[:, 1]
        return float(0.5 * (a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]).sum())

    def area(self) -> float:
        """Surface area (3D) or curve length (2D)."""
        if len(self.cells) == 0:
            return 0.0
        p = self.points[self.cells]
        if self.dim == 3:
            return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                                              axis=1).sum())
        return float(np.linalg.norm(p[:, 1] - p[:, 0], axis=1).sum())


def _reconstruct_3d(x: np.ndarray, p: SurfaceParams) -> SurfaceMesh:
    import pysplashsurf

    r = p.dx / 2  # splashsurf's particle volume is (2 r)^3
    os.environ.setdefault(RAYON_THREADS_ENV, str(p.threads))  # read when its pool starts
    # pysplashsurf 0.14 takes smoothing_length and cube_size in multiples of the particle
    # radius here (its docstring says so for this function): measured, a 20^3 lattice
    # block gave 81 896 triangles with cube_size=0.5 and 7.8 M with 0.05 (0.05 r).
    out = pysplashsurf.reconstruction_pipeline(
        np.ascontiguousarray(x, dtype=np.float64), particle_radius=r, rest_density=p.rho0,
        smoothing_length=p.H / 2 / r,  # splashsurf's compact support is twice this
        cube_size=p.cube * p.dx / r, iso_surface_threshold=p.iso,
        multi_threading=p.threads > 1, mesh_smoothing_iters=p.smoothing or None,
        mesh_smoothing_weights=p.smoothing > 0, subdomain_grid=True)
    mesh = (out[0] if isinstance(out, tuple) else out).mesh
    points = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    cells = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
    return SurfaceMesh(points, cells)


def _reconstruct_2d(x: np.ndarray, p: SurfaceParams) -> SurfaceMesh:
    from sphcli.surface.colour2d import colour_grid, contour

    field, origin, h = colour_grid(x[:, :2], p.H, p.cube * p.dx)
    return contour(field, origin, h, p.iso)


RECONSTRUCTORS: dict[int, Callable[[np.ndarray, SurfaceParams], SurfaceMesh]] = {
    2: _reconstruct_2d,
    3: _reconstruct_3d,
}


def reconstruct(points: np.ndarray, params: SurfaceParams) -> SurfaceMesh:
    """The surface of the fluid particles at points ((N, dim) or (N, 3), z ignored in 2D).
    No particle: an empty mesh."""
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] not in (params.dim, 3):
        raise ValueError(f"points must have shape (N, {params.dim}) or (N, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points hold non-finite coordinates")
    if len(x) == 0:
        return SurfaceMesh.empty(params.dim)
    if x.shape[1] == 2:
        x = np.column_stack([x, np.zeros(len(x))])
    return RECONSTRUCTORS[params.dim](x, params)
