"""postprocess/ scripts on real run directories: diagnostics plot, probes and gauges, rendering.

Two tiny runs are shared by the module: the 2D dam break at dx = 0.04 (1 250 particles, 5
frames to t = 0.2 s, about 5 s on one thread) and the 3D dam break at dx = 0.1 (2 000
particles, 2 frames). They reuse the shipped cases' model combinations, whose compiled
kernels numba caches.
"""
from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
POST = REPO / "postprocess"
sys.path.insert(0, str(POST))

import probe  # noqa: E402  (postprocess/probe.py)
from _runio import Run  # noqa: E402

SCRIPTS = ("plot_diagnostics.py", "probe.py", "render.py")
DX_2D, DX_3D = 0.04, 0.1
COLUMN = 2.0  # height of the water column of both dam-break cases (m)


def sphcli_run(out: Path, case: str, *sets: str) -> Path:
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases" / case), "-o", str(out),
           "--threads", "1", "-q"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    return out


def script(name: str, *args, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(POST / name), *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(timeout))


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    return sphcli_run(tmp_path_factory.mktemp("post") / "dam_break_2d", "dam_break_2d.toml",
                      f"particles.dx={DX_2D}", "time.end=0.2", "output.every=0.05")


@pytest.fixture(scope="module")
def run3d(tmp_path_factory):
    return sphcli_run(tmp_path_factory.mktemp("post") / "dam_break_3d", "dam_break_3d.toml",
                      f"particles.dx={DX_3D}", "time.end=0.1", "output.every=0.1")


@pytest.fixture(scope="module")
def backend():
    """Off-screen rendering probed in a child process (VTK crashes with no backend)."""
    from render import check_backend

    ok, how = check_backend()
    if not ok:
        pytest.skip(f"no off-screen OpenGL backend here ({how}); see docs/postprocessing.md")
    return how


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=np.float64)


