"""Per-frame output of the rigid bodies: bodies.csv (one row per body and frame),
bodies.h5 (one group per body, datasets grown per frame) and, for ParaView, each body's
surface as a VTU polygon mesh per frame under bodies/ with a .pvd index per body."""
from __future__ import annotations

import csv
import math
import pathlib

import h5py
import numpy as np

from .atomic import OutputWriteError, output_error
from .diagnostics import cut_lines
from .framelock import FrameLock
from .vtu import cut_numbered, write_pvd, write_vtu

VTK_POLYGON = 7
VTK_LINE = 3
BODY_DIR = "bodies"


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (Shepperd's method, the stable branch)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        return np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                         (R[1, 0] - R[0, 1]) / s])
    k = int(np.argmax(np.diag(R)))
    i, j = (k + 1) % 3, (k + 2) % 3
    s = 2.0 * math.sqrt(1.0 + R[k, k] - R[i, i] - R[j, j])
    q = np.zeros(4)
    q[0] = (R[j, i] - R[i, j]) / s
    q[1 + k] = 0.25 * s
    q[1 + i] = (R[i, k] + R[k, i]) / s
    q[1 + j] = (R[j, k] + R[k, j]) / s
    return q


class BodiesWriter:
    def __init__(self, run_dir: pathlib.Path, bodies, dim: int, attrs: dict[str, str],
                 frame_times: list[float] | None = None):
        """frame_times: reopen the files of a resumed run to append after these frames
        (every later row, dataset entry and surface file goes) instead of new ones."""
        self.run_dir = pathlib.Path(run_dir)
        self.bodies = bodies  # sphcli.bodies.BodySet
        self.dim = dim
        self.attrs = attrs
        ax = "xyz"[:dim]
        self.columns = (["time", "step", "body"] + list(ax)
                        + (["angle"] if dim == 2 else ["qw", "qx", "qy", "qz"])
                        + [f"v{a}" for a in ax]
                        + (["omega"] if dim == 2 else ["omega_x", "omega_y", "omega_z"])
                        + [f"f{a}" for a in ax]
                        + (["torque"] if dim == 2 else ["torque_x", "torque_y", "torque_z"]))
        self._pvd = {s.name: [] for s in bodies.specs if s.polytope is not None}
        self._lock = FrameLock(self.run_dir / "bodies.h5")
        if frame_times is not None:
            self._reopen(frame_times)
            return
        self._csv_fh = open(self.run_dir / "bodies.csv", "w", newline="")
        self._csv = csv.writer(self._csv_fh)
        self._csv.writerow(self.columns)
        self._csv_fh.flush()
        self._h5 = h5py.File(self.run_dir / "bodies.h5", "w", locking=False)
        for k, v in attrs.items():
            self._h5.attrs[k] = v
        for s in bodies.specs:
            g = self._h5.create_group(s.name)
            g.attrs["role"] = "container" if s.container else "obstacle"
            g.attrs["motion"] = s.motion.kind
            if s.free:
                g.attrs["mass"] = s.motion.mass
                g.attrs["inertia"] = s.motion.inertia
            for name, tail in (("time", ()), ("position", (dim,)), ("rotation", (dim, dim)),
                               ("velocity", (dim,)), ("angular_velocity", (3,)),
                               ("force", (dim,)), ("torque", (3,))):
                g.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail,
                                 dtype="f8", chunks=(64,) + tail)
        (self.run_dir / BODY_DIR).mkdir(exist_ok=True)

    def _reopen(self, frame_times: list[float]) -> None:
        keep = len(frame_times)
        specs = self.bodies.specs
        cut_lines(self.run_dir / "bodies.csv", 1 + keep * len(specs), ",".join(self.columns))
        self._csv_fh = open(self.run_dir / "bodies.csv", "a", newline="")
        self._csv = csv.writer(self._csv_fh)
        self._h5 = h5py.File(self.run_dir / "bodies.h5", "a", locking=False)
        for s in specs:
            g = self._h5[s.name]
            if g["time"].shape[0] < keep:
                raise ValueError(f"{self.run_dir / 'bodies.h5'}: {s.name} holds "
                                 f"{g['time'].shape[0]} frames, the checkpoint {keep}")
            for ds in g.values():
                ds.resize(keep, axis=0)
        self._h5.flush()
        for name, entries in self._pvd.items():
            entries += [(float(t), f"{BODY_DIR}/{name}_{k:06d}.vtu")
                        for k, t in enumerate(frame_times)]
            cut_numbered(self.run_dir / BODY_DIR, name, keep)
            write_pvd(self.run_dir / BODY_DIR / f"{name}.pvd",
                      [(t, pathlib.Path(r).name) for t, r in entries], self.attrs)

    def write(self, time: float, step: int) -> None:
        try:
            self._write(time, step)
        except OutputWriteError:
            raise
        except (OSError, RuntimeError) as e:
            raise output_error(e, self.run_dir / "bodies.h5",
                               f"bodies at t = {time:g} s not written") from e

    def _write(self, time: float, step: int) -> None:
        # Under the frame lock: `sphcli info` reads bodies.h5 while the run appends to it
        # (sphcli.io.framelock).
        with self._lock.writing():
            self._write_locked(time, step)

    def _write_locked(self, time: float, step: int) -> None:
        b = self.bodies
        force, torque = b.frame_loads()
        written = []  # kept open to be flushed: h5py drops errors in a dataset's destructor
        for k, s in enumerate(b.specs):
            p = b.poses[k]
            orient = [p.angle] if self.dim == 2 else list(_quaternion(p.R))
            w = [p.omega[2]] if self.dim == 2 else list(p.omega)
            tq = [torque[k][2]] if self.dim == 2 else list(torque[k])
            self._csv.writerow([repr(float(time)), step, s.name]
                               + [repr(float(x)) for x in (*p.X, *orient, *p.V, *w,
                                                           *force[k], *tq)])
            g = self._h5[s.name]
            n = g["time"].shape[0]
            for name, value in (("time", time), ("position", p.X), ("rotation", p.R),
                                ("velocity", p.V), ("angular_velocity", p.omega),
                                ("force", force[k]), ("torque", torque[k])):
                ds = g[name]
                ds.resize(n + 1, axis=0)
                ds[n] = value
                written.append(ds)
            if s.name in self._pvd:
                self._surface(k, s, time, step)
        try:
            self._csv_fh.flush()
        except OSError as e:
            raise output_error(e, self.run_dir / "bodies.csv", "row not written") from e
        for ds in written:
            ds.flush()
        written.clear()
        self._h5.flush()

    def _surface(self, k, s, time, step):
        verts = self.bodies.world_vertices(k)
        pts = np.zeros((verts.shape[0], 3), dtype="<f8")
        pts[:, :self.dim] = verts
        faces = s.polytope.faces
        if s.polytope.open and self.dim == 2:  # an open wall: its segments, not a polygon
            loop = faces[0]
            faces = tuple((a, b) for a, b in zip(loop[:-1], loop[1:]))
            cell = VTK_LINE
        else:
            cell = VTK_POLYGON
        conn = np.array([i for f in faces for i in f], dtype="<i8")
        offs = np.cumsum([len(f) for f in faces]).astype("<i8")
        types = np.full(len(faces), cell, dtype=np.uint8)
        entries = self._pvd[s.name]
        rel = f"{BODY_DIR}/{s.name}_{len(entries):06d}.vtu"
        write_vtu(self.run_dir / rel, pts, {}, {"TimeValue": np.array([time], dtype="<f8"),
                                                "Step": np.array([step], dtype="<i8")},
                  (conn, offs, types))
        entries.append((float(time), rel))
        write_pvd(self.run_dir / BODY_DIR / f"{s.name}.pvd",
                  [(t, pathlib.Path(r).name) for t, r in entries], self.attrs)

    def close(self) -> None:
        if not self._csv_fh.closed:
            self._csv_fh.close()
        if self._h5.id.valid:
            self._h5.close()
