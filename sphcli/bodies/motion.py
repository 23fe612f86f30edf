"""How a body moves: prescribed motions, exact functions of time (pose and velocity), and
free rigid-body dynamics under gravity and the impulses the fluid gives it.

A body's pose maps its reference (t = 0) points to x = X(t) + R(t) (x_ref - pivot), X(0) the
pivot; its velocity field is v(x) = V + omega x (x - X). omega is a 3-vector (in 2D only
its z component is used)."""
from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.bodies.geometry import rotation_matrix
from sphcli.expressions import TimeMotion, is_expression
from sphcli.textfile import SCHEDULE_LIMIT, TextFileError, read_text


@dataclass
class Pose:
    X: np.ndarray  # (dim,) position of the reference point (the pivot at t = 0)
    R: np.ndarray  # (dim, dim) rotation from the reference orientation
    V: np.ndarray  # (dim,) velocity of X
    omega: np.ndarray  # (3,) angular velocity
    angle: float = 0.0  # 2D: rotation angle about z (rad); 3D: about the motion's axis


@dataclass(frozen=True)
class Schedule:
    """Piecewise-linear angle and displacement of the pivot against time (CSV columns
    time, angle and optionally x, y[, z]); held at the last row after its end."""
    t: np.ndarray
    angle: np.ndarray
    shift: np.ndarray  # (rows, dim)

    @staticmethod
    def read(path: Path, dim: int) -> Schedule:
        """Read and check a schedule CSV (a regular UTF-8 file of at most SCHEDULE_LIMIT
        bytes); raises OSError, or ValueError naming the file (and the line of a bad
        value)."""
        try:
            text = read_text(path, "schedule CSV", SCHEDULE_LIMIT)
        except TextFileError as e:
            where = f"{path}" if e.line is None else f"{path}:{e.line}"
            raise ValueError(f"{where}: {e}") from None
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
        if not rows:
            raise ValueError(f"{path}: no rows")
        cols = rows[0].keys()
        for c in ("time", "angle"):
            if c not in cols:
                raise ValueError(f"{path}: missing column {c!r} (columns: time, angle, "
                                 f"optional {', '.join('xyz'[:dim])})")
        used = ["time", "angle", *(c for c in "xyz"[:dim] if c in cols)]
        values = np.zeros((len(rows), len(used)))
        for i, r in enumerate(rows):
            for k, c in enumerate(used):
                # the header is line 1; a row's line, for a file without quoted newlines
                where = f"{path}:{i + 2}: column {c}"
                try:
                    values[i, k] = float(r[c])
                except (TypeError, ValueError):
                    raise ValueError(f"{where}: {r[c]!r} is not a number") from None
                if not math.isfinite(values[i, k]):
                    raise ValueError(f"{where}: {r[c]!r} is not finite (allowed: finite "
                                     f"numbers)")
        t, a = values[:, 0], values[:, 1]
        s = np.zeros((len(rows), dim))
        for k, c in enumerate("xyz"[:dim]):
            if c in cols:
                s[:, k] = values[:, used.index(c)]
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"{path}: times must increase strictly")
        return Schedule(t, a, s)

    def at(self, t: float):
        """(angle, displacement, angular rate, velocity) at time t: linear interpolation
        between rows, the segment's slope as the rate (the rate just after t at a row)."""
        tt = self.t
        if t <= tt[0]:
            return float(self.angle[0]), self.shift[0].copy(), 0.0, np.zeros(self.shift.shape[1])
        if t >= tt[-1]:
            return float(self.angle[-1]), self.shift[-1].copy(), 0.0, np.zeros(self.shift.shape[1])
        k = int(np.searchsorted(tt, t, side="right")) - 1
        w = (t - tt[k]) / (tt[k + 1] - tt[k])
        da = (self.angle[k + 1] - self.angle[k]) / (tt[k + 1] - tt[k])
        ds = (self.shift[k + 1] - self.shift[k]) / (tt[k + 1] - tt[k])
        return (float(self.angle[k] + w * (self.angle[k + 1] - self.angle[k])),
                self.shift[k] + w * (self.shift[k + 1] - self.shift[k]), float(da), ds)


@dataclass(frozen=True)
class MotionSpec:
    """A body's motion, resolved from the case file (sphcli.case.schema.Motion)."""
    kind: str
    dim: int
    pivot: np.ndarray
    axis: np.ndarray  # (3,) unit rotation axis (z in 2D)
    omega: float = 0.0
    angle_amplitude: float = 0.0
    translation_amplitude: np.ndarray | None = None
    period: float = 1.0
    phase: float = 0.0
    schedule: Schedule | None = None
    mass: float = 0.0  # free bodies
    inertia: np.ndarray | None = None  # (1, 1) in 2D, (3, 3) in 3D, about the centroid
    velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None  # (3,)
    expressions: TimeMotion | None = None  # kind "expression"


