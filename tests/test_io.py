"""Particle/diagnostics output: our files must read back identically with VTK's own readers
(what ParaView uses), with meshio, and with sphcli's readers, after every single frame."""

from __future__ import annotations

import h5py
import meshio
import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
from vtkmodules.vtkIOHDF import vtkHDFReader
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from sphcli.io import (
    WRITERS,
    DiagnosticsCSV,
    VTKHDFWriter,
    VTUWriter,
    framelock,
    read_diagnostics,
    read_pvd,
    read_vtkhdf,
)
from sphcli.io import vtkhdf as vtkhdf_module

ATTRS = {"case": "dam_break", "sphcli_version": "0.1.0", "threads": "2"}


def make_frames(dim, counts=(50, 37, 64), seed=0):
    rng = np.random.default_rng(seed + dim)
    frames = []
    for k, n in enumerate(counts):
        frames.append(dict(
            time=0.125 * k + 0.01,
            step=100 * k + 3,
            points=rng.random((n, dim)),
            fields={
                "velocity": rng.standard_normal((n, dim)).astype(np.float32),
                "density": 1000 + rng.random(n),
                "material": rng.integers(0, 3, n).astype(np.int32),
            },
        ))
    return frames


def pad3(a):
    a = np.asarray(a)
    if a.ndim == 1 or a.shape[1] == 3:
        return a
    return np.hstack([a, np.zeros((a.shape[0], 3 - a.shape[1]), a.dtype)])


def check_frame(points, fields, expected):
    n = expected["points"].shape[0]
    assert points.shape == (n, 3)
    np.testing.assert_array_equal(points, pad3(expected["points"]))
    assert set(fields) == set(expected["fields"])
    for name, want in expected["fields"].items():
        got = fields[name]
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, pad3(want), err_msg=name)


def vtkhdf_read_all(path):
    """Step through the file with vtkHDFReader: list of (time, points, fields)."""
    reader = vtkHDFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    info = reader.GetOutputInformation(0)
    times = list(info.Get(SDDP.TIME_STEPS())) if info.Has(SDDP.TIME_STEPS()) else [None]
    out = []
    for t in times:
        if t is None:
            reader.Update()  # one step: VTK treats the file as static
        else:
            reader.UpdateTimeStep(t)
        poly = reader.GetOutput()
        n = poly.GetNumberOfPoints()
        assert poly.GetNumberOfVerts() == n
        assert poly.GetNumberOfCells() == n  # vertices only
        pd = poly.GetPointData()
        fields = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)).copy()
                  for i in range(pd.GetNumberOfArrays())}
        points = vtk_to_numpy(poly.GetPoints().GetData()).copy() if n else np.zeros((0, 3))
        out.append((t, points, fields))
    return out


