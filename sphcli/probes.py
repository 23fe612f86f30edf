"""Kernel interpolation at points: probes (fields at a point) and gauges (water height
along a vertical), used during a run ([[probes]] in the case file, written to probes.csv)
and by postprocess/probe.py on a run's frames.

- A field at a point x: the Shepard-normalised SPH interpolant
  A(x) = sum_j V_j A_j W(x - x_j) / sum_j V_j W(x - x_j), V_j = m / rho_j, over the fluid
  particles. A point where the colour c(x) = sum_j (m / rho0) W(x - x_j) is below 0.1 has
  no fluid within reach and reads NaN.
- Water height at a gauge: walking up the whole vertical from the domain's bottom, the
  first sample where c reaches 0.5 is the bottom (the lowest water, or a floor of wall
  particles); the height is the first elevation above it where c falls below 0.5 (spray
  above the surface is not counted; DualSPHysics' GaugeSwl). A vertical with no such sample
  is dry: the gauge reads its `dry` value (the container's floor in a run) and the run warns.
- Pressure on a wall at a sensor: the mean of the pressure interpolant over sample points
  covering the transducer's face (a segment in 2D, a disc in 3D, spaced dx/4 at most) half a
  particle spacing into the fluid; a sample with no fluid within reach reads 0 (a dry
  transducer reads ambient pressure), never NaN.

A frame is a sphcli.io.rundir.Frame: `points` (N, 3) and `fields` (name -> (N,) or (N, 3)).
The kinds of probe ([[probes]] kind = ...) are the entries of PROBE_KINDS.
"""
from __future__ import annotations

import csv
import logging
from pathlib import Path

import numba as nb
import numpy as np

from sphcli.containers import container_box
from sphcli.io.diagnostics import cut_lines
from sphcli.io.rundir import Frame
from sphcli.kernels import get_kernel

FIELDS = ("pressure", "velocity", "density")
MIN_FILL = 0.1  # colour below which a point has no fluid within reach (NaN)
SURFACE = 0.5  # colour at the free surface
GAUGE_STEP = 1.0 / 8.0  # gauge samples per dx
PAIRS_PER_CHUNK = 1 << 22  # target x particle distances held at once

log = logging.getLogger(__name__)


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
                   bottom: float, top: float, ds: float, mass: float, rho0: float,
                   dry: float = np.nan) -> float:
    """Elevation along axis `up` at the horizontal position `where` (3 components; the up
    component ignored) where the colour first falls below SURFACE, walking up from the
    first sample between bottom and top where it reaches SURFACE (the lowest water or wall
    particles; below it, walls without particles or the domain below a tank's floor). A
    vertical without such a sample is dry: `dry` (default NaN)."""
    z = np.arange(bottom, top + ds, ds)
    targets = np.repeat(np.asarray(where, dtype=np.float64)[None], z.size, axis=0)
    targets[:, up] = z
    c = colour(interp, frame, targets, mass, rho0)
    wet = np.nonzero(c >= SURFACE)[0]
    if wet.size == 0:
        return float(dry)
    i0 = int(wet[0])
    below = np.nonzero(c[i0:] < SURFACE)[0]
    if below.size == 0:
        return float(z[-1])
    i = i0 + int(below[0])  # c[i - 1] >= 0.5 > c[i]
    f = (c[i - 1] - SURFACE) / (c[i - 1] - c[i])
    return float(z[i - 1] + f * (z[i] - z[i - 1]))


# --- wall-pressure sensors ----------------------------------------------------------------
SENSOR_OFFSET = 0.5  # sample points this many dx into the fluid from the wall
SENSOR_SPACING = 0.25  # at most this many dx between sample points over the face


class ProbeKeyError(ValueError):
    """A probe's kind-specific key is wrong (a sensor's geometry cannot be resolved, a key
    its kind does not take); `key` is the probe's key at fault, `allowed` what may be."""

    def __init__(self, key: str, message: str, allowed: str | None = None):
        self.key = key
        self.allowed = allowed
        super().__init__(message)


