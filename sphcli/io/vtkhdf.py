"""Particle output as one temporal VTKHDF PolyData file (ParaView 5.12+, VTK 9.3+).

Layout and pitfalls: /work/shared/notes/measured-facts.md, section VTKHDF. Each frame opens the
file, appends, and closes it, so finished frames survive a crash and ParaView can reload the file
while the run goes on (VTK cannot open a file another process holds open for writing).
"""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
import sys

import h5py
import numpy as np

from .atomic import output_error
from .framelock import FrameLock

FILENAME = "particles.vtkhdf"
TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")
CHUNK_BYTES = 1 << 19  # ~512 KiB chunks: measured as fast as 256 KiB-1 MiB; cheap frame slicing
SMALL_CHUNK = 1024  # rows of the per-step datasets (one row per frame)
CACHE_BYTES = 32 << 20  # chunk cache so the partly filled last chunk is not re-read per dataset
# Disk reserved before each frame (_reserve): 5/4 of the frame's uncompressed rows plus this,
# for HDF5's metadata and a new chunk of each per-step dataset (17 x 8-32 KiB every 1024 frames).
RESERVE_BYTES = 512 << 10


def pad3(a: np.ndarray) -> np.ndarray:
    """Pad an (N, 1|2) array with zero columns to (N, 3): VTK expects 3-component vectors."""
    if a.shape[1] >= 3:
        return a
    out = np.zeros((a.shape[0], 3), dtype=a.dtype)
    out[:, : a.shape[1]] = a
    return out


def prepare_frame(
    dimension: int, points: np.ndarray, fields: dict[str, np.ndarray]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Validate one frame; return contiguous little-endian (N, 3) points and padded fields.

    Fields of shape (N,) stay scalars, (N, dimension) become (N, 3); other (N, k) are kept.
    bool becomes uint8 (HDF5 stores numpy bool as an enum that VTK does not read).
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != dimension:
        raise ValueError(f"points must have shape (N, {dimension}), got {points.shape}")
    if points.dtype.kind != "f":
        points = points.astype(np.float64)
    n = points.shape[0]
    out = {}
    for name, a in fields.items():
        if not isinstance(name, str) or not name or "/" in name or name != name.strip():
            raise ValueError(f"invalid field name {name!r}")
        a = np.asarray(a)
        if a.ndim not in (1, 2) or a.shape[0] != n:
            raise ValueError(f"field {name!r} must have shape ({n},) or ({n}, k), got {a.shape}")
        if a.dtype == np.bool_:
            a = a.astype(np.uint8)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"field {name!r}: unsupported dtype {a.dtype}")
        if a.ndim == 2 and a.shape[1] == dimension:
            a = pad3(a)
        out[name] = _little(a)
    return _little(pad3(points)), out


def check_writer_args(dimension: int, compression: int) -> None:
    """What every frame writer's constructor accepts (sphcli.io.formats.FrameWriter)."""
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    if not 0 <= compression <= 9:
        raise ValueError(f"gzip compression level must be 0..9, got {compression}")


def _little(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))


