"""Surface meshes on disk: RUN_DIR/surface.vtkhdf (temporal VTKHDF PolyData, ParaView 5.12+)
and RUN_DIR/surface/surface_NNNNNN.vtu + RUN_DIR/surface.pvd (any ParaView).

The VTKHDF layout is the particles' (sphcli.io.vtkhdf; /work/shared/notes/measured-facts.md)
with the cells in Polygons (3D triangles) or Lines (2D segments) instead of Vertices; every
topology group is present, empty ones with zeros per step and one 0 offset per step. A frame
is appended and NSteps advanced last, under the particles' frame lock protocol, so a reader
never sees a counted frame whose data is not on disk.
"""
from __future__ import annotations

import os
import pathlib

import h5py
import numpy as np

from sphcli.io.atomic import output_error, remove_quietly, write_atomic
from sphcli.io.framelock import FrameLock
from sphcli.io.vtkhdf import SMALL_CHUNK, TOPOLOGIES

from .reconstruct import SurfaceMesh

VTKHDF_NAME = "surface.vtkhdf"
PVD_NAME = "surface.pvd"
VTU_DIR = "surface"
CHUNK_ROWS = 1 << 14
_TOPO = {3: "Polygons", 2: "Lines"}


def _small(group, name, dtype, tail=()):
    group.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
                         chunks=(SMALL_CHUNK, *tail))


def _big(group, name, dtype, tail=()):
    group.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
                         chunks=(CHUNK_ROWS, *tail), compression="gzip", compression_opts=1,
                         shuffle=True)


def _append(ds, value) -> None:
    value = np.asarray(value, dtype=ds.dtype)
    if value.ndim == len(ds.shape) - 1:
        value = value[None]
    n = ds.shape[0]
    ds.resize(n + value.shape[0], axis=0)
    if value.shape[0]:
        ds[n:] = value


def create_vtkhdf(path: pathlib.Path, dim: int, attrs: dict[str, str]) -> None:
    """An empty temporal PolyData file at path (no step yet)."""
    with h5py.File(path, "w", locking=False) as f:
        for k, v in attrs.items():
            f.attrs[k] = str(v)
        f.attrs["dimension"] = np.int64(dim)
        root = f.create_group("VTKHDF")
        root.attrs["Version"] = np.array([2, 2], dtype=np.int64)
        root.attrs.create("Type", np.bytes_("PolyData"))  # fixed-length ASCII (VTK 9.3/9.4)
        _small(root, "NumberOfPoints", np.int64)
        _big(root, "Points", np.float64, (3,))
        for topo in TOPOLOGIES:
            g = root.create_group(topo)
            _small(g, "NumberOfCells", np.int64)
            _small(g, "NumberOfConnectivityIds", np.int64)
            _big(g, "Connectivity", np.int64)
            _big(g, "Offsets", np.int64)
        root.create_group("PointData")
        steps = root.create_group("Steps")
        steps.attrs["NSteps"] = np.int64(0)
        for name in ("Values", "Step", "PartOffsets", "NumberOfParts", "PointOffsets"):
            _small(steps, name, np.float64 if name == "Values" else np.int64)
        _small(steps, "CellOffsets", np.int64, (4,))
        _small(steps, "ConnectivityIdOffsets", np.int64, (4,))