def wall_faces(case) -> list[tuple[str, np.ndarray, float, bool, np.ndarray, bool]]:
    """Every wall face the fluid can touch at t = 0: (owner, unit normal into the fluid,
    d with n . x = d on the face, whether the owner moves, the owner's planes (P, dim + 1)
    as stored (inside: n . x >= d), container or not). The [container] box (without its
    periodic axes' faces) and the [[bodies]]; walls of boundary blocks are not faces."""
    from sphcli.bodies import body_polytope
    from sphcli.bodies.geometry import box
    from sphcli.bodies.motion import MOTIONS

    dim = case.domain.dimension
    periodic = case.domain.periodic or (False,) * dim
    out = []
    c = case.container
    if c.enabled:
        planes = box(*container_box(case)).planes
        for row in planes:
            axis = int(np.argmax(np.abs(row[:dim])))
            if not periodic[axis]:
                out.append(("container", row[:dim].copy(), float(row[dim]), False, planes, True))
    for b in case.bodies:
        planes = body_polytope(b, dim).planes
        moves = MOTIONS[b.motion.kind].moves
        sign = 1.0 if b.role == "container" else -1.0
        for row in planes:
            out.append((b.name, sign * row[:dim], sign * float(row[dim]), moves, planes,
                        b.role == "container"))
    return out


def sensor_geometry(case, probe) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's centre on the wall and unit normal into the fluid (dim,) each: the
    probe's `normal` (position as given), or the normal of the nearest wall face
    (wall_faces) whose plane lies within one kernel support H of position and that holds
    its projection, position moved onto it. ProbeKeyError when none is, or it moves."""
    dim = case.domain.dimension
    x = np.asarray(probe.position, dtype=np.float64)
    if probe.normal is not None:
        n = np.asarray(probe.normal, dtype=np.float64)
        size = float(np.linalg.norm(n))
        if not size > 0.0 or not np.isfinite(size):
            raise ProbeKeyError("normal", "must be a non-zero vector")
        return x, n / size
    H = case.particles.h_over_dx * case.particles.dx
    best = None
    for owner, n, d, moves, planes, _container in wall_faces(case):
        s = float(n @ x - d)  # distance from the face, > 0 on the fluid side
        if abs(s) > H:
            continue
        y = x - s * n
        signed = planes[:, :dim] @ y - planes[:, dim]
        tol = 1e-9 * max(1.0, float(np.abs(y).max()))
        if not np.all(signed >= -tol):  # the projection is off the (convex) face
            continue
        if best is None or abs(s) < best[0]:
            best = (abs(s), owner, n, y, moves)
    if best is None:
        raise ProbeKeyError("position", f"no container or body face within H = {H:g} m "
                          f"(h_over_dx dx) of it: put the sensor on a wall, or give its "
                          f"normal (walls of boundary blocks need one)")
    _, owner, n, y, moves = best
    if moves:
        raise ProbeKeyError("position", f"the nearest wall is body {owner!r}, which moves: a "
                          f"sensor stays where it is (give its normal to place it anyway)")
    return y, n


def sensor_points(centre, normal, diameter: float, dx: float) -> np.ndarray:
    """Sample points (S, 3) covering the transducer's face, a segment (2D) or a disc (3D)
    of the diameter centred at `centre`, normal to `normal`, SENSOR_OFFSET dx into the
    fluid: cell centres of a grid of step at most SENSOR_SPACING dx (within the disc in 3D;
    the centre alone when the face is smaller than a cell), equal weights."""
    c = np.asarray(centre, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    dim = c.size
    m = max(1, int(np.ceil(diameter / (SENSOR_SPACING * dx) - 1e-9)))
    u = (np.arange(m) + 0.5) / m * diameter - 0.5 * diameter
    base = c + SENSOR_OFFSET * dx * n
    if dim == 2:
        t = np.array([-n[1], n[0]])
        pts = base[None] + u[:, None] * t[None]
    else:
        e = np.eye(3)[int(np.argmin(np.abs(n)))]
        t1 = np.cross(n, e)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        a, b = np.meshgrid(u, u, indexing="ij")
        inside = a ** 2 + b ** 2 <= (0.5 * diameter) ** 2 * (1 + 1e-12)
        a, b = a[inside], b[inside]
        if a.size == 0:
            a, b = np.zeros(1), np.zeros(1)
        pts = base[None] + a[:, None] * t1[None] + b[:, None] * t2[None]
    out = np.zeros((pts.shape[0], 3))
    out[:, :dim] = pts
    return out


def sensor_pressure(interp: Interpolator, fluid: Frame, points: np.ndarray, mass: float,
                    rho0: float) -> float:
    """The transducer's reading: the mean of the pressure interpolant over its sample
    points, a point with no fluid within reach (colour below MIN_FILL) reading 0."""
    p = interpolate(interp, fluid, points, ["pressure"], mass, rho0)["pressure"]
    return float(np.mean(np.where(np.isnan(p), 0.0, p)))


# --- moving averages --------------------------------------------------------------------
def trailing_mean(times: np.ndarray, values: np.ndarray, window: float) -> np.ndarray:
    """At each sample time t_i, the mean of the values (T,) or (T, k) with times in
    (t_i - window, t_i] (a relative tolerance of 1e-9 of the window on its open end, so that
    samples every window / n hold n each): the probes' `average` column."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    start = np.searchsorted(times, times - window * (1.0 - 1e-9), side="right")
    csum = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)])
    count = np.arange(1, times.size + 1) - start
    shape = (-1,) + (1,) * (values.ndim - 1)
    return (csum[1:] - csum[start]) / count.reshape(shape)


