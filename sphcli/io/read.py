"""Readers for sphcli's output files: particle frames (VTKHDF, .pvd) and CSV tables
(diagnostics.csv, probes.csv, the reference data). A whole run directory: sphcli.io.rundir."""

from __future__ import annotations

import contextlib
import csv
import pathlib
import xml.etree.ElementTree as ET
from collections.abc import Iterator

import h5py
import numpy as np

from .framelock import reading


@contextlib.contextmanager
def _open(path: pathlib.Path) -> Iterator[h5py.File]:
    """Open read-only under the frame lock's shared side: a running simulation appending a
    frame is waited for (sphcli.io.framelock), never read half-written."""
    with reading(path), h5py.File(path, "r", locking=False) as f:
        yield f


def _text(v) -> str:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.size == 1:
        v = v.item()
    return v.decode() if isinstance(v, bytes) else str(v)


class VTKHDFRun:
    """Index of a temporal VTKHDF PolyData file. Only the per-step metadata is read here;
    frame(k) reads one frame's slices. The file is not kept open (VTK and the writer need it)."""

    def __init__(self, path: pathlib.Path):
        self.path = pathlib.Path(path)
        with _open(self.path) as f:
            root = f["VTKHDF"]
            self.attrs: dict[str, str] = {k: _text(v) for k, v in f.attrs.items()}
            self.dimension = int(f.attrs.get("dimension", 3))
            if "Steps" in root:
                steps = root["Steps"]
                n = int(steps.attrs["NSteps"])
                self.times = np.asarray(steps["Values"][:n], dtype=np.float64)
                self.steps = (np.asarray(steps["Step"][:n], dtype=np.int64) if "Step" in steps
                              else np.arange(n, dtype=np.int64))
                self.point_offsets = np.asarray(steps["PointOffsets"][:n], dtype=np.int64)
            else:  # a static file: one frame
                n = 1
                self.times = np.zeros(1)
                self.steps = np.zeros(1, dtype=np.int64)
                self.point_offsets = np.zeros(1, dtype=np.int64)
            self.n_points = np.asarray(root["NumberOfPoints"][:n], dtype=np.int64)
            self.field_names: list[str] = (list(root["PointData"].keys())
                                           if "PointData" in root else [])

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def frame(self, k: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Points (N, 3) and point fields of frame k (vectors have 3 components)."""
        if not -self.n_frames <= k < self.n_frames:
            raise IndexError(f"frame {k} out of range (file has {self.n_frames} frames)")
        start = int(self.point_offsets[k])
        stop = start + int(self.n_points[k])
        with _open(self.path) as f:
            root = f["VTKHDF"]
            points = root["Points"][start:stop]
            fields = {name: root["PointData"][name][start:stop] for name in self.field_names}
        # h5py returns a shorter slice past a dataset's end, silently: a truncated or
        # inconsistent file must not pass for a frame with fewer particles.
        for name, a in (("Points", points), *fields.items()):
            if a.shape[0] != stop - start:
                raise ValueError(f"{self.path}: frame {k}: {name} holds {a.shape[0]} of its "
                                 f"{stop - start} points (truncated or inconsistent file)")
        return points, fields

    def __repr__(self) -> str:
        return f"VTKHDFRun({str(self.path)!r}, n_frames={self.n_frames}, fields={self.field_names})"


def read_vtkhdf(path) -> VTKHDFRun:
    return VTKHDFRun(pathlib.Path(path))


def read_pvd(path) -> list[tuple[float, pathlib.Path]]:
    """(time, absolute VTU path) of each DataSet listed in a ParaView .pvd file, in file order."""
    path = pathlib.Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:  # a SyntaxError: not what callers expect of a bad file
        raise ValueError(f"{path}: truncated or not valid XML ({e})") from None
    return [
        (float(ds.get("timestep", "0")), (path.parent / ds.get("file")).resolve())
        for ds in root.iter("DataSet")
    ]


def read_csv(path) -> dict[str, np.ndarray]:
    """A CSV table with one header row as columns: name -> array, int64 if every value is
    an integer, else float64 (empty cells NaN), else str. Blank lines and lines starting
    with '#' (comments, as in the reference data) are skipped; names are stripped."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f)
                if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{path}: empty CSV file (no header row)")
    header, body = [c.strip() for c in rows[0]], rows[1:]
    return {name: _column([r[i].strip() if i < len(r) else "" for r in body])
            for i, name in enumerate(header)}


def _column(values: list[str]) -> np.ndarray:
    try:
        return np.array([int(v) for v in values], dtype=np.int64)
    except ValueError:
        pass
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=np.float64)
    except ValueError:
        return np.array(values, dtype=str)