@pytest.mark.parametrize("compression", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_vtkhdf_read_by_vtk_after_every_frame(tmp_path, dim, compression):
    frames = make_frames(dim)
    writer = VTKHDFWriter(tmp_path, dim, ATTRS, compression=compression)
    path = tmp_path / "particles.vtkhdf"
    for k, fr in enumerate(frames):
        writer.write(fr["time"], fr["step"], fr["points"], fr["fields"])
        # Every finished frame must be readable right away (a crash after it keeps it).
        got = vtkhdf_read_all(path)
        if k == 0:
            assert len(got) == 1
        else:
            assert len(got) == k + 1
            np.testing.assert_allclose([t for t, _, _ in got], [f["time"] for f in frames[: k + 1]])
        for (_, points, fields), want in zip(got, frames):
            check_frame(points, fields, want)
    writer.close()
    writer.close()  # no-op safe


@pytest.mark.parametrize("dim", [2, 3])
def test_read_vtkhdf_matches_written(tmp_path, dim):
    frames = make_frames(dim)
    with VTKHDFWriter(tmp_path, dim, ATTRS) as writer:
        for fr in frames:
            writer.write(fr["time"], fr["step"], fr["points"], fr["fields"])
    run = read_vtkhdf(tmp_path / "particles.vtkhdf")
    assert run.n_frames == 3
    np.testing.assert_array_equal(run.times, [f["time"] for f in frames])
    np.testing.assert_array_equal(run.steps, [f["step"] for f in frames])
    assert run.steps.dtype.kind == "i"
    assert sorted(run.field_names) == ["density", "material", "velocity"]
    for key, value in ATTRS.items():
        assert run.attrs[key] == value
    assert run.dimension == dim
    for k in (2, 0, 1):  # any order: each frame read on its own
        check_frame(*run.frame(k), frames[k])
    check_frame(*run.frame(-1), frames[-1])
    with pytest.raises(IndexError):
        run.frame(3)


def test_vtkhdf_frames_across_chunk_boundaries(tmp_path, monkeypatch):
    # Force small chunks so frames start and end inside chunks and span several of them.
    monkeypatch.setattr(vtkhdf_module, "CHUNK_BYTES", 4096)
    frames = make_frames(3, counts=(3000, 1500, 2600))
    writer = VTKHDFWriter(tmp_path, 3, ATTRS)
    for fr in frames:
        writer.write(fr["time"], fr["step"], fr["points"], fr["fields"])
    got = vtkhdf_read_all(tmp_path / "particles.vtkhdf")
    assert len(got) == 3
    run = read_vtkhdf(tmp_path / "particles.vtkhdf")
    for k, want in enumerate(frames):
        check_frame(*got[k][1:], want)
        check_frame(*run.frame(k), want)


def test_vtkhdf_rejects_changed_fields_and_keeps_file_valid(tmp_path):
    frames = make_frames(2)
    writer = VTKHDFWriter(tmp_path, 2, ATTRS)
    writer.write(frames[0]["time"], frames[0]["step"], frames[0]["points"], frames[0]["fields"])
    bad = dict(frames[1]["fields"], extra=np.zeros(len(frames[1]["points"])))
    with pytest.raises(ValueError):
        writer.write(frames[1]["time"], frames[1]["step"], frames[1]["points"], bad)
    with pytest.raises(ValueError):
        writer.write(0.0, 0, np.zeros((4, 3)), {})  # 3D points in a 2D run
    with pytest.raises(ValueError):
        writer.write(0.0, 0, np.zeros((4, 2)), dict(frames[0]["fields"]))  # wrong field length
    writer.write(frames[1]["time"], frames[1]["step"], frames[1]["points"], frames[1]["fields"])
    got = vtkhdf_read_all(tmp_path / "particles.vtkhdf")
    assert len(got) == 2
    for (_, points, fields), want in zip(got, frames):
        check_frame(points, fields, want)


def vtu_read_vtk(path):
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    n = grid.GetNumberOfPoints()
    assert grid.GetNumberOfCells() == n
    assert all(grid.GetCellType(i) == 1 for i in range(n))  # VTK_VERTEX
    pd = grid.GetPointData()
    fields = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)).copy()
              for i in range(pd.GetNumberOfArrays())}
    fd = grid.GetFieldData()
    field_data = {fd.GetArrayName(i): vtk_to_numpy(fd.GetArray(i)).copy()
                  for i in range(fd.GetNumberOfArrays())}
    return vtk_to_numpy(grid.GetPoints().GetData()).copy(), fields, field_data


@pytest.mark.parametrize("dim", [2, 3])
def test_vtu_and_pvd(tmp_path, dim):
    frames = make_frames(dim)
    writer = VTUWriter(tmp_path, dim, ATTRS)
    assert read_pvd(tmp_path / "particles.pvd") == []
    for k, fr in enumerate(frames):
        writer.write(fr["time"], fr["step"], fr["points"], fr["fields"])
        listed = read_pvd(tmp_path / "particles.pvd")
        assert [t for t, _ in listed] == [f["time"] for f in frames[: k + 1]]
        assert [p.name for _, p in listed] == [f"particles_{i:06d}.vtu" for i in range(k + 1)]
        assert all(p.parent == (tmp_path / "vtu").resolve() for _, p in listed)
    writer.close()
    assert not list(tmp_path.rglob("*.tmp"))
    for (t, path), want in zip(read_pvd(tmp_path / "particles.pvd"), frames):
        points, fields, field_data = vtu_read_vtk(path)
        check_frame(points, fields, want)
        assert field_data["TimeValue"][0] == t
        assert field_data["Step"][0] == want["step"]

        mesh = meshio.read(path)
        n = want["points"].shape[0]
        np.testing.assert_array_equal(mesh.cells_dict["vertex"].ravel(), np.arange(n))
        check_frame(mesh.points, mesh.point_data, want)