@pytest.mark.parametrize("name", SCRIPTS)
def test_help(name):
    proc = script(name, "--help", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "RUN_DIR" in proc.stdout and "usage:" in proc.stdout


@pytest.mark.parametrize("name, extra", list(zip(SCRIPTS, ([], ["--gauge", "1"], []))))
def test_not_a_run_directory(name, extra, tmp_path):
    proc = script(name, tmp_path, "-o", tmp_path / "x", *extra, timeout=60)
    assert proc.returncode == 2
    assert "not a sphcli run directory" in proc.stderr


def test_plot_diagnostics(run2d, tmp_path):
    png = tmp_path / "plots" / "diag.png"
    proc = script("plot_diagnostics.py", run2d, "-o", png)
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_probe_and_gauge_series(run2d, tmp_path):
    """Over the run: one row per frame; a dry gauge and a point in the air; at frame 0 (the
    column at rest on its lattice) zero velocity and the gauge at the column's height."""
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    proc = script("probe.py", run2d, "--point", "0.5,0.5", "--point", "3,2.5",
                  "--field", "pressure", "--field", "velocity", "--gauge", "0.5",
                  "--gauge", "3.5", "-o", out, "--plot", png)
    assert proc.returncode == 0, proc.stderr
    cols, d = read_csv(out)
    assert cols == ["time", "pressure_at_0.5_0.5", "velocity_x_at_0.5_0.5",
                    "velocity_y_at_0.5_0.5", "pressure_at_3_2.5", "velocity_x_at_3_2.5",
                    "velocity_y_at_3_2.5", "height_at_0.5", "height_at_3.5"]
    assert d.shape == (5, 9)
    assert np.allclose(d[:, 0], [0.0, 0.05, 0.1, 0.15, 0.2])
    assert np.all(np.isfinite(d[:, 1:4]))
    assert d[0, 2] == 0.0 and d[0, 3] == 0.0
    assert np.all(np.isnan(d[:, 4:7]))  # 0.5 m above the column: no fluid there
    # Frame 0: the lattice column 2 m tall, its particles' centres 0.02 .. 1.98 m; measured
    # 1.9991 m. The brief's bound: the column height within one or two dx.
    assert d[0, 7] == pytest.approx(COLUMN, abs=DX_2D)
    # The column falls and spreads, so the gauge height drops; the front (about 1.5 m at
    # t = 0.2 s) has not reached x = 3.5 m.
    assert np.all(np.diff(d[:, 7]) < 0)
    assert np.all(d[:, 8] == 0.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_probe_at_particle_sites_matches_the_particles(run2d):
    """In the bulk at frame 0, the interpolant at a particle's centre reads that particle's
    own pressure and density, whatever the initial state: within 0.5 % of the field's range."""
    run = Run(run2d)
    frame = run.frame(0).fluid()
    interp = probe.Interpolator(run.kernel_name, run.dim, run.H)
    x, y = frame.points[:, 0], frame.points[:, 1]
    bulk = (x > 3 * run.H) & (x < 1 - 3 * run.H) & (y > 3 * run.H) & (y < 2 - 3 * run.H)
    assert bulk.sum() > 50
    vals = probe.interpolate(interp, frame, frame.points[bulk], ["pressure", "density"],
                             run.mass, run.rho0)
    for name in ("pressure", "density"):
        own = frame.fields[name][bulk]
        span = max(float(np.ptp(frame.fields[name])), 1.0)
        assert np.max(np.abs(vals[name] - own)) <= 5e-3 * span, name


def test_probe_hydrostatic_column(run2d, tmp_path):
    """A column at rest with the hydrostatic pressure p = rho0 g (h - y): the run's frame 0
    (its lattice, densities, kernel, H and mass) with that pressure, written with sphcli's
    own VTKHDF writer into a run directory and probed at random points.

    Shepard interpolation is exact for a constant; for a linear field it is exact up to the
    lattice's discreteness where the kernel support lies inside the fluid (measured: 0.009
    rho0 g dx) and first-order where the support is cut by the floor or the free surface
    (the neighbours' centroid is off the point by up to dx / 2; measured 0.52 rho0 g dx).
    Bounds: 0.05 rho0 g dx in the bulk, rho0 g dx within H of the floor or the surface."""
    from sphcli.io import VTKHDFWriter

    src = Run(run2d)
    f0 = src.frame(0)
    col = tmp_path / "column"
    col.mkdir()
    for name in ("run.json", "case.toml"):
        shutil.copy(run2d / name, col / name)
    g, rho0, dx = 9.81, src.rho0, src.dx
    pts = f0.points[:, :2]
    fields = dict(f0.fields, velocity=np.zeros_like(pts),
                  pressure=rho0 * g * (COLUMN - pts[:, 1]))
    VTKHDFWriter(col, 2, {"case": "column"}).write(0.0, 0, pts, fields)

    out = tmp_path / "column.csv"
    rng = np.random.default_rng(5)
    targets = np.column_stack([rng.uniform(0.0, 1.0, 60), rng.uniform(0.0, COLUMN, 60)])
    args = [a for t in targets for a in ("--point", f"{t[0]:.4f},{t[1]:.4f}")]
    proc = script("probe.py", col, *args, "--field", "pressure", "--gauge", "0.5", "-o", out)
    assert proc.returncode == 0, proc.stderr
    cols, d = read_csv(out)
    assert d.shape == (1, 62)
    y = np.array([float(c.split("_")[-1]) for c in cols[1:61]])
    err = np.abs(d[0, 1:61] - rho0 * g * (COLUMN - y)) / (rho0 * g * dx)
    edge = (y < src.H) | (y > COLUMN - src.H)
    assert (~edge).sum() > 30
    assert err[~edge].max() < 0.05
    assert err[edge].max() < 1.0
    assert d[0, 61] == pytest.approx(COLUMN, abs=0.25 * dx)


def test_render_2d(run2d, tmp_path, backend):
    out = tmp_path / "frames"
    mp4 = _has_ffmpeg()
    proc = script("render.py", run2d, "-o", out, "--field", "velocity", "--size", "320x200",
                  "--gif", *(["--mp4"] if mp4 else []))
    assert proc.returncode == 0, proc.stderr
    _check_frames(out, 5, (320, 200), "velocity.gif")
    if mp4:
        assert (out / "velocity.mp4").stat().st_size > 1000


def test_render_3d_boundary_kind(run3d, tmp_path, backend):
    out = tmp_path / "frames"
    proc = script("render.py", run3d, "-o", out, "--field", "kind", "--size", "240x160", "--gif")
    assert proc.returncode == 0, proc.stderr
    _check_frames(out, 2, (240, 160), "kind.gif")


def test_gauge_3d(run3d, tmp_path):
    out = tmp_path / "g.csv"
    proc = script("probe.py", run3d, "--gauge", "0.5,0.5", "--point", "0.5,0.5,0.5",
                  "--field", "velocity", "-o", out)
    assert proc.returncode == 0, proc.stderr
    cols, d = read_csv(out)
    assert cols[-1] == "height_at_0.5_0.5" and d.shape == (2, 5)
    assert d[0, -1] == pytest.approx(COLUMN, abs=DX_3D)  # measured 1.9969


def _has_ffmpeg() -> bool:
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def _check_frames(out: Path, n: int, size: tuple[int, int], gif: str) -> None:
    from PIL import Image

    pngs = sorted(out.glob("frame_*.png"))
    assert len(pngs) == n
    for p in pngs:
        with Image.open(p) as im:
            assert im.size == size
            a = np.asarray(im.convert("RGB"), dtype=np.float64)
        assert a.std() > 5.0  # not blank: particles, outline and labels
        assert len(np.unique(a.reshape(-1, 3), axis=0)) > 20  # coloured particles
    with Image.open(out / gif) as im:
        assert im.n_frames == n and im.size == size


def test_bench_scaling_sizes_and_memory_line():
    """postprocess/bench_scaling.py: each size's dx gives about that many particles (the
    count scales as dx^-dim: the 2D lattice's edges make it a few % off), every size reports
    a throughput and a peak memory, and the memory's least-squares line is printed."""
    import re

    proc = script("bench_scaling.py", REPO / "cases" / "dam_break_2d.toml", "--sizes",
                  "2000,8000", "--threads", "1", "--steps", "2")
    assert proc.returncode == 0, proc.stderr
    rows = re.findall(r"^\s*(\d+) particles \(dx = [\d.e-]+\):\s+([\d.]+) M particle-steps/s,"
                      r"\s+[\d.]+ ms a step, peak RSS\s+(\d+) MiB", proc.stdout, re.M)
    assert [int(r[0]) for r in rows] == pytest.approx([2000, 8000], rel=0.1)
    assert all(float(r[1]) > 0 and int(r[2]) > 50 for r in rows)
    assert re.search(r"^peak RSS = -?\d+ MiB \+ -?\d+ B x particles", proc.stdout, re.M)


def test_bench_scaling_reports_a_failed_bench():
    proc = script("bench_scaling.py", REPO / "cases" / "dam_break_2d.toml", "--sizes", "2000",
                  "--threads", "1", "--steps", "1", "--set", "fluid.rho0=-1")
    assert proc.returncode != 0
    assert "fluid.rho0: must be > 0" in proc.stderr and "Traceback" not in proc.stderr
    # a bench that fails in its own process (more threads than the machine has)
    proc = script("bench_scaling.py", REPO / "cases" / "dam_break_2d.toml", "--sizes", "2000",
                  "--threads", "999", "--steps", "1")
    assert proc.returncode != 0
    assert "sphcli bench at dx = " in proc.stderr and "failed" in proc.stderr
