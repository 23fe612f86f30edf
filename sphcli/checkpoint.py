"""Checkpoints: the complete state of a run, to carry it on after a kill, a Ctrl-C, an I/O
failure or its end (`sphcli run --resume RUN_DIR`, sphcli.simulation.resume_run).

What a checkpoint holds (RUN_DIR/checkpoint.h5, an HDF5 file):

- the particle arrays in their slot order (the cell order of the last sort: the order of
  every sum, so a resumed run adds in the same order): pos, vel, rho, kind, ids and, with
  the transport velocity, dvt;
- the work arrays a step reads before it recomputes them: the accelerations (acc, with the
  velocity-Verlet integrator computed from the half-step velocities, so not recomputable),
  aux (pressure and its factors), near and the transport push accb, and whether the
  solver holds them (have_forces);
- the bodies' poses (X, R, V, omega, angle), free 3D bodies' angular momentum L, the loads
  accumulated since the last frame (impulse, angular impulse, elapsed time, the last mean
  force and torque) and the penetration counts;
- a scheme's own state between steps (Solver.scheme_state: none for WCSPH; DFSPH's warm
  starts, pressure impulses and solver statistics since the last frame);
- the clock (t, steps, the last dt) and the run loop's counters (frames, probe samples, the
  next frame, sample and checkpoint indices, the frame times for the VTU indexes);
- the case's identity: a hash of the resolved case with time.end left out (the one key a
  resume may change, with --end-time) and of the motion schedules it reads; the case's
  name, the threads and sphcli's version. No random numbers are drawn after the initial
  state (particles.jitter uses particles.seed once), so there is no generator state to
  save.

Everything else a solver holds is rebuilt from the case: the neighbour grid, lists and
their capacity (which changes no result), the passes' scratch arrays.

Writing is atomic and keeps the one before: the new file is written as checkpoint.h5.tmp,
fsynced, the current checkpoint.h5 renamed to checkpoint.prev.h5, the new one renamed to
checkpoint.h5 and the directory fsynced. A SHA-256 of every array and of the metadata is
stored inside; reading checks it, and a checkpoint that fails (torn, truncated, edited) is
refused with the reason, the previous one used instead.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sphcli import __version__
from sphcli.case import Case, case_to_toml

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.h5"
PREVIOUS = "checkpoint.prev.h5"
TEMPORARY = "checkpoint.h5.tmp"
FILES = (CHECKPOINT, PREVIOUS, TEMPORARY)
FORMAT = 1  # bumped when the layout changes; an other one is refused

# Solver arrays saved by name: the state (sphcli.particles.ParticleState) and the passes'
# arrays that a step reads before recomputing them.
STATE_ARRAYS = ("pos", "vel", "rho", "kind", "ids", "dvt")
WORK_ARRAYS = ("acc", "aux", "near", "accb")
BODY_ARRAYS = ("impulse", "angular_impulse", "last_force", "last_torque")


class CheckpointError(Exception):
    """No usable checkpoint, or one that does not belong to this run (the message says
    which file and why)."""


@dataclass
class Checkpoint:
    path: Path
    meta: dict
    arrays: dict[str, np.ndarray]

    @property
    def t(self) -> float:
        return self.meta["t"]

    @property
    def steps(self) -> int:
        return self.meta["steps"]


def case_identity(case: Case) -> str:
    """SHA-256 of the resolved case with time.end left out, and of the files it reads
    (motion schedules): what a resumed run must share with the checkpoint's."""
    neutral = dataclasses.replace(case, time=dataclasses.replace(case.time, end=1.0))
    h = hashlib.sha256(case_to_toml(neutral).encode())
    for b in case.bodies:
        if b.motion.file is not None:
            try:
                h.update(Path(b.motion.file).read_bytes())
            except OSError as e:
                raise CheckpointError(f"{b.motion.file}: cannot read ({e.strerror})") from None
    return h.hexdigest()


# --- capture and restore -------------------------------------------------------------------