def _pose(spec: MotionSpec, angle, shift, rate, vel) -> Pose:
    R = rotation_matrix(spec.dim, angle, spec.axis)
    return Pose(spec.pivot + shift, R, np.asarray(vel, dtype=np.float64),
                rate * spec.axis, float(angle))


def _fixed(spec: MotionSpec, t: float) -> Pose:
    return _pose(spec, 0.0, np.zeros(spec.dim), 0.0, np.zeros(spec.dim))


def _rotation(spec: MotionSpec, t: float) -> Pose:
    return _pose(spec, spec.omega * t + spec.phase, np.zeros(spec.dim), spec.omega,
                 np.zeros(spec.dim))


def _oscillation(spec: MotionSpec, t: float) -> Pose:
    w = 2.0 * math.pi / spec.period
    s, c = math.sin(w * t + spec.phase), math.cos(w * t + spec.phase)
    a = spec.translation_amplitude if spec.translation_amplitude is not None else np.zeros(spec.dim)
    s0 = math.sin(spec.phase)  # the body starts where the case puts it
    return _pose(spec, spec.angle_amplitude * (s - s0), a * (s - s0),
                 spec.angle_amplitude * w * c, a * w * c)


def _translation(spec: MotionSpec, t: float) -> Pose:
    v = spec.velocity
    return _pose(spec, 0.0, v * t, 0.0, v)


def _expression(spec: MotionSpec, t: float) -> Pose:
    angle, shift, rate, vel = spec.expressions.at(t)
    return _pose(spec, angle, shift, rate, vel)


def _schedule(spec: MotionSpec, t: float) -> Pose:
    angle, shift, rate, vel = spec.schedule.at(t)
    return _pose(spec, angle, shift, rate, vel)


class MotionError(ValueError):
    """A [bodies.motion] table its kind cannot use. ``key`` names the offending motion key;
    ``about_kind``: the problem is the key's value for this kind (the error also points at
    motion.kind)."""

    def __init__(self, key: str, message: str, about_kind: bool = True):
        super().__init__(message)
        self.key = key
        self.about_kind = about_kind


# --- each kind's checks of the case's motion table (sphcli.case.schema.Motion) -----------
# A check gets the motion table, the dimension and the case file's folder, raises
# MotionError, and returns the table (a schedule's file resolved against that folder).

def _no_check(m, dim: int, base: Path):
    return m


def _check_rotation(m, dim: int, base: Path):
    if m.omega == 0.0:
        raise MotionError("omega", "rotation needs a non-zero omega")
    return m


def _check_oscillation(m, dim: int, base: Path):
    if m.angle_amplitude == 0.0 and (m.translation_amplitude is None
                                     or not any(m.translation_amplitude)):
        raise MotionError("angle_amplitude", "oscillation needs angle_amplitude and/or "
                          "translation_amplitude")
    return m


def _check_translation(m, dim: int, base: Path):
    if m.velocity is None or not any(m.velocity):
        raise MotionError("velocity", "translation needs a non-zero velocity")
    return m


def _check_expression(m, dim: int, base: Path):
    """Syntax, names and components are the loader's (sphcli.case.load: the schema marks
    angle and displacement as expressions in t), and so are the values over the run."""
    if not is_expression(m.angle) and not any(map(is_expression, m.displacement or ())):
        raise MotionError("angle", "expression needs angle and/or displacement, "
                          "expressions in t (e.g. angle = \"0.05*sin(2*pi*t/1.2)\")")
    return m


def _check_schedule(m, dim: int, base: Path):
    if m.file is None:
        raise MotionError("file", "schedule needs a CSV file")
    path = Path(m.file)
    if not path.is_absolute():
        path = (base / path).resolve()
    try:
        Schedule.read(path, dim)
    except OSError as e:
        raise MotionError("file", f"cannot read {path}: {e.strerror}", False) from None
    except ValueError as e:
        raise MotionError("file", str(e), False) from None
    return dataclasses.replace(m, file=str(path))