def append_vtkhdf(path: pathlib.Path, time: float, step: int, mesh: SurfaceMesh) -> None:
    """Append one frame's mesh to the file create_vtkhdf made; NSteps is advanced last."""
    topo_of = _TOPO[mesh.dim]
    n, k = len(mesh.points), len(mesh.cells)
    with h5py.File(path, "a", locking=False) as f:
        root = f["VTKHDF"]
        steps = root["Steps"]
        s = int(steps.attrs["NSteps"])
        # Cut back to the counted steps: rows of a frame that failed half-way go.
        _cut(root, s)
        p = root["Points"].shape[0]
        cell_off = [root[t]["NumberOfCells"][:].sum() for t in TOPOLOGIES]
        conn_off = [root[t]["Connectivity"].shape[0] for t in TOPOLOGIES]
        _append(root["NumberOfPoints"], n)
        _append(root["Points"], mesh.points)
        for topo in TOPOLOGIES:
            g = root[topo]
            if topo == topo_of:
                _append(g["NumberOfCells"], k)
                _append(g["NumberOfConnectivityIds"], k * mesh.dim)
                _append(g["Connectivity"], mesh.cells.ravel())
                _append(g["Offsets"], np.arange(k + 1, dtype=np.int64) * mesh.dim)
            else:
                _append(g["NumberOfCells"], 0)
                _append(g["NumberOfConnectivityIds"], 0)
                _append(g["Offsets"], 0)  # one 0 offset per step
        _append(steps["Values"], float(time))
        _append(steps["Step"], int(step))
        _append(steps["PartOffsets"], s)
        _append(steps["NumberOfParts"], 1)
        _append(steps["PointOffsets"], p)
        _append(steps["CellOffsets"], np.array([cell_off], dtype=np.int64))
        _append(steps["ConnectivityIdOffsets"], np.array([conn_off], dtype=np.int64))
        f.flush()
        steps.attrs.modify("NSteps", np.int64(s + 1))
        f.flush()


def _cut(root, s: int) -> None:
    """Every dataset back to the first s steps."""
    steps = root["Steps"]
    p = int(root["NumberOfPoints"][:s].sum())
    for ds in (root["NumberOfPoints"], *(steps[k] for k in steps)):
        ds.resize(s, axis=0)
    root["Points"].resize(p, axis=0)
    for topo in TOPOLOGIES:
        g = root[topo]
        for name in ("NumberOfCells", "NumberOfConnectivityIds"):
            g[name].resize(s, axis=0)
        cells = int(g["NumberOfCells"][:s].sum())
        g["Connectivity"].resize(int(g["NumberOfConnectivityIds"][:s].sum()), axis=0)
        g["Offsets"].resize(cells + s, axis=0)


def cut_vtkhdf(path: pathlib.Path, frames: int) -> None:
    """Keep the first `frames` frames (a resumed run goes on after its checkpoint's)."""
    with h5py.File(path, "a", locking=False) as f:
        root = f["VTKHDF"]
        have = int(root["Steps"].attrs["NSteps"])
        frames = min(frames, have)
        _cut(root, frames)
        f.flush()
        root["Steps"].attrs.modify("NSteps", np.int64(frames))


class SurfaceVTKHDF:
    """Appends frames to RUN_DIR/surface.vtkhdf during a run (opened, appended and closed per
    frame, under a frame lock like particles.vtkhdf, so ParaView can reload it meanwhile)."""

    def __init__(self, run_dir: pathlib.Path, dim: int, attrs: dict[str, str],
                 resume_frames: int | None = None):
        self.path = pathlib.Path(run_dir) / VTKHDF_NAME
        self._lock = FrameLock(self.path)
        try:
            if resume_frames is not None and self.path.is_file():
                with self._lock.writing():
                    cut_vtkhdf(self.path, resume_frames)
            else:
                create_vtkhdf(self.path, dim, attrs)
        except (OSError, RuntimeError) as e:
            raise output_error(e, self.path, "surface file not created") from e

    def write(self, time: float, step: int, mesh: SurfaceMesh) -> None:
        try:
            with self._lock.writing():
                append_vtkhdf(self.path, time, step, mesh)
        except (OSError, RuntimeError) as e:
            raise output_error(e, self.path, "surface frame not written; the frames before "
                                             "it are complete") from e