def test_writers_registry(tmp_path):
    assert WRITERS == {"vtkhdf": VTKHDFWriter, "vtu": VTUWriter}
    fr = make_frames(3, counts=(10,))[0]
    for name, cls in WRITERS.items():
        writer = cls(tmp_path / name, 3, ATTRS)
        writer.write(fr["time"], fr["step"], fr["points"], fr["fields"])
        writer.close()
    assert (tmp_path / "vtkhdf" / "particles.vtkhdf").is_file()
    assert (tmp_path / "vtu" / "particles.pvd").is_file()


def test_diagnostics_csv_round_trip(tmp_path):
    path = tmp_path / "diag" / "diagnostics.csv"
    columns = ["step", "time", "dt", "kinetic_energy", "n_particles"]
    rows = [
        {"step": 0, "time": 0.0, "dt": 1e-4, "kinetic_energy": 0.0, "n_particles": 1000},
        {"step": 100, "time": 0.1 / 3, "dt": np.float64(2.5e-4), "kinetic_energy": 1.2345678901234567e-3,
         "n_particles": np.int64(999)},
        {"step": 200, "time": 0.2, "dt": 3e-4, "kinetic_energy": 7.0, "n_particles": 998},
    ]
    diag = DiagnosticsCSV(path, columns)
    diag.write(rows[0])
    diag.write(rows[1])
    # Rows must be on disk before close (a running or crashed simulation).
    partial = read_diagnostics(path)
    assert list(partial["step"]) == [0, 100]
    diag.write(rows[2])
    with pytest.raises(KeyError):
        diag.write({"step": 1, "bogus": 2})
    diag.close()
    diag.close()
    got = read_diagnostics(path)
    assert list(got) == columns
    for c in columns:
        np.testing.assert_array_equal(got[c], [r[c] for r in rows])  # floats round-trip exactly
    assert got["step"].dtype == np.int64
    assert got["n_particles"].dtype == np.int64
    assert got["time"].dtype == np.float64


def test_vtkhdf_writer_not_blocked_by_an_open_reader(tmp_path, monkeypatch, caplog):
    """A reader holding the file (ParaView, `sphcli info`) must never make a run fail: the
    writer waits for its shared lock once, briefly, says so, then writes without waiting."""
    import subprocess
    import sys
    import textwrap

    monkeypatch.setattr(framelock, "WAIT_S", 0.2)
    w = VTKHDFWriter(tmp_path, 2, {})
    pts = np.random.default_rng(0).random((50, 2))
    fields = {"density": np.ones(50)}
    w.write(0.0, 0, pts, fields)
    # Another process opens the file with HDF5's default locking and keeps it open.
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import h5py, sys, time
        f = h5py.File({str(tmp_path / "particles.vtkhdf")!r}, "r")
        print("open", flush=True)
        time.sleep(600)  # killed below; long enough to outlast the writes on any machine
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        w.write(0.1, 1, pts, fields)
        w.write(0.2, 2, pts, fields)
    finally:
        holder.kill()
        holder.wait()
    assert read_vtkhdf(tmp_path / "particles.vtkhdf").n_frames == 3
    assert w._lock.unlocked_frames == 2 and not w._lock._patient
    said = [r.getMessage() for r in caplog.records if "holds the file open" in r.getMessage()]
    assert len(said) == 1 and "particles.vtkhdf" in said[0]  # once, not per frame
    w.write(0.3, 3, pts, fields)  # the reader has gone: locked again, patient again
    assert w._lock.unlocked_frames == 2 and w._lock._patient


