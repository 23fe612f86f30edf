"""Kernel interpolation at points: probes (fields at a point) and gauges (water height
along a vertical), used during a run ([[probes]] in the case file, written to probes.csv)
and by postprocess/probe.py on a run's frames.

- A field at a point x: the Shepard-normalised SPH interpolant
  A(x) = sum_j V_j A_j W(x - x_j) / sum_j V_j W(x - x_j), V_j = m / rho_j, over the fluid
  particles. A point where the colour c(x) = sum_j (m / rho0) W(x - x_j) is below 0.1 has
  no fluid within reach and reads NaN.
- Water height at a gauge: walking up the vertical from the bottom, the first elevation
  where c falls below 0.5 (spray above the surface is not counted; DualSPHysics' GaugeSwl).

A frame is a sphcli.io.rundir.Frame: `points` (N, 3) and `fields` (name -> (N,) or (N, 3)).
The kinds of probe ([[probes]] kind = ...) are the entries of PROBE_KINDS.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numba as nb
import numpy as np

from sphcli.io.diagnostics import cut_lines
from sphcli.io.rundir import Frame
from sphcli.kernels import get_kernel

FIELDS = ("pressure", "velocity", "density")
MIN_FILL = 0.1  # colour below which a point has no fluid within reach (NaN)
SURFACE = 0.5  # colour at the free surface
GAUGE_STEP = 1.0 / 8.0  # gauge samples per dx
PAIRS_PER_CHUNK = 1 << 22  # target x particle distances held at once


class Interpolator:
    """Kernel sums sum_j w_j W(|x - x_j|) of one kernel at one support radius H."""

    def __init__(self, kernel_name: str, dim: int, H: float):
        kernel = get_kernel(kernel_name)
        self.H = float(H)
        self.dim = dim
        self.norm = kernel.norm(dim, H)
        self._f = _vectorised(kernel.f)

    def W(self, r: np.ndarray) -> np.ndarray:
        return self.norm * self._f(np.asarray(r, dtype=np.float64) / self.H)

    def sums(self, targets: np.ndarray, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """(T, k) sums at targets (T, 3) over points (N, 3) with weights (N, k)."""
        targets = np.asarray(targets, dtype=np.float64)
        out = np.zeros((targets.shape[0], weights.shape[1]))
        if targets.shape[0] == 0 or points.shape[0] == 0:
            return out
        # Targets in chunks (gauge samples come in order along a line, so a chunk covers a
        # short stretch); each chunk sees only the particles inside its box widened by H.
        step = max(1, min(targets.shape[0], PAIRS_PER_CHUNK // max(points.shape[0], 1)))
        step = max(step, 64)
        for a in range(0, targets.shape[0], step):
            t = targets[a:a + step]
            lo, hi = t.min(axis=0) - self.H, t.max(axis=0) + self.H
            near = np.all((points >= lo) & (points <= hi), axis=1)
            p, w = points[near], weights[near]
            if p.shape[0] == 0:
                continue
            r = np.sqrt(((t[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))
            i, j = np.nonzero(r < self.H)
            np.add.at(out, a + i, self.W(r[i, j])[:, None] * w[j])
        return out


def _vectorised(f):
    """A numpy ufunc of one of sphcli.kernels' scalar shape functions f(q)."""

    @nb.vectorize(["float64(float64)"])
    def g(q):
        return f(q)

    return g


def colour(interp: Interpolator, frame: Frame, targets: np.ndarray, mass: float,
           rho0: float) -> np.ndarray:
    """c(x) = sum_j (m / rho0) W(x - x_j) over the frame's particles: 1 in the bulk."""
    w = np.full((frame.points.shape[0], 1), mass / rho0)
    return interp.sums(targets, frame.points, w)[:, 0]