def write_vtkhdf_atomic(path: pathlib.Path, dim: int, attrs: dict[str, str], frames) -> int:
    """Write every (time, step, mesh) of frames into path.tmp, then rename it to path: a
    reader sees the old file or the whole new one. Returns the number of frames. A write
    error is an OutputWriteError naming path; what the frames' iterator raises (a failed
    reconstruction, Ctrl-C) passes as it is; either way path.tmp goes and path is kept."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    count = 0
    try:
        _io(create_vtkhdf, path, tmp, dim, attrs)
        for t, step, mesh in frames:
            _io(append_vtkhdf, path, tmp, t, step, mesh)
            count += 1
        _io(_fsync_replace, path, tmp, path)
    except BaseException:
        remove_quietly(tmp)
        raise
    return count


def _io(fn, path, *args):
    try:
        fn(*args)
    except (OSError, RuntimeError) as e:
        raise output_error(e, path, "not written; an earlier version is kept") from e


def _fsync_replace(tmp: pathlib.Path, path: pathlib.Path) -> None:
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_vtu(path: pathlib.Path, mesh: SurfaceMesh) -> None:
    """One mesh as a VTU (raw binary, no compression) written atomically."""
    import meshio

    kind = "triangle" if mesh.dim == 3 else "line"
    tmp = path.with_name(path.name + ".tmp")
    try:
        meshio.write(tmp, meshio.Mesh(mesh.points, [(kind, mesh.cells)]), file_format="vtu",
                     binary=True, compression=None)
        os.replace(tmp, path)
    except OSError as e:
        remove_quietly(tmp)
        raise output_error(e, path, "not written; an earlier version is kept") from e


def write_pvd(path: pathlib.Path, entries: list[tuple[float, str]],
              attrs: dict[str, str]) -> None:
    """ParaView's time-series index of the VTU frames, atomically."""
    from xml.sax.saxutils import quoteattr

    from sphcli.io.runfiles import PVD_SIGNATURE

    prov = "; ".join(f"{k}={v}" for k, v in attrs.items()).replace("--", "- -")
    lines = ['<?xml version="1.0"?>', f"{PVD_SIGNATURE.decode()} {prov} -->",
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "<Collection>"]
    lines += [f'<DataSet timestep="{t!r}" group="" part="0" file={quoteattr(rel)}/>'
              for t, rel in entries]
    lines += ["</Collection>", "</VTKFile>", ""]
    write_atomic(path, "\n".join(lines))


class SurfaceFile:
    """RUN_DIR/surface.vtkhdf read back: times, and mesh(k) for frame k."""

    def __init__(self, path: pathlib.Path):
        from sphcli.io.framelock import reading

        self.path = pathlib.Path(path)
        self._reading = reading
        with reading(self.path), h5py.File(self.path, "r", locking=False) as f:
            root = f["VTKHDF"]
            steps = root["Steps"]
            n = int(steps.attrs["NSteps"])
            self.dim = int(f.attrs.get("dimension", 3))
            self.times = np.asarray(steps["Values"][:n], dtype=np.float64)
            self.point_offsets = np.asarray(steps["PointOffsets"][:n], dtype=np.int64)
            self.n_points = np.asarray(root["NumberOfPoints"][:n], dtype=np.int64)
            g = root[_TOPO[self.dim]]
            self.n_cells = np.asarray(g["NumberOfCells"][:n], dtype=np.int64)
            self.conn_offsets = np.asarray(steps["ConnectivityIdOffsets"][:n, TOPOLOGIES.index(
                _TOPO[self.dim])], dtype=np.int64)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def mesh(self, k: int) -> SurfaceMesh:
        p0, n = int(self.point_offsets[k]), int(self.n_points[k])
        c0, m = int(self.conn_offsets[k]), int(self.n_cells[k]) * self.dim
        with self._reading(self.path), h5py.File(self.path, "r", locking=False) as f:
            root = f["VTKHDF"]
            points = np.asarray(root["Points"][p0:p0 + n], dtype=np.float64)
            conn = np.asarray(root[_TOPO[self.dim]]["Connectivity"][c0:c0 + m], dtype=np.int64)
        return SurfaceMesh(points.reshape(-1, 3), conn.reshape(-1, self.dim))

    def index_at(self, t: float, tol: float) -> int | None:
        """The frame at time t (within tol), or None."""
        if not self.n_frames:
            return None
        k = int(np.argmin(np.abs(self.times - t)))
        return k if abs(self.times[k] - t) <= tol else None