def _check_inertia(inertia, dim: int) -> None:
    """A moment of inertia the dynamics can divide by: in 2D a number > 0; in 3D a symmetric
    positive definite tensor (0 or a negative moment would make the body's spin infinite
    or unstable, and the state NaN)."""
    if dim == 2:
        if not inertia[0] > 0.0:
            raise MotionError("inertia", f"must be > 0, got {inertia[0]:g} (allowed: > 0)",
                              False)
        return
    a = np.asarray(inertia, dtype=np.float64).reshape(3, 3)
    scale = float(np.abs(a).max())
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12 * scale):
        raise MotionError("inertia", "the tensor must be symmetric (allowed: a symmetric "
                          "positive definite 3 x 3 tensor, row by row)", False)
    if scale == 0.0 or float(np.linalg.eigvalsh(a).min()) <= 1e-12 * scale:
        raise MotionError("inertia", f"the tensor must be positive definite (its smallest "
                          f"principal moment is {float(np.linalg.eigvalsh(a).min()):g}; "
                          f"allowed: a symmetric positive definite 3 x 3 tensor)", False)


def _check_free(m, dim: int, base: Path):
    if (m.density is None) == (m.mass is None):
        raise MotionError("density", "a free body needs density or mass (one of them)")
    want = 1 if dim == 2 else 9
    if m.inertia is not None and len(m.inertia) != want:
        raise MotionError("inertia", f"expected {want} component(s) in {dim}D, got "
                          f"{len(m.inertia)}", False)
    if m.inertia is not None:
        _check_inertia(m.inertia, dim)
    w = 1 if dim == 2 else 3
    if m.angular_velocity is not None and len(m.angular_velocity) != w:
        raise MotionError("angular_velocity", f"expected {w} component(s) in {dim}D, got "
                          f"{len(m.angular_velocity)}", False)
    return m


# --- each kind's own MotionSpec fields, from the checked motion table -------------------
# poly: the body's Polytope (measure, inertia) at t = 0.

def _no_params(m, dim: int, poly) -> dict:
    return {}


def _translation_params(m, dim: int, poly) -> dict:
    return dict(velocity=np.asarray(m.velocity, dtype=np.float64))


def _expression_params(m, dim: int, poly) -> dict:
    return dict(expressions=TimeMotion.build(m.angle, m.displacement, dim))


def _schedule_params(m, dim: int, poly) -> dict:
    return dict(schedule=Schedule.read(m.file, dim))


def _free_params(m, dim: int, poly) -> dict:
    if m.pivot is not None:
        raise ValueError("a free body moves about its centroid: motion.pivot is not used")
    rho = m.density if m.density is not None else m.mass / poly.measure
    if m.inertia is not None:
        inertia = np.asarray(m.inertia, dtype=np.float64).reshape((1, 1) if dim == 2 else (3, 3))
    else:
        inertia = rho * poly.inertia
    w = np.zeros(3)
    if m.angular_velocity is not None:
        if dim == 2:
            w[2] = m.angular_velocity[0]
        else:
            w[:] = m.angular_velocity
    return dict(mass=rho * poly.measure, inertia=inertia,
                velocity=np.asarray(m.velocity if m.velocity is not None else [0.0] * dim,
                                    dtype=np.float64),
                angular_velocity=w)


@dataclass(frozen=True)
class Motion:
    name: str
    doc: str
    pose: Callable[[MotionSpec, float], Pose] | None  # None: integrated (free)
    check: Callable = _no_check  # (motion table, dim, case folder) -> motion table
    params: Callable = _no_params  # (motion table, dim, polytope) -> MotionSpec keywords
    moves: bool = True  # False: the body never moves (its boundary particles stay put)


MOTIONS = {
    m.name: m
    for m in (
        Motion("fixed", "at rest", _fixed, moves=False),
        Motion("rotation", "constant angular velocity omega about axis through pivot",
               _rotation, _check_rotation),
        Motion("oscillation", "angle A sin(2 pi t / T + phase) and/or displacement "
               "a sin(2 pi t / T + phase), both relative to the start", _oscillation,
               _check_oscillation),
        Motion("translation", "constant velocity (e.g. a gate lifted at a given speed)",
               _translation, _check_translation, _translation_params),
        Motion("schedule", "piecewise-linear angle and displacement from a CSV file",
               _schedule, _check_schedule, _schedule_params),
        Motion("expression", "angle and displacement as expressions in t, relative to the "
               "start (docs/expressions.md); velocities their exact derivatives",
               _expression, _check_expression, _expression_params),
        Motion("free", "rigid-body dynamics: gravity and the fluid's impulses", None,
               _check_free, _free_params),
    )
}


def cross(dim: int, omega: np.ndarray, r: np.ndarray) -> np.ndarray:
    """omega x r for r of shape (dim,) or (n, dim)."""
    if dim == 2:
        return omega[2] * np.stack([-r[..., 1], r[..., 0]], axis=-1)
    return np.cross(omega, r)


def moment(dim: int, r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Sum of r x f as a 3-vector (2D: z only)."""
    if dim == 2:
        return np.array([0.0, 0.0, float((r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]).sum())])
    return np.cross(r, f).reshape(-1, 3).sum(axis=0)