class VTKHDFWriter:
    """Append particle frames to run_dir/particles.vtkhdf (temporal PolyData, one vertex per
    particle). The particle count may change between frames; the set of fields and their
    dtypes and widths are fixed by the first frame."""

    def __init__(
        self,
        run_dir: pathlib.Path,
        dimension: int,
        attrs: dict[str, str],
        compression: int = 1,
    ):
        check_writer_args(dimension, compression)
        self.dimension = dimension
        self.compression = compression
        run_dir = pathlib.Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        self.path = run_dir / FILENAME
        self._layout: dict[str, tuple[np.dtype, tuple[int, ...]]] | None = None
        # Totals over finished frames; updated only after a frame is fully written, so a
        # failed write leaves the next one to overwrite (and trim) its partial data.
        self._n_steps = 0
        self._n_points = 0
        self._lock = FrameLock(self.path)
        with h5py.File(self.path, "w", locking=False) as f:
            for key, value in attrs.items():
                f.attrs[key] = str(value)
            f.attrs["dimension"] = np.int64(dimension)
            root = f.create_group("VTKHDF")
            root.attrs["Version"] = np.array([2, 2], dtype=np.int64)
            # Fixed-length ASCII: VTK 9.3/9.4 reject h5py's default variable-length string.
            root.attrs.create("Type", np.bytes_("PolyData"))
            self._small(root, "NumberOfPoints", np.int64)
            for topo in TOPOLOGIES:
                g = root.create_group(topo)
                self._small(g, "NumberOfCells", np.int64)
                self._small(g, "NumberOfConnectivityIds", np.int64)
                if topo != "Vertices":  # Vertices' big arrays are made with the first frame
                    self._small(g, "Connectivity", np.int64)
                    self._small(g, "Offsets", np.int64)
            root.create_group("PointData")
            steps = root.create_group("Steps")
            steps.attrs["NSteps"] = np.int64(0)
            self._small(steps, "Values", np.float64)
            self._small(steps, "Step", np.int64)  # sphcli's own: solver step of each frame
            self._small(steps, "PartOffsets", np.int64)
            self._small(steps, "NumberOfParts", np.int64)
            self._small(steps, "PointOffsets", np.int64)
            self._small(steps, "CellOffsets", np.int64, (4,))
            self._small(steps, "ConnectivityIdOffsets", np.int64, (4,))

    @classmethod
    def resume(cls, run_dir: pathlib.Path, dimension: int, attrs: dict[str, str],
               frames: int, compression: int = 1) -> VTKHDFWriter:
        """Reopen run_dir/particles.vtkhdf to append after its first `frames` frames: every
        dataset is cut back to them (what a killed run wrote after them, complete or not,
        goes) and NSteps set to `frames`. ValueError if the file holds fewer."""
        check_writer_args(dimension, compression)
        self = cls.__new__(cls)
        self.dimension = dimension
        self.compression = compression
        self.path = pathlib.Path(run_dir) / FILENAME
        self._lock = FrameLock(self.path)
        with self._lock.writing(), h5py.File(self.path, "a", locking=False) as f:
            root = f["VTKHDF"]
            steps = root["Steps"]
            have = int(steps.attrs["NSteps"])
            if have < frames:
                raise ValueError(f"{self.path}: holds {have} frames, the checkpoint {frames}")
            counts = root["NumberOfPoints"][:frames]
            p = int(counts.sum())
            for ds in (root["NumberOfPoints"], *(steps[k] for k in steps)):
                ds.resize(frames, axis=0)
            if "Points" in root:
                root["Points"].resize(p, axis=0)
                for ds in root["PointData"].values():
                    ds.resize(p, axis=0)
            for topo in TOPOLOGIES:
                g = root[topo]
                g["NumberOfCells"].resize(frames, axis=0)
                g["NumberOfConnectivityIds"].resize(frames, axis=0)
                if topo == "Vertices":
                    if "Connectivity" in g:
                        g["Connectivity"].resize(p, axis=0)
                        g["Offsets"].resize(p + frames, axis=0)
                else:
                    g["Offsets"].resize(frames, axis=0)
            self._layout = ({name: (ds.dtype, ds.shape[1:])
                             for name, ds in root["PointData"].items()}
                            if "Points" in root else None)
            f.flush()
            steps.attrs.modify("NSteps", np.int64(frames))
        self._n_steps = frames
        self._n_points = p
        return self

    @property
    def n_frames(self) -> int:
        return self._n_steps

    def _small(self, group, name, dtype, tail=()):
        group.create_dataset(
            name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
            chunks=(SMALL_CHUNK, *tail),
        )

    def _big(self, group, name, dtype: np.dtype, tail: tuple[int, ...], frame_rows: int):
        # Chunks of one frame's rows (up to CHUNK_BYTES): appending a frame then fills whole
        # chunks instead of re-reading and recompressing a partly filled one (measured: a
        # 5000-particle frame took 24 ms with 512 KiB chunks, a third of that with these).
        row_bytes = dtype.itemsize * int(np.prod(tail, dtype=np.int64))
        rows = int(min(max(frame_rows, 1), max(1024, CHUNK_BYTES // row_bytes)))
        kw = {}
        if self.compression > 0:
            kw = dict(compression="gzip", compression_opts=self.compression, shuffle=True)
        group.create_dataset(
            name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
            chunks=(rows, *tail), **kw,
        )

    def write(self, time: float, step: int, points: np.ndarray,
              fields: dict[str, np.ndarray]) -> None:
        points, fields = prepare_frame(self.dimension, points, fields)
        layout = {name: (a.dtype, a.shape[1:]) for name, a in fields.items()}
        if self._layout is not None and layout.keys() != self._layout.keys():
            raise ValueError(
                f"fields changed between frames: {sorted(layout)} vs {sorted(self._layout)}"
            )
        if self._layout is not None:
            for name, (dtype, tail) in self._layout.items():
                if fields[name].shape[1:] != tail:
                    raise ValueError(f"field {name!r} changed shape to {fields[name].shape}")
                fields[name] = fields[name].astype(dtype, copy=False)
        n = points.shape[0]
        s, p = self._n_steps, self._n_points
        # The frame's rows are written and flushed first, NSteps advanced last: a reader (or
        # a run that dies) never sees a counted frame whose data is not on disk. Each dataset
        # is flushed explicitly: HDF5 writes a dataset's cached chunks when it is closed, and
        # h5py ignores errors there (a full disk then passed silently as frames of zeros).
        # locking=False: a reader that holds the file open (ParaView, a postprocess script,
        # `sphcli info`) must never make the run fail; the frame lock keeps readers that
        # lock (HDF5's default) out while the frame is appended (sphcli.io.framelock).
        created = self._layout is None
        need = RESERVE_BYTES + (5 * (points.nbytes + sum(a.nbytes for a in fields.values())
                                     + 16 * (n + 1))) // 4
        failure: BaseException | None = None
        with self._lock.writing():
            try:
                _reserve(self.path, need)
            except OSError as e:
                raise output_error(e, self.path, f"frame {s} not written: no room for its "
                                                 f"{need / 2**20:.2f} MiB; {_before(s)}") from e
            with _unraisable() as ignored:
                try:
                    self._write_frame(s, p, n, time, step, points, fields, layout, ignored)
                except (OSError, RuntimeError) as e:
                    # No rollback in this process: after a failed write HDF5's state is not
                    # to be trusted (measured: cutting the datasets back zeroed the frame
                    # before). NSteps was not advanced, so every reader sees the s complete
                    # frames; the rows past them are overwritten by the next writer (a
                    # resume) or ignored.
                    failure = e.with_traceback(None)  # its frames hold the failed handle
        if failure is not None:
            raise output_error(failure, self.path,
                               f"frame {s} not written; {_before(s)}") from failure
        if created:
            self._layout = layout
        self._n_steps += 1
        self._n_points += n

    def _write_frame(self, s, p, n, time, step, points, fields, layout, ignored) -> None:
        ids = np.arange(n + 1, dtype=np.int64)
        with h5py.File(self.path, "a", rdcc_nbytes=CACHE_BYTES, locking=False) as f:
            root = f["VTKHDF"]
            written: list[h5py.Dataset] = []
            try:
                if self._layout is None:
                    self._big(root, "Points", points.dtype, (3,), n)
                    for name, (dtype, tail) in layout.items():
                        self._big(root["PointData"], name, dtype, tail, n)
                    self._big(root["Vertices"], "Connectivity", np.dtype(np.int64), (), n)
                    self._big(root["Vertices"], "Offsets", np.dtype(np.int64), (), n + 1)
                self._put_frame(written, root, s, p, n, time, step, points, fields, ids)
                for ds in written:
                    ds.flush()
                f.flush()
                if ignored:  # a dataset closed early and could not write its cache
                    raise ignored[0]
                # Last, so a reader never sees a step whose data is not written yet.
                root["Steps"].attrs.modify("NSteps", np.int64(s + 1))
                f.flush()
            finally:
                written.clear()  # close the datasets before the file
                del root
        if ignored:
            raise ignored[0]

    def _put_frame(self, out, root, s, p, n, time, step, points, fields, ids) -> None:
        """Write frame s (n points from point row p) into every dataset; append them to out
        (kept open so that they can be flushed, and their errors seen, before NSteps moves)."""

        def put(ds, start, value):
            _put(ds, start, value)
            out.append(ds)

        put(root["NumberOfPoints"], s, n)
        put(root["Points"], p, points)
        for name, a in fields.items():
            put(root["PointData"][name], p, a)
        verts = root["Vertices"]
        put(verts["NumberOfCells"], s, n)
        put(verts["NumberOfConnectivityIds"], s, n)
        put(verts["Connectivity"], p, ids[:n])
        put(verts["Offsets"], p + s, ids)  # N+1 offsets per step
        for topo in TOPOLOGIES[1:]:
            g = root[topo]
            put(g["NumberOfCells"], s, 0)
            put(g["NumberOfConnectivityIds"], s, 0)
            put(g["Offsets"], s, 0)  # one 0 offset per step
        steps = root["Steps"]
        put(steps["Values"], s, float(time))
        put(steps["Step"], s, int(step))
        put(steps["PartOffsets"], s, s)
        put(steps["NumberOfParts"], s, 1)
        put(steps["PointOffsets"], s, p)
        put(steps["CellOffsets"], s, np.array([[p, 0, 0, 0]]))
        put(steps["ConnectivityIdOffsets"], s, np.array([[p, 0, 0, 0]]))

    def close(self) -> None:
        """Nothing to do: the file is closed after every frame."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _before(s: int) -> str:
    return {0: "no frame before it", 1: "the frame before it is complete"}.get(
        s, f"the {s} frames before it are complete")


def _reserve(path: pathlib.Path, nbytes: int) -> None:
    """Allocate nbytes of disk past the end of the file before HDF5 writes a frame into it.

    HDF5 appends at its end-of-allocation (the file's length when it was closed) and cuts
    the file back to what it used when it closes it, so the frame's data lands in blocks the
    file system has already given: a full disk, a quota or a file size limit (ENOSPC,
    EDQUOT, EFBIG) fails here, before the file is touched, instead of inside HDF5, whose
    state after a failed write is not to be trusted (frames of zeros, a crash at exit)."""
    fd = os.open(path, os.O_WRONLY)
    try:
        os.posix_fallocate(fd, os.fstat(fd).st_size, nbytes)
    except OSError as e:
        if e.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            raise  # else a file system that cannot reserve: HDF5's own errors remain
    finally:
        os.close(fd)


@contextlib.contextmanager
def _unraisable():
    """Collect the exceptions raised where Python cannot raise them (h5py's object
    destructors: a dataset that fails to write its chunk cache when closed) instead of
    printing them; the caller decides what they mean."""
    seen: list[BaseException] = []
    hook = sys.unraisablehook

    def collect(u):
        if u.exc_value is not None:
            seen.append(u.exc_value)

    sys.unraisablehook = collect
    try:
        yield seen
    finally:
        sys.unraisablehook = hook


def _put(ds: h5py.Dataset, start: int, value) -> None:
    """Write value at rows start.. and make start+len the dataset's exact length."""
    value = np.asarray(value, dtype=ds.dtype)
    if value.ndim == len(ds.shape) - 1:
        value = value[None]
    ds.resize(start + value.shape[0], axis=0)
    if value.shape[0]:
        ds[start:] = value