def test_reader_waits_for_the_frame_being_written(tmp_path):
    """While the writer holds its frame lock, sphcli's reader retries instead of reading
    the file half-written; it reads once the lock is released."""
    import threading

    w = VTKHDFWriter(tmp_path, 2, {})
    w.write(0.0, 0, np.zeros((5, 2)), {"density": np.ones(5)})
    inside, release = threading.Event(), threading.Event()

    def hold():
        with w._lock.writing() as held:
            assert held
            inside.set()
            release.wait(30)

    t = threading.Thread(target=hold)
    t.start()
    try:
        assert inside.wait(30)
        with pytest.raises(OSError, match="lock"):  # what a non-retrying reader meets
            h5py.File(tmp_path / "particles.vtkhdf", "r")
        with pytest.raises(framelock.FrameBeingWritten, match="in writing for over 0.1 s"):
            with framelock.reading(tmp_path / "particles.vtkhdf", wait_s=0.1):
                pass  # a writer stopped mid-frame: the reader gives up, saying why
        threading.Timer(0.3, release.set).start()
        run = read_vtkhdf(tmp_path / "particles.vtkhdf")  # retries until released
        assert release.is_set() and run.n_frames == 1
    finally:
        release.set()
        t.join()


def test_live_reads_never_see_a_half_written_frame(tmp_path):
    """A writer in another process appends frames as fast as it can while this one reads
    the index and the last frame again and again: every read succeeds and frame k holds
    exactly what was written as frame k (without the frame lock this failed with HDF5's
    "addr overflow" within a few hundred reads)."""
    import subprocess
    import sys
    import textwrap

    n_frames, n = 300, 2000
    writer = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import numpy as np
        from sphcli.io import VTKHDFWriter
        w = VTKHDFWriter({str(tmp_path)!r}, 2, {{}})
        for k in range({n_frames}):
            w.write(0.01 * k, k, np.full(({n}, 2), float(k)), {{"density": np.full({n}, k)}})
            if k == 0:
                print("first", flush=True)
    """)], stdout=subprocess.PIPE, text=True)
    reads = 0
    try:
        assert writer.stdout.readline().strip() == "first"
        while writer.poll() is None or reads == 0:
            run = read_vtkhdf(tmp_path / "particles.vtkhdf")
            k = run.n_frames - 1
            points, fields = run.frame(k)
            assert points.shape == (n, 3) and np.all(points[:, :2] == k), k
            assert np.all(fields["density"] == k) and run.times[k] == 0.01 * k
            reads += 1
    finally:
        writer.kill()
        writer.wait()
    assert read_vtkhdf(tmp_path / "particles.vtkhdf").n_frames == n_frames


def test_bodies_file_is_read_under_the_frame_lock(tmp_path, monkeypatch):
    """bodies.h5 is appended to while `sphcli info` reads it: the body writer holds the
    frame lock around each append, the run-directory reader waits for it."""
    from sphcli.io.rundir import Run

    (tmp_path / "run.json").write_text("{}")
    with h5py.File(tmp_path / "bodies.h5", "w") as f:
        g = f.create_group("paddle")
        g.attrs["role"], g.attrs["motion"] = "obstacle", "oscillation"
        g["time"] = np.zeros(3)
    run = Run(tmp_path)
    assert run.bodies() == {"paddle": {"role": "obstacle", "motion": "oscillation",
                                       "frames": 3}}
    monkeypatch.setattr(framelock, "READ_WAIT_S", 0.1)
    with framelock.FrameLock(tmp_path / "bodies.h5").writing() as held:
        assert held
        with pytest.raises(framelock.FrameBeingWritten):
            run.bodies()


def test_frame_lock_on_a_file_system_without_flock(tmp_path, monkeypatch):
    """Where flock is not supported (ENOLCK: some network file systems) frames are written
    and read unlocked, as before the lock, instead of failing."""
    import errno
    import fcntl

    w = VTKHDFWriter(tmp_path, 2, {})

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    w.write(0.0, 0, np.zeros((4, 2)), {"density": np.ones(4)})
    assert read_vtkhdf(tmp_path / "particles.vtkhdf").n_frames == 1
    assert w._lock.unlocked_frames == 0  # not counted as a frame written past a reader

    def broken(fd, op):
        raise OSError(errno.EBADF, "Bad file descriptor")

    monkeypatch.setattr(fcntl, "flock", broken)
    with pytest.raises(OSError, match="Bad file descriptor"):
        read_vtkhdf(tmp_path / "particles.vtkhdf")  # any other error is not hidden
