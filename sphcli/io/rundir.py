"""A sphcli run directory read back: the one reader that `sphcli info`, the analysis and
validation code and the postprocess/ scripts share.

A run directory is read only through the files sphcli writes there: particles.vtkhdf (frames,
via sphcli.io.read), diagnostics.csv and probes.csv (sphcli.io.read.read_csv), run.json (dx,
H, particle mass, dimension), case.toml (kernel, rho0, gravity, domain and container),
particles.pvd and bodies.h5. Nothing is re-derived from the solver's code, so a run is read
as it was made.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.containers import container_box
from sphcli.io.read import read_csv, read_pvd, read_vtkhdf

VTKHDF = "particles.vtkhdf"


class RunError(Exception):
    """A run directory (or an option about it) that cannot be used; one line for the user."""


@dataclass
class Frame:
    time: float
    points: np.ndarray  # (N, 3), z = 0 in 2D
    fields: dict[str, np.ndarray]  # velocity (N, 3), density, pressure, id, kind (N,)

    def select(self, mask: np.ndarray) -> Frame:
        return Frame(self.time, self.points[mask], {k: v[mask] for k, v in self.fields.items()})

    def fluid(self) -> Frame:
        """Only the fluid particles (kind 0); every particle if the run has no kind field."""
        kind = self.fields.get("kind")
        return self if kind is None else self.select(kind == 0)


class Run:
    """A sphcli run directory: frames on demand, diagnostics, and the numbers the run used."""

    def __init__(self, path, info: dict | None = None):
        """info: run.json's content, if the caller read it already (`sphcli info`)."""
        self.path = Path(path)
        if not any((self.path / f).is_file() for f in (VTKHDF, "run.json", "diagnostics.csv")):
            raise RunError(f"{self.path}: not a sphcli run directory (no {VTKHDF}, run.json "
                           f"or diagnostics.csv)")
        self._frames = None
        rj = self.path / "run.json"
        if info is None:
            info = {}
            if rj.is_file():
                try:
                    info = json.loads(rj.read_text(encoding="utf-8"))
                except (ValueError, UnicodeDecodeError) as e:
                    raise RunError(f"{rj}: not valid JSON ({e})") from None
                if not isinstance(info, dict):
                    raise RunError(f"{rj}: not a JSON object")
        self.info: dict = info
        self._case = False  # not read yet
        self.name = self.info.get("case") or self.path.name

    @property
    def case(self):
        """The resolved case (case.toml, read on first use); None without one."""
        if self._case is False:
            self._case = None
            if (self.path / "case.toml").is_file():
                from sphcli.case import load_case

                self._case = load_case(self.path / "case.toml")
        return self._case

    @property
    def dim(self) -> int:
        """2 or 3: from run.json, else from the particle file."""
        return int(self.info.get("dimension") or self.frames.dimension)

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
            except (OSError, KeyError, ValueError) as e:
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
        return read_csv(path)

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
            from sphcli.model import DEFAULT_G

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
            lo, hi = (container_box(self.case) if container
                      else (self.case.domain.lower, self.case.domain.upper))
        if lo is None:
            p0 = self.frame(0).points
            lo, hi = p0.min(axis=0)[: self.dim], p0.max(axis=0)[: self.dim]
        out = np.zeros((2, 3))
        out[0, : self.dim], out[1, : self.dim] = lo, hi
        return out[0], out[1]

    # --- the other files ------------------------------------------------------------------
    def vtu_frames(self) -> list[tuple[float, Path]] | None:
        """(time, VTU path) per frame listed in particles.pvd; None without one."""
        pvd = self.path / "particles.pvd"
        return read_pvd(pvd) if pvd.is_file() else None

    def bodies(self) -> dict[str, dict] | None:
        """Per body in bodies.h5: its role, motion and number of frames; None without one."""
        path = self.path / "bodies.h5"
        if not path.is_file():
            return None
        import h5py

        from sphcli.io.framelock import reading

        with reading(path), h5py.File(path, "r", locking=False) as f:
            return {name: {"role": str(g.attrs.get("role", "")),
                           "motion": str(g.attrs.get("motion", "")),
                           "frames": int(g["time"].shape[0])}
                    for name, g in f.items()}

    def probes(self) -> dict[str, np.ndarray] | None:
        """probes.csv as columns (time, step, then one per probe quantity); None without."""
        path = self.path / "probes.csv"
        return read_csv(path) if path.is_file() else None


def field_values(frame: Frame, field: str) -> np.ndarray:
    """A scalar per particle: the field itself, or the speed |v| for 'velocity'."""
    if field not in frame.fields:
        raise RunError(f"no field {field!r} in the run (it has {', '.join(frame.fields)})")
    a = np.asarray(frame.fields[field], dtype=np.float64)
    return np.linalg.norm(a, axis=1) if a.ndim == 2 else a
