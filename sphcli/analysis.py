"""Measurements on particle frames, shared by the validation tests and postprocess/.

Particles are points (N, d) with d >= 2 (VTKHDF frames are (N, 3), z = 0 in 2D). The
estimators work on lattice-width bins (dx) so they are independent of the run's size, and
they ignore what is not part of the bulk: detached droplets thrown ahead of the surge, and
one-particle-thick films on a wall.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def surge_front(points: np.ndarray, dx: float, wall_x: float = 0.0, axis: int = 0,
                min_count: int = 2, max_gap: int = 1) -> float:
    """Distance from the wall to the leading edge of the surge along `axis`.

    Particles are binned along `axis` in bins of width dx starting at the wall. Walking away
    from the wall, the fluid body continues while no more than `max_gap` consecutive bins are
    empty; a clump beyond a longer gap is a detached droplet and is ignored. The leading edge
    is the farthest bin of the body holding at least `min_count` particles (so a lone
    particle at the tip or a droplet does not count), plus half a spacing (a particle's share
    of the fluid reaches dx/2 beyond its centre).
    """
    x = np.asarray(points)[:, axis] - wall_x
    x = x[x >= 0.0]
    if x.size == 0:
        return 0.0
    bins = np.floor(x / dx).astype(np.int64)
    counts = np.bincount(bins)
    empty = counts == 0
    end = counts.size  # one past the last bin of the body attached to the wall
    run = 0
    for k in range(counts.size):
        run = run + 1 if empty[k] else 0
        if run > max_gap:
            end = k - run + 1
            break
    body = counts[:end]
    occupied = np.nonzero(body >= min_count)[0]
    if occupied.size == 0:  # fewer than min_count particles in every bin: use the body's tip
        occupied = np.nonzero(body > 0)[0]
    last = occupied[-1]
    return float(x[bins == last].max() + 0.5 * dx)


def column_height(points: np.ndarray, dx: float, wall_x: float = 0.0, axis: int = 0,
                  up: int = 1, width: float | None = None, fill: float = 0.5,
                  min_count: int | None = None, floor: float = 0.0) -> float:
    """Height of the fluid column at the wall, above `floor`.

    Takes the strip of fluid within `width` (default 6 dx) of the wall, bins it in height in
    bins of dx, and follows the bins up from the floor while each holds at least `min_count`
    particles: by default `fill` (half) of what a full bin of a 2D lattice holds, width / dx.
    The height is the top particle of the last full bin plus half a spacing. So a thin film
    of particles creeping up the wall (one or two particles wide) is not taken for the
    column, and neither is a droplet above it. For 3D frames pass a slice of the points (one
    lattice row deep) or set min_count for the strip's cross-section.
    """
    w = 6.0 * dx if width is None else width
    need = max(1, math.ceil(fill * w / dx)) if min_count is None else min_count
    pts = np.asarray(points)
    near = pts[(pts[:, axis] - wall_x >= -0.5 * dx) & (pts[:, axis] - wall_x < w)]
    z = near[:, up] - floor
    z = z[z >= -0.5 * dx]
    if z.size == 0:
        return 0.0
    bins = np.floor(np.maximum(z, 0.0) / dx).astype(np.int64)
    counts = np.bincount(bins)
    thin = np.nonzero(counts < need)[0]
    end = thin[0] if thin.size else counts.size  # first bin that is not full
    if end == 0:
        return 0.0
    return float(z[bins == end - 1].max() + 0.5 * dx)


@dataclass
class DamBreakSeries:
    """Surge front and column height of every frame of a run (SI units)."""

    times: np.ndarray
    front: np.ndarray  # distance of the surge front from the wall (m)
    height: np.ndarray  # column height at the wall (m)
    dx: float


def dam_break_series(frames, dx: float, wall_x: float = 0.0, axis: int = 0,
                     up: int = 1) -> DamBreakSeries:
    """Front and height over a run: `frames` is a VTKHDFRun (sphcli.io.read_vtkhdf) or a run
    directory holding particles.vtkhdf. Over the fluid particles only (a frame's boundary
    particles, e.g. a container's layers, are walls, not water)."""
    if isinstance(frames, (str, Path)):
        from sphcli.io import read_vtkhdf

        frames = read_vtkhdf(Path(frames) / "particles.vtkhdf")
    front, height = [], []
    for k in range(frames.n_frames):
        pts, fields = frames.frame(k)
        if "kind" in fields:
            pts = pts[fields["kind"] == 0]
        front.append(surge_front(pts, dx, wall_x=wall_x, axis=axis))
        height.append(column_height(pts, dx, wall_x=wall_x, axis=axis, up=up))
    return DamBreakSeries(np.asarray(frames.times, dtype=np.float64), np.asarray(front),
                          np.asarray(height), dx)


def run_dx(run_dir) -> float:
    """The particle spacing of a run directory: from run.json, else from its case.toml."""
    from sphcli.io.rundir import Run, RunError

    try:
        return Run(run_dir).dx
    except RunError as e:
        raise FileNotFoundError(str(e)) from None


def read_csv_columns(path) -> dict[str, np.ndarray]:
    """A numeric CSV with '#' comment lines and one header row: column name -> float64
    values (the format of the reference data in sphcli/data/reference/)."""
    from sphcli.io.read import read_csv

    return {name: col.astype(np.float64) for name, col in read_csv(path).items()}