class _Window:
    """The samples of one probe within its averaging window: their mean each time one is
    added (the same mean as trailing_mean over the whole series)."""

    def __init__(self, window: float):
        self.window = window
        self.times: list[float] = []
        self.rows: list[list[float]] = []

    def add(self, t: float, row: list[float]) -> list[float]:
        self.times.append(t)
        self.rows.append(row)
        cut = t - self.window * (1.0 - 1e-9)
        k = 0
        while k < len(self.times) and self.times[k] <= cut:
            k += 1
        del self.times[:k], self.rows[:k]
        return [float(v) for v in np.mean(np.asarray(self.rows, dtype=np.float64), axis=0)]


class PointProbe:
    """kind = "point": the probe's fields at its position, over the fluid particles."""

    KEYS = ("fields",)  # the kind's own optional keys (others must stay unset)

    @staticmethod
    def check(case, probe) -> None:
        if not probe.fields:
            raise ProbeKeyError("fields", "a point probe needs at least one field")

    @staticmethod
    def prepare(sampler: ProbeSampler, case, probe) -> None:
        return None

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
    def values(sampler: ProbeSampler, probe, prep, where: np.ndarray, t: float, fluid: Frame,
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
    every particle (a floor of wall particles is not a dry gap under the water). A dry
    vertical reads the container's floor, logged once; without a [container] floor below
    it (a tank of [[bodies]], a gauge outside the tank) NaN, with a warning, once."""

    KEYS = ()

    @staticmethod
    def columns(probe, dim: int) -> list[str]:
        return [f"{probe.name}.height"]

    @staticmethod
    def check(case, probe) -> None:
        return None

    @staticmethod
    def prepare(sampler: ProbeSampler, case, probe) -> dict:
        up = sampler.up
        c = case.container
        periodic = case.domain.periodic or (False,) * case.domain.dimension
        floor = np.nan
        if c.enabled and not periodic[up]:
            floor = float(container_box(case)[0][up])
        return {"dry": floor, "warned": False}

    @staticmethod
    def values(sampler: ProbeSampler, probe, prep, where: np.ndarray, t: float, fluid: Frame,
               whole: Frame) -> list[float]:
        h = surface_height(sampler.interp, whole, where, sampler.up, sampler.bottom,
                           sampler.top, GAUGE_STEP * sampler.dx, sampler.mass, sampler.rho0,
                           dry=np.inf)
        if h == np.inf:
            h = prep["dry"]
            if not prep["warned"]:
                prep["warned"] = True
                at = ", ".join(f"{x:g}" for i, x in enumerate(probe.position) if i != sampler.up)
                what = f"probe {probe.name}: no water on the vertical through {at} at t = {t:g} s"
                if np.isfinite(h):  # a dry floor: depth 0, a reading
                    log.info(f"{what}: while dry, the gauge reads the container's floor, "
                             f"{h:g} m (said once)")
                else:
                    log.warning(f"{what}, and no [container] floor below it: the gauge reads "
                                f"NaN while dry (said once)")
        return [h]


class SensorProbe:
    """kind = "sensor": the pressure a transducer of the given diameter on a wall reads,
    the mean of the fluid's pressure interpolant over its face (sensor_points), 0 where dry."""

    KEYS = ("diameter", "normal")

    @staticmethod
    def columns(probe, dim: int) -> list[str]:
        return [f"{probe.name}.pressure"]

    @staticmethod
    def check(case, probe) -> None:
        if probe.diameter is None:
            raise ProbeKeyError("diameter", "a sensor needs the diameter of its face (m)")
        if tuple(probe.fields) != ("pressure",):
            raise ProbeKeyError("fields", "a sensor measures pressure only: leave fields out")
        sensor_geometry(case, probe)

    @staticmethod
    def prepare(sampler: ProbeSampler, case, probe) -> np.ndarray:
        centre, normal = sensor_geometry(case, probe)
        return sensor_points(centre, normal, probe.diameter, sampler.dx)

    @staticmethod
    def values(sampler: ProbeSampler, probe, prep, where: np.ndarray, t: float, fluid: Frame,
               whole: Frame) -> list[float]:
        return [sensor_pressure(sampler.interp, fluid, prep, sampler.mass, sampler.rho0)]


# [[probes]] kind -> its columns in probes.csv and its values at a sample.
PROBE_KINDS = {"point": PointProbe, "gauge": GaugeProbe, "sensor": SensorProbe}
KIND_KEYS = ("fields", "diameter", "normal")  # keys that only some kinds take


def check_probe(case, probe) -> None:
    """A probe's kind-specific keys: ProbeKeyError(key, why) for the first problem (a key
    its kind does not take, a missing diameter, a sensor off the walls)."""
    kind = PROBE_KINDS[probe.kind]
    for key in KIND_KEYS:
        if key == "fields" or key in kind.KEYS or getattr(probe, key) is None:
            continue
        takers = [k for k, v in PROBE_KINDS.items() if key in v.KEYS]
        own = ["name", "position", "kind", *kind.KEYS, "average"]
        raise ProbeKeyError(key, f"not a key of a {probe.kind} probe (only of kind = "
                          f"{' or '.join(repr(k) for k in takers)})", ", ".join(own))
    kind.check(case, probe)


class ProbeSampler:
    """The case's [[probes]], sampled into run_dir/probes.csv (a row per sample, flushed)."""

    def __init__(self, case, model, run_dir: Path, keep: int | None = None):
        """keep: append after the first `keep` rows of an existing probes.csv (a resumed
        run; the later rows go; the moving averages start again from the rows kept)."""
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
        self._raw: list[list[str]] = []
        for p in self.probes:
            raw = PROBE_KINDS[p.kind].columns(p, self.dim)
            self._raw.append(raw)
            self.columns += raw + ([f"{c}_avg" for c in raw] if p.average else [])
        self._prep = [PROBE_KINDS[p.kind].prepare(self, case, p) for p in self.probes]
        self._windows = [_Window(p.average) if p.average else None for p in self.probes]
        path = Path(run_dir) / "probes.csv"
        if keep is not None:
            cut_lines(path, keep + 1, ",".join(self.columns))
            self._refill(path)
        self._fh = open(path, "w" if keep is None else "a", newline="")
        self._w = csv.writer(self._fh, lineterminator="\n")
        if keep is None:
            self._w.writerow(self.columns)
        self._fh.flush()

    def _refill(self, path: Path) -> None:
        """The averaging windows from the rows a resumed run keeps."""
        if not any(self._windows):
            return
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        for raw, win in zip(self._raw, self._windows):
            if win is not None:
                for r in rows:
                    win.add(float(r["time"]), [float(r[c]) for c in raw])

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
        for pr, prep, win in zip(self.probes, self._prep, self._windows):
            where = np.zeros(3)
            where[:self.dim] = pr.position
            vals = PROBE_KINDS[pr.kind].values(self, pr, prep, where, float(t), fluid, whole)
            row += [repr(float(x)) for x in vals]
            if win is not None:
                row += [repr(x) for x in win.add(float(t), vals)]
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
