"""Free-surface reconstruction (sphcli.surface, `sphcli surface`, output.surface).

Tolerances come from geometry: a lattice block of N particles at spacing dx fills N dx^d
(its faces lie dx/2 outside the outer particles); rounding its edges and corners, which a
colour field of support H must do, costs a layer of about H around them, under 2 % here;
a sphere of particles is closed and its area is 4 pi R^2 with R from its volume, within the
mesh's bumpiness over the lattice (3 % at 20 particles per radius).
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphcli.case import CaseError, load_case_text
from sphcli.io.vtkhdf import VTKHDFWriter
from sphcli.surface import SurfaceError, SurfaceMesh, SurfaceParams, reconstruct, surface_run
from sphcli.surface.run import frame_surface
from sphcli.surface.writer import PVD_NAME, VTKHDF_NAME, write_vtkhdf_atomic
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
HYDROSTATIC = REPO / "cases" / "hydrostatic_2d.toml"


def lattice(counts, dx, lower=None):
    """Points of a lattice block counts[0] x counts[1] (x counts[2]) at spacing dx, the
    first at lower + dx/2 (the block's faces at lower and lower + counts dx)."""
    axes = [(np.arange(n) + 0.5) * dx for n in counts]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(counts))
    return pts if lower is None else pts + np.asarray(lower)


def sphere(n_radius, dx):
    """Lattice points within n_radius * dx of the centre; the radius of their volume."""
    g = lattice([2 * n_radius + 4] * 3, dx)
    g -= g.mean(axis=0)
    pts = g[np.linalg.norm(g, axis=1) <= n_radius * dx]
    return pts, (3 * len(pts) * dx**3 / (4 * np.pi)) ** (1 / 3)


def edge_uses(cells: np.ndarray) -> Counter:
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]),
                    axis=1)
    return Counter(map(tuple, edges.tolist()))