def shepard(interp: Interpolator, targets: np.ndarray, points: np.ndarray,
            values: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Shepard-normalised interpolant sum_j w_j A_j W / sum_j w_j W at targets of the values
    A (N, k) with weights w (N,) (1 if None): the one kernel interpolation of sphcli (probes,
    postprocess/probe.py, the validation's pressure gauges). Returns ((T, k) values, NaN
    where no particle is within reach, and the (T,) denominators)."""
    values = np.asarray(values, dtype=np.float64)
    w = (np.ones(points.shape[0]) if weights is None
         else np.asarray(weights, dtype=np.float64))
    s = interp.sums(targets, points, np.hstack([w[:, None], w[:, None] * values]))
    with np.errstate(invalid="ignore", divide="ignore"):
        return s[:, 1:] / s[:, :1], s[:, 0]


def interpolate(interp: Interpolator, frame: Frame, targets: np.ndarray, fields, mass: float,
                rho0: float) -> dict[str, np.ndarray]:
    """Shepard-normalised interpolants of the fields at targets, weighted by the particle
    volumes V_j = m / rho_j; (T,) or (T, 3) each, NaN where the colour is below MIN_FILL."""
    vol = mass / np.asarray(frame.fields["density"], dtype=np.float64)
    arrays = [np.asarray(frame.fields[name], dtype=np.float64) for name in fields]
    cols = [a if a.ndim == 2 else a[:, None] for a in arrays]
    values = np.hstack(cols) if cols else np.zeros((frame.points.shape[0], 0))
    v, _ = shepard(interp, targets, frame.points, values, vol)
    c = colour(interp, frame, targets, mass, rho0)
    v[c < MIN_FILL] = np.nan
    out, k = {}, 0
    for name, a in zip(fields, arrays):
        width = 3 if a.ndim == 2 else 1
        out[name] = v[:, k:k + width] if width == 3 else v[:, k]
        k += width
    return out


def surface_height(interp: Interpolator, frame: Frame, where: np.ndarray, up: int,
                   bottom: float, top: float, ds: float, mass: float, rho0: float) -> float:
    """Elevation along axis `up` at the horizontal position `where` (3 components; the up
    component ignored) where the colour first falls below SURFACE, walking up from bottom."""
    z = np.arange(bottom, top + ds, ds)
    targets = np.repeat(np.asarray(where, dtype=np.float64)[None], z.size, axis=0)
    targets[:, up] = z
    c = colour(interp, frame, targets, mass, rho0)
    start = int(np.searchsorted(z, bottom + 0.5 * interp.H, side="left"))
    # Below the first particle row (and inside walls without particles) c < 0.5: start
    # the walk at the first sample where the water (or a floor of wall particles) is.
    wet = np.nonzero(c[: start + 1] >= SURFACE)[0]
    if wet.size == 0:
        return float(bottom)
    i0 = int(wet[0])
    below = np.nonzero(c[i0:] < SURFACE)[0]
    if below.size == 0:
        return float(z[-1])
    i = i0 + int(below[0])  # c[i - 1] >= 0.5 > c[i]
    f = (c[i - 1] - SURFACE) / (c[i - 1] - c[i])
    return float(z[i - 1] + f * (z[i] - z[i - 1]))




class PointProbe:
    """kind = "point": the probe's fields at its position, over the fluid particles."""

    @staticmethod
    def columns(probe, dim: int) -> list[str]:
        out = []
        for f in probe.fields:
            if f == "velocity":
                out += [f"{probe.name}.velocity_{c}" for c in "xyz"[:dim]]
            else:
                out.append(f"{probe.name}.{f}")
        return out

    @staticmethod
    def values(sampler: ProbeSampler, probe, where: np.ndarray, fluid: Frame,
               whole: Frame) -> list[float]:
        vals = interpolate(sampler.interp, fluid, where[None], list(probe.fields), sampler.mass,
                           sampler.rho0)
        out = []
        for f in probe.fields:
            a = np.atleast_1d(vals[f][0])
            out += [float(x) for x in (a[:sampler.dim] if f == "velocity" else a[:1])]
        return out


class GaugeProbe:
    """kind = "gauge": the water height along the vertical through its position, over
    every particle (a floor of wall particles is not a dry gap under the water)."""

    @staticmethod
    def columns(probe, dim: int) -> list[str]:
        return [f"{probe.name}.height"]

    @staticmethod
    def values(sampler: ProbeSampler, probe, where: np.ndarray, fluid: Frame,
               whole: Frame) -> list[float]:
        return [surface_height(sampler.interp, whole, where, sampler.up, sampler.bottom,
                               sampler.top, GAUGE_STEP * sampler.dx, sampler.mass,
                               sampler.rho0)]


# [[probes]] kind -> its columns in probes.csv and its values at a sample.
PROBE_KINDS = {"point": PointProbe, "gauge": GaugeProbe}


class ProbeSampler:
    """The case's [[probes]], sampled into run_dir/probes.csv (a row per sample, flushed)."""

    def __init__(self, case, model, run_dir: Path, keep: int | None = None):
        """keep: append after the first `keep` rows of an existing probes.csv (a resumed
        run; the later rows go)."""
        self.probes = case.probes
        self.dim = model.dim
        self.up = model.dim - 1
        self.mass = model.mass
        self.rho0 = model.rho0
        self.dx = model.dx
        self.bottom = case.domain.lower[self.up]
        self.top = case.domain.upper[self.up]
        self.interp = Interpolator(case.particles.density_kernel or case.particles.kernel,
                                   model.dim, model.H)
        self.columns = ["time", "step"]
        for p in self.probes:
            self.columns += PROBE_KINDS[p.kind].columns(p, self.dim)
        path = Path(run_dir) / "probes.csv"
        if keep is not None:
            cut_lines(path, keep + 1, ",".join(self.columns))
        self._fh = open(path, "w" if keep is None else "a", newline="")
        self._w = csv.writer(self._fh, lineterminator="\n")
        if keep is None:
            self._w.writerow(self.columns)
        self._fh.flush()

    def sample(self, t: float, step: int, pos, vel, rho, p, kind) -> None:
        """One row: each probe's values at time t."""
        is_fluid = kind == 0
        pts = np.zeros((int(is_fluid.sum()), 3))
        pts[:, :self.dim] = pos[:, is_fluid].T
        v = np.zeros_like(pts)
        v[:, :self.dim] = vel[:, is_fluid].T
        fluid = Frame(t, pts, {"velocity": v, "density": rho[is_fluid], "pressure": p[is_fluid]})
        every = np.zeros((pos.shape[1], 3))
        every[:, :self.dim] = pos.T
        whole = Frame(t, every, {})
        row = [repr(float(t)), str(step)]
        for pr in self.probes:
            where = np.zeros(3)
            where[:self.dim] = pr.position
            row += [repr(x) for x in PROBE_KINDS[pr.kind].values(self, pr, where, fluid, whole)]
        self._w.writerow(row)
        try:
            self._fh.flush()
        except OSError as e:
            from sphcli.io.atomic import output_error

            raise output_error(e, self._fh.name, "sample not written") from e

    def close(self) -> None:
        if not self._fh.closed:
            try:
                self._fh.close()
            except OSError as e:
                from sphcli.io.atomic import output_error

                raise output_error(e, self._fh.name, "last sample not written") from e
