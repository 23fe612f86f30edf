"""`sphcli export`: a run's particles.vtkhdf rewritten as VTU + .pvd and as XDMF, read back with
readers that share no code with sphcli (meshio, VTK's XML and Xdmf readers, h5py on the
source): every frame's points, every field, the times and the frame count must be equal to the
VTKHDF's exactly. Also the refusals (exit 2, one line, nothing replaced) and the run-log note."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
from meshio.xdmf import TimeSeriesReader
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from sphcli.io import FORMATS, WRITERS, FrameWriter, VTKHDFWriter, output_note
from sphcli.io.export import ExportError, export_run, parse_frames
from ttyrun import run_on_tty

ROOT = Path(__file__).resolve().parents[1]
CASE_2D = ROOT / "cases" / "dam_break_2d.toml"


def sphcli(*args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def error_line(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("sphcli: error: "), proc.stderr
    return lines[0]


# -- the source, read with h5py straight from the VTKHDF layout (not sphcli's reader) ------

def vtkhdf_frames(path):
    """[(time, step, points (N, 3), {field: array})] of a temporal VTKHDF PolyData file."""
    with h5py.File(path, "r") as f:
        root = f["VTKHDF"]
        steps = root["Steps"]
        n_steps = int(steps.attrs["NSteps"])
        out = []
        for s in range(n_steps):
            p0 = int(steps["PointOffsets"][s])
            n = int(root["NumberOfPoints"][s])
            fields = {k: root["PointData"][k][p0:p0 + n] for k in root["PointData"]}
            out.append((float(steps["Values"][s]), int(steps["Step"][s]),
                        root["Points"][p0:p0 + n], fields))
    return out


def assert_same(points, fields, ref_points, ref_fields, dtypes=True):
    np.testing.assert_array_equal(points, ref_points)
    assert set(fields) == set(ref_fields)
    for name, want in ref_fields.items():
        got = np.asarray(fields[name])
        if want.ndim == 1 and got.ndim == 2 and got.shape[1] == 1:
            got = got[:, 0]
        assert got.shape == want.shape, name
        if dtypes:
            assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)


# -- independent readers of the exports -------------------------------------------------

def pvd_entries(path):
    root = ET.parse(path).getroot()
    return [(float(ds.get("timestep")), path.parent / ds.get("file")) for ds in root.iter("DataSet")]


def vtk_xml_read(path):
    r = vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    r.Update()
    g = r.GetOutput()
    pd = g.GetPointData()
    fields = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)).copy()
              for i in range(pd.GetNumberOfArrays())}
    assert g.GetNumberOfCells() == g.GetNumberOfPoints()  # a vertex per particle
    return vtk_to_numpy(g.GetPoints().GetData()).copy(), fields


def vtk_xdmf_read(path):
    """[(time, points, fields)] stepping VTK's Xdmf reader (ParaView's "XDMF Reader")."""
    r = vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(SDDP.TIME_STEPS())
    out = []
    for t in times:
        r.UpdateTimeStep(t)
        g = r.GetOutputDataObject(0)
        assert g.GetNumberOfCells() == g.GetNumberOfPoints()
        pd = g.GetPointData()
        fields = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)).copy()
                  for i in range(pd.GetNumberOfArrays())}
        out.append((t, vtk_to_numpy(g.GetPoints().GetData()).copy(), fields))
    return out


def check_vtu_export(out, ref):
    entries = pvd_entries(out / "particles.pvd")
    assert [t for t, _ in entries] == [t for t, *_ in ref]
    assert sorted((out / "vtu").iterdir()) == sorted(p for _, p in entries)
    for (_t, path), (t_ref, step, pts, fields) in zip(entries, ref):
        m = meshio.read(path)
        assert_same(m.points, m.point_data, pts, fields)
        assert [c.type for c in m.cells] == ["vertex"]
        assert m.field_data["TimeValue"][0] == t_ref and m.field_data["Step"][0] == step
        vp, vf = vtk_xml_read(path)
        assert_same(vp, vf, pts, fields, dtypes=False)


def check_xdmf_export(out, ref):
    # meshio: times and every frame's fields, and the first frame's geometry (its reader
    # takes the geometry of the first grid only).
    with TimeSeriesReader(out / "particles.xdmf") as r:
        points0, cells = r.read_points_cells()
        assert r.num_steps == len(ref)
        assert [c.type for c in cells] == ["vertex"]
        np.testing.assert_array_equal(points0, ref[0][2])
        for k, (t_ref, _, pts, fields) in enumerate(ref):
            t, point_data, _ = r.read_data(k)
            assert t == t_ref
            assert_same(pts, point_data, pts, fields)
    # VTK (what ParaView runs): every frame's own geometry and fields at its time.
    frames = vtk_xdmf_read(out / "particles.xdmf")
    assert [t for t, *_ in frames] == [t for t, *_ in ref]
    for (_t, pts, fields), (_, _, ref_pts, ref_fields) in zip(frames, ref):
        # VTK widens 1-byte integers to int: the values are compared, not the type.
        assert_same(pts, fields, ref_pts, ref_fields, dtypes=False)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """dam_break_2d at dx = 0.04 to t = 0.05 with a frame every 0.01 s: 6 frames."""
    d = tmp_path_factory.mktemp("run") / "tiny"
    p = sphcli("run", CASE_2D, "-o", d, "--threads", "1", "--end-time", "0.05",
               "--set", "particles.dx=0.04", "--set", "output.every=0.01",
               "--set", 'output.formats=["vtkhdf"]')
    assert p.returncode == 0, p.stderr
    return d, p.stderr


def test_run_has_six_frames(tiny_run):
    d, _ = tiny_run
    ref = vtkhdf_frames(d / "particles.vtkhdf")
    assert len(ref) == 6
    assert [t for t, *_ in ref] == pytest.approx([0, 0.01, 0.02, 0.03, 0.04, 0.05], abs=1e-12)
    assert not np.array_equal(ref[0][2], ref[-1][2])  # the particles moved


@pytest.mark.parametrize("fmt", ["vtu", "xdmf"])
def test_export_each_format_reads_back_exactly(tiny_run, tmp_path, fmt):
    d, _ = tiny_run
    out = tmp_path / "out"
    p = sphcli("export", d, "--format", fmt, "-o", out)
    assert p.returncode == 0, p.stderr
    assert str(out / FORMATS[fmt].opens) in p.stderr and "any ParaView" in p.stderr
    ref = vtkhdf_frames(d / "particles.vtkhdf")
    {"vtu": check_vtu_export, "xdmf": check_xdmf_export}[fmt](out, ref)
    assert not list(out.glob(".sphcli-export-*"))  # the staging folder is gone


def test_export_default_folder_both_formats_and_frames(tiny_run):
    d, _ = tiny_run
    before = sorted(p.relative_to(d) for p in d.rglob("*"))
    p = sphcli("export", d, "--format", "vtu,xdmf", "--frames", "1::2")
    assert p.returncode == 0, p.stderr
    out = d / "export"
    ref = vtkhdf_frames(d / "particles.vtkhdf")
    assert len(ref[1::2]) == 3
    check_vtu_export(out, ref[1::2])
    check_xdmf_export(out, ref[1::2])
    # The run's own files are untouched; everything new is under export/.
    after = sorted(p.relative_to(d) for p in d.rglob("*"))
    assert [p for p in after if p.parts[0] != "export"] == before
    # A run --overwrite into the same directory removes the stale export with the rest
    # (by the names of the export's files: sphcli.io.runfiles).
    from sphcli.io.runfiles import sphcli_files
    from sphcli.simulation import RUN_FILES
    ours = sphcli_files(d, RUN_FILES)
    assert {p for p in out.rglob("*") if p.is_file()} <= set(ours)


def test_frames_selection():
    assert parse_frames(None, 4) == [0, 1, 2, 3]
    assert parse_frames("::2", 5) == [0, 2, 4]
    assert parse_frames("-1", 5) == [4]
    assert parse_frames("2", 5) == [2]
    assert parse_frames("1:3", 5) == [1, 2]
    assert parse_frames("-2:", 5) == [3, 4]
    assert parse_frames(":100", 3) == [0, 1, 2]
    for bad, why in (("5", "no such frame"), ("-6", "no such frame"), ("a:b", "not integers"),
                     ("1:2:3:4", "too many"), ("::0", "STEP must be >= 1"),
                     ("::-1", "STEP must be >= 1"), ("4:2", "selects no frames"),
                     ("", "no such frame"), ("1.5", "not integers")):
        with pytest.raises(ExportError, match=why):
            parse_frames(bad, 5)


def test_refuses_to_replace_an_export_without_overwrite(tiny_run, tmp_path):
    d, _ = tiny_run
    out = tmp_path / "out"
    assert sphcli("export", d, "-f", "vtu", "-o", out).returncode == 0
    (out / "notes.txt").write_text("mine")  # a user's file next to the export
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    p = sphcli("export", d, "-f", "vtu", "-o", out, "--frames", "0")
    assert p.returncode == 2
    line = error_line(p)
    assert str(out) in line and "earlier export" in line and "--overwrite" in line
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot
    # Another format into the same folder does not touch the VTU export.
    assert sphcli("export", d, "-f", "xdmf", "-o", out).returncode == 0
    for path, data in snapshot.items():
        assert path.read_bytes() == data
    # --overwrite replaces the VTU export (6 frames -> 1) and nothing else.
    p = sphcli("export", d, "-f", "vtu", "-o", out, "--frames", "-1", "--overwrite")
    assert p.returncode == 0, p.stderr
    ref = vtkhdf_frames(d / "particles.vtkhdf")
    check_vtu_export(out, ref[-1:])
    assert (out / "notes.txt").read_text() == "mine"
    check_xdmf_export(out, ref)


def test_failed_export_leaves_the_earlier_one(tiny_run, tmp_path, monkeypatch):
    """A frame that cannot be read stops the export before anything is replaced."""
    d, _ = tiny_run
    out = tmp_path / "out"
    export_run(d, ["vtu"], out=out)
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    from sphcli.io.read import VTKHDFRun

    real = VTKHDFRun.frame

    def frame(self, k):
        if k == 3:
            raise OSError("Can't read data (inflate() failed)")
        return real(self, k)

    monkeypatch.setattr(VTKHDFRun, "frame", frame)
    with pytest.raises(ExportError, match="frame 3 unreadable"):
        export_run(d, ["vtu"], out=out, overwrite=True)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot


def test_error_exits(tiny_run, tmp_path):
    d, _ = tiny_run
    cases = []
    # not a directory
    cases.append((["export", tmp_path / "nope"], "not a directory"))
    # a directory that is not a run
    (tmp_path / "empty").mkdir()
    cases.append((["export", tmp_path / "empty"], "not an sphcli run directory"))
    # a run without particles.vtkhdf (its case wrote vtu only)
    vtu_only = tmp_path / "vtu_only"
    vtu_only.mkdir()
    (vtu_only / "run.json").write_text("{}")
    (vtu_only / "particles.pvd").write_text("<VTKFile/>")
    cases.append((["export", vtu_only], "wrote vtu only"))
    no_frames = tmp_path / "no_vtkhdf"
    no_frames.mkdir()
    (no_frames / "run.json").write_text("{}")
    cases.append((["export", no_frames], "no particles.vtkhdf"))
    # truncated file
    trunc = tmp_path / "truncated"
    trunc.mkdir()
    data = (d / "particles.vtkhdf").read_bytes()
    (trunc / "particles.vtkhdf").write_bytes(data[: len(data) // 2])
    cases.append((["export", trunc], "unreadable VTKHDF file"))
    # not HDF5 at all
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "particles.vtkhdf").write_text("not hdf5")
    cases.append((["export", junk], "unreadable VTKHDF file"))
    # bad --frames
    cases.append((["export", d, "--frames", "9", "-o", tmp_path / "x"], "--frames '9': no such frame"))
    cases.append((["export", d, "--frames", "::0", "-o", tmp_path / "x"], "STEP must be >= 1"))
    # -o is a file
    (tmp_path / "afile").write_text("")
    cases.append((["export", d, "-o", tmp_path / "afile"], "afile"))
    for args, message in cases:
        p = sphcli(*args)
        assert p.returncode == 2, (args, p.stderr)
        assert message in error_line(p), (args, p.stderr)
    assert not (tmp_path / "x").exists()
    # unknown format: a usage error naming the allowed ones
    p = sphcli("export", d, "--format", "vtu,png")
    assert p.returncode == 2
    line = error_line(p)
    assert "'png' is not one of 'vtu', 'xdmf'" in line


def test_truncated_dataset_is_an_error_not_a_short_frame(tmp_path):
    """A file whose Points stop short of NumberOfPoints (cut by a full disk, say)."""
    w = VTKHDFWriter(tmp_path, 3, {})
    for k in range(2):
        w.write(0.1 * k, k, np.zeros((10, 3)), {"density": np.ones(10)})
    with h5py.File(tmp_path / "particles.vtkhdf", "a") as f:
        f["VTKHDF/Points"].resize(15, axis=0)
    with pytest.raises(ExportError, match="frame 1 unreadable.*Points holds 5 of its 10"):
        export_run(tmp_path, ["xdmf"], out=tmp_path / "out")
    assert not (tmp_path / "out" / "particles.xdmf").exists()


def test_3d_changing_particle_count_and_dtypes(tmp_path):
    """A written (not simulated) 3D file: the count changes per frame; all field kinds."""
    rng = np.random.default_rng(3)
    w = VTKHDFWriter(tmp_path, 3, {"case": "synthetic"})
    for k, n in enumerate((40, 33, 57)):
        w.write(0.1 * k + 1e-3, 7 * k, rng.random((n, 3)), {
            "velocity": rng.standard_normal((n, 3)).astype(np.float32),
            "density": 1000 + rng.random(n),
            "kind": rng.integers(0, 3, n).astype(np.int8),
            "flag": rng.random(n) > 0.5,
            "id": np.arange(n, dtype=np.int64),
            "stress": rng.standard_normal((n, 6)),
        })
    (tmp_path / "bodies").mkdir()
    (tmp_path / "bodies" / "lid.pvd").write_text("<VTKFile/>")  # as BodiesWriter names it
    res = export_run(tmp_path, ["xdmf", "vtu"], out=tmp_path / "out")
    assert res.frames == [0, 1, 2] and res.formats == ("xdmf", "vtu")
    assert res.bodies == [tmp_path / "bodies" / "lid.pvd"]
    ref = vtkhdf_frames(tmp_path / "particles.vtkhdf")
    assert [len(r[2]) for r in ref] == [40, 33, 57]
    check_vtu_export(tmp_path / "out", ref)
    check_xdmf_export(tmp_path / "out", ref)


# -- the format registry and the run-log note -------------------------------------------

def test_registry_writers_share_one_interface(tmp_path):
    assert set(WRITERS) == {"vtkhdf", "vtu"}  # the case file's choices are unchanged
    for name, f in FORMATS.items():
        w = f.writer(tmp_path / name, 2, {"case": "x"}, compression=1)
        assert isinstance(w, FrameWriter)
        w.write(0.5, 3, np.zeros((4, 2)), {"density": np.ones(4)})
        w.close()
        assert w.n_frames == 1
        assert (tmp_path / name / f.opens).is_file()
        # Every file it made is named by its patterns (what --overwrite may replace).
        made = {p for p in (tmp_path / name).rglob("*") if p.is_file()}
        named = {p for pat in f.files for p in (tmp_path / name).glob(pat)}
        assert made == named, name
    assert FORMATS["vtkhdf"].paraview_min == (5, 12)
    assert FORMATS["vtu"].paraview_min is None and FORMATS["xdmf"].paraview_min is None


def test_output_note_names_each_format():
    note = output_note(["vtkhdf"], "runs/dam break")
    assert note == ("output: particles.vtkhdf (ParaView >= 5.12); ParaView < 5.12: "
                    "sphcli export 'runs/dam break' --format vtu")
    note = output_note(["vtkhdf", "vtu"], "runs/x")
    assert note == "output: particles.vtkhdf (ParaView >= 5.12), particles.pvd (any ParaView)"
    assert output_note(["vtu"], "r") == "output: particles.pvd (any ParaView)"
    for name, f in FORMATS.items():
        note = output_note([name], "r")
        assert f.opens in note and f.paraview in note


def test_run_log_prints_the_note(tiny_run):
    d, stderr = tiny_run
    assert output_note(["vtkhdf"], d) in stderr.splitlines()


def test_progress_only_on_a_tty(tiny_run, tmp_path):
    d, _ = tiny_run
    on_tty = run_on_tty(["export", d, "-o", tmp_path / "tty"], timeout=300)
    assert "exporting" in on_tty and "100%" in on_tty and "exported 6 frames" in on_tty
    piped = sphcli("export", d, "-o", tmp_path / "pipe")
    assert piped.returncode == 0
    assert "exporting" not in piped.stderr and piped.stderr.startswith("exported 6 frames")