def sha(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


# --- the reconstruction itself -----------------------------------------------------------

@pytest.mark.parametrize("dx", [0.1, 0.013])
@pytest.mark.parametrize("h_over_dx", [2.0, 3.0])
def test_block_volume_3d(dx, h_over_dx):
    pts = lattice((20, 20, 30), dx, lower=(1.0, -2.0, 0.5))
    mesh = reconstruct(pts, SurfaceParams(dim=3, dx=dx, H=h_over_dx * dx))
    assert mesh.measure() == pytest.approx(len(pts) * dx**3, rel=0.02)


@pytest.mark.parametrize("dx", [0.1, 0.007])
@pytest.mark.parametrize("h_over_dx", [2.0, 3.0])
def test_block_area_2d(dx, h_over_dx):
    pts = lattice((60, 30), dx, lower=(-1.0, 0.25))
    mesh = reconstruct(pts, SurfaceParams(dim=2, dx=dx, H=h_over_dx * dx))
    assert mesh.measure() == pytest.approx(len(pts) * dx**2, rel=0.02)
    # a closed curve: every point ends one segment and starts the next
    assert Counter(mesh.cells[:, 0].tolist()) == Counter(mesh.cells[:, 1].tolist())
    # its length is the block's perimeter, less what the corners' rounding cuts
    assert mesh.area() == pytest.approx(2 * (60 + 30) * dx, rel=0.03)


def test_block_points_in_3_columns_2d():
    """2D frames come as (N, 3) with z = 0 (the particle file's layout): the same curve."""
    pts = lattice((30, 20), 0.05)
    p = SurfaceParams(dim=2, dx=0.05, H=0.1)
    a = reconstruct(pts, p)
    b = reconstruct(np.column_stack([pts, np.zeros(len(pts))]), p)
    assert a.measure() == pytest.approx(b.measure(), rel=1e-12)


def test_sphere_is_closed_and_its_area_4_pi_r2():
    dx = 0.01
    pts, radius = sphere(20, dx)
    mesh = reconstruct(pts, SurfaceParams(dim=3, dx=dx, H=2 * dx))
    uses = edge_uses(mesh.cells)
    assert set(uses.values()) == {2}, "an edge not shared by exactly two triangles"
    assert mesh.area() == pytest.approx(4 * np.pi * radius**2, rel=0.03)
    assert mesh.measure() == pytest.approx(len(pts) * dx**3, rel=0.02)  # outward normals


def test_circle_area_2d():
    dx = 0.01
    g = lattice((44, 44), dx)
    g -= g.mean(axis=0)
    pts = g[np.linalg.norm(g, axis=1) <= 20 * dx]
    mesh = reconstruct(pts, SurfaceParams(dim=2, dx=dx, H=2 * dx))
    assert mesh.measure() == pytest.approx(len(pts) * dx**2, rel=0.02)


def test_no_fluid_gives_an_empty_mesh():
    for dim in (2, 3):
        mesh = reconstruct(np.zeros((0, dim)), SurfaceParams(dim=dim, dx=0.1, H=0.2))
        assert mesh.points.shape == (0, 3) and mesh.cells.shape == (0, dim)
        assert mesh.measure() == 0.0
        # a frame of boundary particles only
        pts = lattice([5] * dim, 0.1)
        mesh = frame_surface(pts, np.ones(len(pts), dtype=np.int8),
                             SurfaceParams(dim=dim, dx=0.1, H=0.2))
        assert len(mesh.cells) == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_boundary_particles_are_left_out(dim):
    dx = 0.05
    fluid = lattice([20] * (dim - 1) + [10], dx)
    floor = lattice([20] * (dim - 1) + [3], dx, lower=[0.0] * (dim - 1) + [-3 * dx])
    pts = np.concatenate([fluid, floor])
    kind = np.r_[np.zeros(len(fluid), np.int8), np.ones(len(floor), np.int8)]
    mesh = frame_surface(pts, kind, SurfaceParams(dim=dim, dx=dx, H=2 * dx))
    assert mesh.measure() == pytest.approx(len(fluid) * dx**dim, rel=0.02)


@pytest.mark.parametrize("bad", [dict(iso=0.0), dict(iso=1.0), dict(iso=float("nan")),
                                 dict(smoothing=-1), dict(cube=0.0), dict(cube=5.0),
                                 dict(dx=0.0), dict(H=0.05), dict(dim=1), dict(threads=0)])
def test_bad_parameters_are_refused(bad):
    kw = dict(dim=3, dx=0.1, H=0.2) | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        SurfaceParams(**kw)


# --- files --------------------------------------------------------------------------------

def test_vtkhdf_steps_read_by_vtk(tmp_path):
    """Three frames, the middle one empty: VTK's reader steps through them (ParaView)."""
    from vtkmodules.vtkIOHDF import vtkHDFReader

    p = SurfaceParams(dim=3, dx=0.1, H=0.2)
    a = reconstruct(lattice((8, 8, 8), 0.1), p)
    b = reconstruct(lattice((6, 6, 12), 0.1), p)
    frames = [(0.0, 0, a), (0.1, 5, SurfaceMesh.empty(3)), (0.2, 9, b)]
    path = tmp_path / VTKHDF_NAME
    assert write_vtkhdf_atomic(path, 3, {"case": "t"}, frames) == 3
    assert not (tmp_path / (VTKHDF_NAME + ".tmp")).exists()
    reader = vtkHDFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    assert reader.GetNumberOfSteps() == 3
    for k, (_, _, mesh) in enumerate(frames):
        reader.SetStep(k)
        reader.Update()
        out = reader.GetOutput()
        assert out.GetNumberOfPoints() == len(mesh.points)
        assert out.GetNumberOfPolys() == len(mesh.cells)
        if len(mesh.cells):
            assert np.allclose(out.GetBounds(), np.ravel([mesh.points.min(0),
                                                          mesh.points.max(0)], "F"))


def test_failed_write_keeps_the_earlier_file(tmp_path):
    path = tmp_path / VTKHDF_NAME
    p = SurfaceParams(dim=3, dx=0.1, H=0.2)
    write_vtkhdf_atomic(path, 3, {}, [(0.0, 0, reconstruct(lattice((5, 5, 5), 0.1), p))])
    before = sha(path)

    def frames():
        yield 0.0, 0, reconstruct(lattice((5, 5, 5), 0.1), p)
        raise RuntimeError("reconstruction failed")

    with pytest.raises(RuntimeError):
        write_vtkhdf_atomic(path, 3, {}, frames())
    assert sha(path) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == [VTKHDF_NAME]


# --- a run directory ----------------------------------------------------------------------

def fake_run(tmp_path: Path, frames: list[tuple[np.ndarray, np.ndarray]], dim=3, dx=0.1):
    """A run directory with run.json and particles.vtkhdf holding frames (points, kind)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"dimension": dim, "dx": dx, "H": 2 * dx,
                                              "mass": 1000 * dx**dim}))
    w = VTKHDFWriter(run, dim, {"case": "fake"})
    for k, (pts, kind) in enumerate(frames):
        w.write(0.1 * k, 10 * k, pts, {"kind": kind})
    return run


def test_surface_run_of_a_run_dir(tmp_path):
    dx = 0.1
    fluid = lattice((10, 10, 10), dx)
    wall = lattice((10, 10, 2), dx, lower=(0, 0, -2 * dx))
    pts = np.concatenate([fluid, wall])
    kind = np.r_[np.zeros(len(fluid), np.int8), np.ones(len(wall), np.int8)]
    run = fake_run(tmp_path, [(pts, kind), (wall, np.ones(len(wall), np.int8)), (pts, kind)])
    before = sha(run / "particles.vtkhdf")
    res = surface_run(run, formats=("vtkhdf", "vtu"))
    assert res.frames == [0, 1, 2] and res.cells[1] == 0 and res.cells[0] > 0
    assert sha(run / "particles.vtkhdf") == before
    with h5py.File(run / VTKHDF_NAME) as f:
        assert int(f["VTKHDF/Steps"].attrs["NSteps"]) == 3
        assert list(f["VTKHDF/Steps/Values"][:]) == pytest.approx([0.0, 0.1, 0.2])
    from sphcli.io.read import read_pvd

    entries = read_pvd(run / PVD_NAME)
    assert [t for t, _ in entries] == pytest.approx([0.0, 0.1, 0.2])
    assert all(path.is_file() for _, path in entries)
    # --frames picks the frames; the file is replaced as a whole
    res = surface_run(run, frames="::2")
    assert res.frames == [0, 2]
    with h5py.File(run / VTKHDF_NAME) as f:
        assert int(f["VTKHDF/Steps"].attrs["NSteps"]) == 2


def sphcli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(timeout))


def error_line(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("sphcli: error: "), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    dx = 0.1
    pts = lattice((6, 6, 6), dx)
    return fake_run(tmp_path_factory.mktemp("surface"), [(pts, np.zeros(len(pts), np.int8))] * 2)


@pytest.mark.parametrize("args, message", [
    (["--frames", "1:2:0"], "STEP must be >= 1"),
    (["--frames", "a:b"], "not integers"),
    (["--frames", "7"], "no such frame"),
    (["--frames", "5:9"], "selects no frames"),
    (["--iso", "1.5"], "iso = 1.5: allowed 0 < iso < 1"),
    (["--iso", "0"], "iso = 0.0: allowed 0 < iso < 1"),
    (["--smoothing", "-2"], "smoothing = -2"),
    (["--cube-size", "0"], "cube = 0.0"),
    (["--format", "stl"], "'stl' is not one of 'vtkhdf', 'vtu'"),
])
def test_cli_bad_options(small_run, args, message):
    before = sorted(p.name for p in small_run.iterdir())
    proc = sphcli("surface", small_run, *args)
    assert proc.returncode == 2
    assert message in error_line(proc)
    assert sorted(p.name for p in small_run.iterdir()) == before  # nothing written


def test_cli_not_a_run_dir(tmp_path):
    proc = sphcli("surface", tmp_path)
    assert proc.returncode == 2
    assert "not a sphcli run directory" in error_line(proc)
    proc = sphcli("surface", tmp_path / "missing")
    assert proc.returncode == 2
    assert "no such run directory" in error_line(proc)
    assert list(tmp_path.iterdir()) == []


def test_cli_no_frames(tmp_path):
    run = fake_run(tmp_path, [])
    proc = sphcli("surface", run)
    assert proc.returncode == 2
    assert "holds no frames yet" in error_line(proc)
    assert not (run / VTKHDF_NAME).exists()


def test_cli_writes_and_reports(small_run):
    proc = sphcli("surface", small_run, "--format", "vtkhdf,vtu", "--threads", "1")
    assert proc.returncode == 0, proc.stderr
    assert "surfaces of 2 frames" in proc.stderr and "s per frame" in proc.stderr
    assert (small_run / VTKHDF_NAME).is_file() and (small_run / PVD_NAME).is_file()
    assert sorted(p.name for p in (small_run / "surface").iterdir()) == [
        "surface_000000.vtu", "surface_000001.vtu"]


def test_case_key_output_surface():
    base = """[domain]\ndimension = 2\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\n
[particles]\ndx = 0.1\n[time]\nend = 0.1\n[[blocks]]\nlower = [0.0, 0.0]\nupper = [0.5, 0.5]\n"""
    assert load_case_text(base).output.surface is False
    assert load_case_text(base + "[output]\nsurface = true\n").output.surface is True
    with pytest.raises(CaseError, match="output.surface"):
        load_case_text(base + "[output]\nsurface = 1\n")


def test_run_with_output_surface_2d(tmp_path):
    """A short real run: a surface per frame, boundary particles (the tank's walls) left
    out, the water's area N dx^2 within 2 %; then `sphcli surface` on the run directory
    gives the same surfaces and leaves the particle file alone."""
    out = tmp_path / "run"
    dx = 0.05
    proc = sphcli("run", HYDROSTATIC, "-o", out, "-q", "--threads", "1",
                  "--set", f"particles.dx={dx}", "--set", "time.end=0.05",
                  "--set", "output.every=0.025", "--set", "output.surface=true",
                  "--set", 'output.formats=["vtkhdf"]')
    assert proc.returncode == 0, proc.stderr
    from vtkmodules.vtkIOHDF import vtkHDFReader

    from sphcli.io.rundir import Run

    run = Run(out)
    n_fluid = int(np.sum(run.frame(0).fields["kind"] == 0))
    assert n_fluid < run.frame(0).points.shape[0]  # the walls are particles
    reader = vtkHDFReader()
    reader.SetFileName(str(out / VTKHDF_NAME))
    reader.UpdateInformation()
    assert reader.GetNumberOfSteps() == run.n_frames == 3
    with h5py.File(out / VTKHDF_NAME) as f:
        lines = f["VTKHDF/Lines"]
        counts = lines["NumberOfCells"][:]
        points = f["VTKHDF/Points"][:]
        conn = lines["Connectivity"][:].reshape(-1, 2)
        offsets = f["VTKHDF/Steps/PointOffsets"][:]
    assert np.all(counts > 0)
    first = SurfaceMesh(points[offsets[0]:offsets[1]], conn[: counts[0]])
    assert first.measure() == pytest.approx(n_fluid * dx**2, rel=0.02)
    before = sha(out / "particles.vtkhdf")
    proc = sphcli("surface", out, "-q")
    assert proc.returncode == 0, proc.stderr
    assert sha(out / "particles.vtkhdf") == before
    with h5py.File(out / VTKHDF_NAME) as f:
        assert list(f["VTKHDF/Lines/NumberOfCells"][:]) == list(counts)


def surface_frames(path: Path) -> tuple[list[float], list[int]]:
    """Times and cell counts of surface.vtkhdf's frames."""
    with h5py.File(path) as f:
        n = int(f["VTKHDF/Steps"].attrs["NSteps"])
        topo = "Lines" if int(f.attrs["dimension"]) == 2 else "Polygons"
        return (list(f["VTKHDF/Steps/Values"][:n]),
                list(f[f"VTKHDF/{topo}/NumberOfCells"][:n]))


def test_resume_and_overwrite_with_output_surface(tmp_path):
    """--resume appends to surface.vtkhdf after the checkpoint's frames (a frame per
    particle frame, at the same times); --overwrite of a run without the surface removes
    the earlier surface files (surface.vtkhdf, surface.pvd, surface/*.vtu; not a user's file
    in surface/)."""
    out = tmp_path / "run"
    base = ("-o", out, "-q", "--threads", "1", "--set", "particles.dx=0.1",
            "--set", "output.every=0.025", "--set", 'output.formats=["vtkhdf"]')
    proc = sphcli("run", HYDROSTATIC, *base, "--set", "time.end=0.05",
                  "--set", "output.surface=true")
    assert proc.returncode == 0, proc.stderr
    assert len(surface_frames(out / VTKHDF_NAME)[0]) == 3
    proc = sphcli("run", "--resume", out, "--end-time", "0.1", "-q")
    assert proc.returncode == 0, proc.stderr
    from sphcli.io.read import read_vtkhdf

    times, cells = surface_frames(out / VTKHDF_NAME)
    assert times == pytest.approx(list(read_vtkhdf(out / "particles.vtkhdf").times))
    assert len(times) == 5 and min(cells) > 0
    proc = sphcli("surface", out, "-q", "-f", "vtu")  # surface/*.vtu + surface.pvd
    assert proc.returncode == 0, proc.stderr
    assert len(list((out / "surface").glob("surface_*.vtu"))) == 5
    (out / "surface" / "notes.txt").write_text("mine")  # not sphcli's: kept
    proc = sphcli("run", HYDROSTATIC, *base, "--set", "time.end=0.025", "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert not (out / VTKHDF_NAME).exists() and not (out / "surface.pvd").exists()
    assert not list((out / "surface").glob("surface_*.vtu"))
    assert (out / "surface" / "notes.txt").read_text() == "mine"


def test_progress_bar_on_a_terminal(small_run):
    from ttyrun import run_on_tty

    err = run_on_tty(["surface", small_run])
    assert "surfaces" in err and "100%" in err
    assert "surfaces of 2 frames" in err


def test_output_surface_2d_without_pyvista(monkeypatch):
    """A 2D run with output.surface and no pyvista stops before its first step, naming the
    key and the package (a ValueError: `sphcli run` exits 2 with that line)."""
    from types import SimpleNamespace

    from sphcli.surface import colour2d
    from sphcli.surface.output import SurfaceOutput

    def missing():
        raise ImportError("2D surfaces ... pip install 'sphcli[post]'")

    monkeypatch.setattr(colour2d, "require_pyvista", missing)
    model = SimpleNamespace(dim=2, dx=0.1, H=0.2, rho0=1000.0)
    with pytest.raises(ValueError, match=r"output.surface = true: .*sphcli\[post\]"):
        SurfaceOutput(Path("/nonexistent"), model, {}, 1)


def test_live_run_writing_its_own_surfaces_is_refused(tmp_path):
    from sphcli.io.lock import RunLock

    pts = lattice((5, 5, 5), 0.1)
    run = fake_run(tmp_path, [(pts, np.zeros(len(pts), np.int8))])
    case = load_case_text("""[domain]\ndimension = 3\nlower = [0.0, 0.0, 0.0]
upper = [1.0, 1.0, 1.0]\n[particles]\ndx = 0.1\n[time]\nend = 0.1\n[output]\nsurface = true
[[blocks]]\nlower = [0.0, 0.0, 0.0]\nupper = [0.5, 0.5, 0.5]\n""")
    from sphcli.case import case_to_toml

    (run / "case.toml").write_text(case_to_toml(case))
    with RunLock(run):
        with pytest.raises(SurfaceError, match="still being written .* output.surface = true"):
            surface_run(run)
    assert not (run / VTKHDF_NAME).exists()
    assert surface_run(run).frames == [0]  # once it has ended


def test_live_run_without_surfaces_is_read_with_a_warning(tmp_path):
    from sphcli.io.lock import RunLock

    pts = lattice((5, 5, 5), 0.1)
    run = fake_run(tmp_path, [(pts, np.zeros(len(pts), np.int8))])
    with RunLock(run):
        proc = sphcli("surface", run)
    assert proc.returncode == 0, proc.stderr
    assert "warning" in proc.stderr and "still being written" in proc.stderr
    assert (run / VTKHDF_NAME).is_file()


def test_surface_command_in_help():
    proc = sphcli("surface", "--help")
    assert proc.returncode == 0
    for option in ("--frames", "--iso", "--smoothing", "--cube-size", "--format", "--threads"):
        assert option in proc.stdout


def test_surface_run_refuses_bad_input_directly(tmp_path):
    with pytest.raises(SurfaceError, match="no such run directory"):
        surface_run(tmp_path / "nope")
    with pytest.raises(SurfaceError, match="format"):
        surface_run(tmp_path, formats=("obj",))


# --- rendering (postprocess/render.py --surface) -------------------------------------------

POST = REPO / "postprocess"


def render(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(POST / "render.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(300))


@pytest.fixture(scope="module")
def backend():
    """Off-screen rendering probed in a child process (VTK crashes with no backend), as in
    tests/test_postprocess.py."""
    sys.path.insert(0, str(POST))
    from render import check_backend

    ok, how = check_backend()
    if not ok:
        pytest.skip(f"no off-screen OpenGL backend here ({how}); see docs/postprocessing.md")
    return how


def blue_pixels(png: Path) -> int:
    """Pixels of the surface's colour family (blue well above red and green)."""
    from PIL import Image

    with Image.open(png) as im:
        a = np.asarray(im.convert("RGB")).astype(int)
    return int(np.sum((a[..., 2] > a[..., 0] + 60) & (a[..., 2] > a[..., 1] + 30)))


@pytest.mark.parametrize("dim", [2, 3])
def test_render_surface(tmp_path, backend, dim):
    dx = 0.1
    pts = lattice([10] * (dim - 1) + [6], dx)
    run = fake_run(tmp_path, [(pts, np.zeros(len(pts), np.int8))] * 2, dim=dim, dx=dx)
    proc = render(run, "-o", tmp_path / "f", "--surface", "--size", "240x160")
    assert proc.returncode == 2 and "sphcli surface" in proc.stderr  # not reconstructed yet
    assert surface_run(run).frames == [0, 1]
    proc = render(run, "-o", tmp_path / "f", "--surface", "--size", "240x160", "--gif")
    assert proc.returncode == 0, proc.stderr
    assert blue_pixels(tmp_path / "f" / "frame_0000.png") > 200
    assert (tmp_path / "f" / "surface.gif").stat().st_size > 1000
    proc = render(run, "-o", tmp_path / "g", "--surface", "--particles", "--field", "kind",
                  "--size", "240x160",
                  "--frames", "1")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "g" / "frame_0001.png").is_file()
