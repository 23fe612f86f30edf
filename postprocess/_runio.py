"""What the postprocess/ scripts share: a sphcli run directory read back, and small CLI helpers.

A run directory is read only through the files sphcli writes there: particles.vtkhdf (frames,
via sphcli.io's reader), diagnostics.csv, run.json (dx, H, particle mass, dimension) and
case.toml (kernel, rho0, gravity, domain and container). Nothing is re-derived from the
solver's code, so a run is read as it was made.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.io import read_diagnostics, read_vtkhdf

VTKHDF = "particles.vtkhdf"
DEFAULT_G = 9.81


class RunError(Exception):
    """A run directory (or an option about it) that cannot be used; one line for the user."""


@dataclass
class Frame:
    time: float
    points: np.ndarray  # (N, 3), z = 0 in 2D
    fields: dict[str, np.ndarray]  # velocity (N, 3), density, pressure, id, kind (N,)

    def select(self, mask: np.ndarray) -> "Frame":
        return Frame(self.time, self.points[mask], {k: v[mask] for k, v in self.fields.items()})

    def fluid(self) -> "Frame":
        """Only the fluid particles (kind 0); every particle if the run has no kind field."""
        kind = self.fields.get("kind")
        return self if kind is None else self.select(kind == 0)


class Run:
    """A sphcli run directory: frames on demand, diagnostics, and the numbers the run used."""

    def __init__(self, path):
        self.path = Path(path)
        if not any((self.path / f).is_file() for f in (VTKHDF, "run.json", "diagnostics.csv")):
            raise RunError(f"{self.path}: not a sphcli run directory (no {VTKHDF}, run.json "
                           f"or diagnostics.csv)")
        self._frames = None
        rj = self.path / "run.json"
        self.info: dict = json.loads(rj.read_text()) if rj.is_file() else {}
        self.case = None
        if (self.path / "case.toml").is_file():
            from sphcli.case import load_case

            self.case = load_case(self.path / "case.toml")
        self.dim = int(self.info.get("dimension") or self.frames.dimension)
        self.name = self.info.get("case") or self.path.name

    # --- frames ------------------------------------------------------------------------
    @property
    def frames(self):
        """The particle frames (sphcli.io.VTKHDFRun), opened on first use."""
        if self._frames is None:
            if not (self.path / VTKHDF).is_file():
                raise RunError(f"{self.path}: no {VTKHDF} (run without the vtkhdf output "
                               f"format?)")
            try:
                self._frames = read_vtkhdf(self.path / VTKHDF)
            except (OSError, KeyError) as e:
                raise RunError(f"{self.path / VTKHDF}: unreadable: {e}") from None
        return self._frames

    @property
    def n_frames(self) -> int:
        return self.frames.n_frames

    @property
    def times(self) -> np.ndarray:
        return self.frames.times

    def frame(self, k: int) -> Frame:
        points, fields = self.frames.frame(k)
        return Frame(float(self.times[k]), np.asarray(points, dtype=np.float64), fields)

    def diagnostics(self) -> dict[str, np.ndarray]:
        path = self.path / "diagnostics.csv"
        if not path.is_file():
            raise RunError(f"{self.path}: no diagnostics.csv")
        return read_diagnostics(path)

    # --- numbers of the run --------------------------------------------------------------
    def _number(self, key: str, from_case) -> float:
        if self.info.get(key):
            return float(self.info[key])
        if self.case is not None:
            return float(from_case(self.case))
        raise RunError(f"{self.path}: neither run.json nor case.toml gives {key}")

    @property
    def dx(self) -> float:
        return self._number("dx", lambda c: c.particles.dx)

    @property
    def H(self) -> float:
        """Kernel support radius."""
        return self._number("H", lambda c: c.particles.h_over_dx * c.particles.dx)

    @property
    def mass(self) -> float:
        """Particle mass (all particles have the same)."""
        if not self.info.get("mass"):
            raise RunError(f"{self.path}: run.json does not give the particle mass")
        return float(self.info["mass"])

    @property
    def rho0(self) -> float:
        return float(self.case.fluid.rho0) if self.case is not None else 1000.0

    @property
    def kernel_name(self) -> str:
        """The kernel of the run's density sum: the natural interpolant of its fields."""
        if self.case is None:
            raise RunError(f"{self.path}: no case.toml, so the run's kernel is unknown")
        p = self.case.particles
        return p.density_kernel or p.kernel

    @property
    def gravity(self) -> np.ndarray:
        g = self.case.forces.gravity if self.case is not None else None
        if g is None:
            g = [0.0] * (self.dim - 1) + [-DEFAULT_G]
        return np.asarray(g, dtype=np.float64)

    @property
    def up(self) -> int:
        """The vertical axis: the one gravity acts along (the last axis without gravity)."""
        g = self.gravity
        return int(np.argmax(np.abs(g))) if np.any(g) else self.dim - 1

    def bounds(self, container: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner (3 components) of the domain, or of the container (the
        domain where the case gives none); the frames' bounding box without a case.toml."""
        lo = hi = None
        if self.case is not None:
            lo, hi = self.case.domain.lower, self.case.domain.upper
            if container:
                lo = self.case.container.lower or lo
                hi = self.case.container.upper or hi
        if lo is None:
            p0 = self.frame(0).points
            lo, hi = p0.min(axis=0)[: self.dim], p0.max(axis=0)[: self.dim]
        out = np.zeros((2, 3))
        out[0, : self.dim], out[1, : self.dim] = lo, hi
        return out[0], out[1]


def field_values(frame: Frame, field: str) -> np.ndarray:
    """A scalar per particle: the field itself, or the speed |v| for 'velocity'."""
    if field not in frame.fields:
        raise RunError(f"no field {field!r} in the run (it has {', '.join(frame.fields)})")
    a = np.asarray(frame.fields[field], dtype=np.float64)
    return np.linalg.norm(a, axis=1) if a.ndim == 2 else a


def parse_vector(text: str, n: int | tuple[int, ...], what: str) -> np.ndarray:
    """'x,y[,z]' -> float array, with n (or one of n) components."""
    try:
        v = np.array([float(s) for s in text.split(",")], dtype=np.float64)
    except ValueError:
        raise RunError(f"{what} {text!r}: expected comma-separated numbers") from None
    allowed = (n,) if isinstance(n, int) else n
    if v.size not in allowed:
        raise RunError(f"{what} {text!r}: expected {' or '.join(map(str, allowed))} components")
    return v


def use_agg():
    """matplotlib.pyplot with the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, axes=(), dpi: int = 110) -> Path:
    """Grid and legend on each of axes, then the figure to path (folders made); prints it."""
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    print(path)
    return path


def run_main(prog: str, main, argv=None) -> int:
    """Call main(argv); a RunError becomes one line on stderr and exit code 2."""
    try:
        return main(argv)
    except RunError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