def capture(sim) -> tuple[dict, dict[str, np.ndarray]]:
    """The metadata and arrays of a Simulation at a step boundary (sim.at_boundary)."""
    s = sim.solver
    arrays: dict[str, np.ndarray] = {}
    for name in STATE_ARRAYS:
        a = getattr(s.state, name)
        if a is not None:
            arrays[f"state/{name}"] = a
    for name in WORK_ARRAYS:
        a = getattr(s.passes, name)
        if a is not None:
            arrays[f"work/{name}"] = a
    meta = {
        "format": FORMAT, "sphcli_version": __version__, "case": sim.case.meta.name,
        "case_identity": case_identity(sim.case), "t_end": sim.t_end,
        "threads": sim.threads, "particles": s.n, "dimension": s.model.dim,
        "status": sim.status, "t": s.state.t, "steps": s.state.steps, "dt": s.state.dt,
        "have_forces": bool(s._have_forces), "penetrations": int(s.penetrations),
        "vmax": float(s.vmax), "amax": float(s.amax),
        "frames": sim.frames, "samples": sim.samples, "k_out": sim.k_out,
        "k_sample": sim._k_sample, "k_checkpoint": sim.k_checkpoint,
        "last_frame_t": sim.last_frame_t, "frame_times": list(sim.frame_times),
    }
    # a scheme's own state between steps (DFSPH: the warm starts; sphcli.schemes)
    scheme_arrays, scheme_meta = s.scheme_state()
    for name, a in scheme_arrays.items():
        arrays[f"scheme/{name}"] = a
    meta["scheme"] = scheme_meta
    b = s.bodies
    if b is not None:
        B = len(b.specs)
        arrays["bodies/X"] = np.array([p.X for p in b.poses]).reshape(B, b.dim)
        arrays["bodies/R"] = np.array([p.R for p in b.poses]).reshape(B, b.dim, b.dim)
        arrays["bodies/V"] = np.array([p.V for p in b.poses]).reshape(B, b.dim)
        arrays["bodies/omega"] = np.array([p.omega for p in b.poses]).reshape(B, 3)
        arrays["bodies/angle"] = np.array([p.angle for p in b.poses], dtype=np.float64)
        arrays["bodies/L"] = np.array([np.zeros(3) if L is None else L for L in b.L])
        arrays["bodies/has_L"] = np.array([L is not None for L in b.L], dtype=np.uint8)
        for name in BODY_ARRAYS:
            arrays[f"bodies/{name}"] = getattr(b, name)
        meta["bodies"] = {"names": [sp.name for sp in b.specs], "elapsed": b.elapsed,
                          "penetrations": int(b.penetrations)}
    return meta, arrays


def restore(sim, ck: Checkpoint) -> None:
    """Put a checkpoint's state into sim.solver (built from the case) and sim's counters.

    The arrays go back in their slot order. If the solver held its forces, they are
    computed again (the grid sort of particles already in cell order keeps the order; the
    lists, the split and the scratch arrays are rebuilt) and then replaced by the saved
    ones, which may not be recomputable (velocity Verlet's come from the half-step
    velocities)."""
    s, m, a = sim.solver, ck.meta, ck.arrays
    st = s.state
    for name in STATE_ARRAYS:
        key = f"state/{name}"
        if (key in a) != (getattr(st, name) is not None):
            raise CheckpointError(f"{ck.path}: state array {name!r} does not match the case")
        if key in a:
            _into(getattr(st, name), a[key], ck.path, key)
    st.t, st.steps, st.dt = float(m["t"]), int(m["steps"]), float(m["dt"])
    s.penetrations, s.vmax, s.amax = int(m["penetrations"]), float(m["vmax"]), float(m["amax"])
    b = s.bodies
    if (b is None) != ("bodies" not in m):
        raise CheckpointError(f"{ck.path}: the bodies do not match the case")
    if b is not None:
        if m["bodies"]["names"] != [sp.name for sp in b.specs]:
            raise CheckpointError(f"{ck.path}: the bodies do not match the case")
        for k, p in enumerate(b.poses):
            p.X = a["bodies/X"][k].copy()
            p.R = a["bodies/R"][k].copy()
            p.V = a["bodies/V"][k].copy()
            p.omega = a["bodies/omega"][k].copy()
            p.angle = float(a["bodies/angle"][k])
            b.L[k] = a["bodies/L"][k].copy() if a["bodies/has_L"][k] else None
        for name in BODY_ARRAYS:
            _into(getattr(b, name), a[f"bodies/{name}"], ck.path, f"bodies/{name}")
        b.elapsed = float(m["bodies"]["elapsed"])
        b.penetrations = int(m["bodies"]["penetrations"])
        b._pack()
    if m["have_forces"]:
        ids = st.ids.copy()
        s.compute()
        if not np.array_equal(ids, st.ids):  # cannot happen: a stable sort of sorted slots
            raise CheckpointError(f"{ck.path}: the particles are not in the grid's order")
        for name in WORK_ARRAYS:
            key = f"work/{name}"
            if key in a:
                _into(getattr(s.passes, name), a[key], ck.path, key)
        if not st.continuity:  # summation density: recomputed, saved: the same numbers
            _into(st.rho, a["state/rho"], ck.path, "state/rho")
    s._have_forces = bool(m["have_forces"])
    s.restore_scheme_state({k[7:]: v for k, v in a.items() if k.startswith("scheme/")},
                           m.get("scheme", {}), ck.path)
    sim.frames, sim.samples = int(m["frames"]), int(m["samples"])
    sim.k_out, sim._k_sample = int(m["k_out"]), int(m["k_sample"])
    sim.k_checkpoint = int(m["k_checkpoint"])
    sim.last_frame_t = float(m["last_frame_t"])
    sim.frame_times = [float(x) for x in m["frame_times"]]


def _into(dst: np.ndarray, src: np.ndarray, path: Path, key: str) -> None:
    if dst.shape != src.shape or dst.dtype != src.dtype:
        raise CheckpointError(f"{path}: {key}: shape {src.shape} {src.dtype}, the case's "
                              f"{dst.shape} {dst.dtype}")
    dst[...] = src


# --- the file ------------------------------------------------------------------------------

def _digest(meta_text: str, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256(meta_text.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write(run_dir: Path, meta: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write a checkpoint atomically (see the module's doc); the current one becomes
    checkpoint.prev.h5. Returns the path of the new checkpoint."""
    run_dir = Path(run_dir)
    tmp, path, prev = run_dir / TEMPORARY, run_dir / CHECKPOINT, run_dir / PREVIOUS
    meta_text = json.dumps(meta, sort_keys=True)  # floats as repr: exact; NaN allowed
    digest = _digest(meta_text, arrays)
    with h5py.File(tmp, "w", locking=False) as f:
        f.attrs["sphcli_checkpoint"] = np.int64(FORMAT)
        f.attrs["meta"] = meta_text
        f.attrs["sha256"] = digest
        for name, a in arrays.items():
            f.create_dataset(name, data=np.ascontiguousarray(a))
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    if path.exists():
        os.replace(path, prev)
    os.replace(tmp, path)
    _fsync_dir(run_dir)
    return path


def read(path: Path) -> Checkpoint:
    """One checkpoint file, its checksum verified; CheckpointError says what is wrong."""
    path = Path(path)
    try:
        with h5py.File(path, "r", locking=False) as f:
            fmt = int(f.attrs.get("sphcli_checkpoint", -1))
            if fmt != FORMAT:
                raise CheckpointError(f"{path}: not a sphcli checkpoint of format {FORMAT} "
                                      f"(found {fmt})")
            meta_text = str(f.attrs["meta"])
            stored = str(f.attrs["sha256"])
            arrays: dict[str, np.ndarray] = {}

            def grab(name, obj):
                if isinstance(obj, h5py.Dataset):
                    arrays[name] = obj[()]

            f.visititems(grab)
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:
        raise CheckpointError(f"{path}: unreadable ({e})") from None
    if _digest(meta_text, arrays) != stored:
        raise CheckpointError(f"{path}: corrupt (its SHA-256 checksum does not match)")
    try:
        meta = json.loads(meta_text)
    except ValueError as e:
        raise CheckpointError(f"{path}: corrupt metadata ({e})") from None
    return Checkpoint(path, meta, arrays)


def load(run_dir: Path) -> Checkpoint:
    """The newest usable checkpoint of a run directory: checkpoint.h5, else (with a warning
    naming what is wrong with it) checkpoint.prev.h5. CheckpointError if neither is."""
    run_dir = Path(run_dir)
    errors = []
    for name in (CHECKPOINT, PREVIOUS):
        p = run_dir / name
        if not p.exists():
            continue
        try:
            ck = read(p)
        except CheckpointError as e:
            errors.append(str(e))
            continue
        if errors:
            log.warning(f"{errors[0]}; using the previous checkpoint {name} "
                        f"(t = {ck.t:.6g} s, step {ck.steps})")
        return ck
    if not errors:
        raise CheckpointError(f"{run_dir}: no checkpoint ({CHECKPOINT}): the run wrote none "
                              f"(it was killed before its first one, or it is not a run "
                              f"directory)")
    raise CheckpointError("; ".join(errors) + ": no usable checkpoint left")


def peek(run_dir: Path) -> dict | None:
    """The metadata of the newest checkpoint file of a run directory that opens (checksum
    not verified: a quick look, e.g. for a sweep's plan), or None."""
    for name in (CHECKPOINT, PREVIOUS):
        meta = peek_file(Path(run_dir) / name)
        if meta is not None:
            return meta
    return None


def peek_file(path: Path) -> dict | None:
    """The metadata of one checkpoint file (checksum not verified), or None if it does not
    open or holds none."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            meta = json.loads(str(f.attrs["meta"]))
    except (OSError, KeyError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def check_case(ck: Checkpoint, case: Case) -> None:
    """Refuse a case other than the checkpoint's (time.end aside)."""
    if ck.meta["case_identity"] != case_identity(case):
        raise CheckpointError(f"{ck.path}: was written for another case than "
                              f"{ck.path.parent / 'case.toml'} (only time.end may change, "
                              f"with --end-time)")


def next_index(t: float, every: float) -> int:
    """The smallest k >= 1 with k * every > t (the next time on the grid every)."""
    k = max(1, int(t // every) if math.isfinite(t) else 1)
    while k * every <= t:
        k += 1
    while k > 1 and (k - 1) * every > t:
        k -= 1
    return k
