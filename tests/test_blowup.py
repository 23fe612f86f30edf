"""The exit-1 path of `sphcli run`: a run whose state leaves what the model can produce
(sphcli.guards): non-finite values, a fluid particle faster than 5 c0 + sqrt(2 g L), or a
compression rho/rho0 - 1 > 1/2.

The runs are made to diverge on purpose, on the 2D dam break at dx = 0.1 (200 particles):
  - a fixed time step dt = 0.01 s, 26 x the acoustic (CFL) limit 0.25 h / c0 = 3.8e-4 s,
    with the default summation density (before the guard this ran to t = 1 s "completed"
    with speeds of 1e21 m/s) and with continuity density;
  - c0 = 1e200 m/s: rho0 c0^2 overflows, every pressure is nan (before the guard the
    diagnostics showed max speed 0.0, the max() reduction dropping the NaN);
  - c0 = 5 m/s with adaptive steps: Mach 1.25.
Each must stop with exit code 1 and one error line naming the step, the time, the
particles, the dt in force and the likely cause; record "failed: ..." in run.json; keep
every frame finite; and write the last state that passed the check as the final frame.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli.diagnostics import frame_diagnostics
from sphcli.guards import DENSITY_EXCESS, SNAPSHOT_EVERY, SPEED_C0, count_bad, speed_bound
from sphcli.io import read_diagnostics, read_pvd, read_vtkhdf
from timeouts import scaled
from vtkcheck import vtk_point_counts

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
END = 1.0
EVERY = 0.04  # not a multiple of the snapshot cadence (5 dt): a frame of its own
DT = 0.01
N = 200
# 200 particles, H = 0.2 m, c0 = 62.6 m/s: dt = 26 x the CFL limit 0.25 h / c0.
STEP = ("--set", "particles.dx=0.1", "--set", f"time.dt={DT}", "--set", f"output.every={EVERY}",
        "--threads", "1")
CONTINUITY = ("--set", 'particles.density="continuity"')
HEAD = re.compile(r"blow-up at step (\d+), t = ([0-9.eE+-]+) s: (\d+) of 200 particles out "
                  r"of bounds")
PARTICLE = re.compile(r"particle (\d+) \((fluid|boundary)\) at \(([-0-9.eE+, ]+)\) m")


def _run(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(CASE_2D), "-o",
                           str(out), *args], capture_output=True, text=True,
                          timeout=scaled(300))


def _error_line(proc) -> str:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("sphcli: error: ")]
    assert len(errors) == 1, proc.stderr
    return errors[0]


@pytest.fixture(scope="module", params=["summation", "continuity"])
def failed_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("blowup") / "run"
    extra = CONTINUITY if request.param == "continuity" else ()
    return out, _run(out, *STEP, *extra, "--end-time", str(END))


def test_exit_1_with_one_line_naming_step_time_particles_dt_and_cause(failed_run):
    out, proc = failed_run
    line = _error_line(proc)
    m = HEAD.search(line)
    assert m, line
    step, t = int(m.group(1)), float(m.group(2))
    assert step > 0 and 0 < t < END  # it did diverge before the end
    assert t == pytest.approx(step * DT, rel=1e-9)  # fixed dt
    named = PARTICLE.findall(line)
    assert 1 <= len(named) <= 3, line
    for pid, kind, where in named:
        assert 0 <= int(pid) < N and kind == "fluid"
        assert all(math.isfinite(float(x)) for x in where.split(","))
    assert "dt in force: fixed time.dt = 0.01 s" in line
    cfl = 0.25 * 0.1 / 62.64  # time.cfl h / c0 at rest
    assert f"{cfl:.3g} s at rest" in line
    assert "likely cause: the fixed time.dt = 0.01 s is" in line and "x the cfl limit" in line
    assert "remove time.dt (adaptive stepping)" in line


def test_run_json_records_the_failure(failed_run):
    out, proc = failed_run
    info = json.loads((out / "run.json").read_text())
    assert info["status"].startswith("failed: blow-up at step ")
    assert info["status"][len("failed: "):] == _error_line(proc)[len("sphcli: error: "
                                                                     "simulation failed: "):]
    assert "signal" not in info
    # run.json's end is the final frame: the last good state, 1 to SNAPSHOT_EVERY steps
    # before the failure.
    step = int(HEAD.search(info["status"]).group(1))
    assert step - SNAPSHOT_EVERY <= info["steps"] <= step - 1
    assert info["t_end"] == pytest.approx(info["steps"] * DT, rel=1e-9)


def test_frames_are_finite_and_the_last_is_the_last_good_state(failed_run):
    out, _ = failed_run
    info = json.loads((out / "run.json").read_text())
    frames, t_good = info["frames"], info["t_end"]
    run = read_vtkhdf(out / "particles.vtkhdf")
    assert run.n_frames == frames
    scheduled = [EVERY * k for k in range(frames) if EVERY * k < t_good - 1e-9]
    # The scheduled frames, then the last good state (one of them if it falls on one).
    assert len(scheduled) == frames - 1 >= 2
    assert list(run.times) == pytest.approx(scheduled + [t_good])
    for k in range(frames):
        pts, fields = run.frame(k)
        assert pts.shape == (N, 3) and fields["id"].tolist() == list(range(N))
        # Every frame passed the guard: finite, and within its bounds.
        assert np.isfinite(pts).all(), k
        for name in ("velocity", "density", "pressure"):
            assert np.isfinite(fields[name]).all(), (k, name)
        fluid = fields["kind"] == 0
        assert fields["density"][fluid].max() <= (1 + DENSITY_EXCESS) * 1000.0
        assert np.linalg.norm(fields["velocity"], axis=1).max() <= SPEED_C0 * 62.64 + 10
    _, first = run.frame(0)
    assert np.abs(first["velocity"]).max() == 0.0
    # Every other writer holds the same frames.
    assert len(read_pvd(out / "particles.pvd")) == frames
    diag = read_diagnostics(out / "diagnostics.csv")
    assert list(diag["time"]) == pytest.approx(list(run.times))
    assert all(math.isfinite(e) for e in diag["kinetic_energy"])
    assert vtk_point_counts(out / "particles.vtkhdf") == [N] * frames


def test_overflowing_eos_stops_at_once_naming_c0(tmp_path):
    """c0 = 1e200: rho0 c0^2 is inf, the first accelerations nan. No state passes: no frame."""
    out = tmp_path / "run"
    proc = _run(out, "--set", "particles.dx=0.1", "--set", "fluid.c0=1e200", "--set",
                "time.dt=1e-4", "--end-time", "0.01", "--threads", "1")
    line = _error_line(proc)
    m = HEAD.search(line)
    assert m and int(m.group(1)) == 0 and int(m.group(3)) > 0, line
    assert "non-finite acceleration" in line
    assert "likely cause: fluid.c0 = 1e+200 m/s: the equation of state's stiffness" in line
    info = json.loads((out / "run.json").read_text())
    assert info["status"].startswith("failed: blow-up at step 0")
    assert info["frames"] == 0
    assert "no state passed the blow-up check" in proc.stderr


def test_mach_above_one_is_named(tmp_path):
    """Adaptive steps, c0 = 5 m/s for a 6.3 m/s flow: the compression passes 1/2."""
    out = tmp_path / "run"
    proc = _run(out, "--set", "particles.dx=0.1", "--set", "fluid.c0=5.0", "--end-time", "2.0",
                "--threads", "1", "-q")
    line = _error_line(proc)
    assert HEAD.search(line), line
    assert "dt in force: adaptive" in line
    assert "likely cause: the Mach number is" in line and "raise fluid.c0" in line
    assert json.loads((out / "run.json").read_text())["status"].startswith("failed: blow-up")


def test_the_adaptive_step_completes(tmp_path):
    """The control: the same coarse case with adaptive steps passes the guard to the end."""
    out = tmp_path / "run"
    proc = _run(out, "--set", "particles.dx=0.1", "--end-time", "1.0", "--threads", "1", "-q")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "run.json").read_text())["status"] == "completed"


# -- the check and the diagnostics, in-process ------------------------------------------------

def _state(n=8, dim=2):
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 1, (dim, n))
    vel = rng.uniform(-1, 1, (dim, n))
    rho = np.full(n, 1000.0)
    acc = rng.uniform(-10, 10, (dim, n))
    kind = np.zeros(n, dtype=np.int8)
    kind[-1] = 1
    return pos, vel, rho, acc, kind


@pytest.mark.parametrize("array,slot,value,expected", [
    (None, 0, 0.0, 0),
    ("pos", 2, math.nan, 1), ("pos", 2, math.inf, 1), ("vel", 3, math.nan, 1),
    ("vel", 3, 100.0, 1),  # faster than the bound (10 m/s)
    ("vel", 7, 100.0, 0),  # a boundary particle moves as prescribed: not bounded
    ("vel", 7, math.nan, 1),  # but must be finite
    ("rho", 1, math.nan, 1), ("rho", 1, 1501.0, 1), ("rho", 1, 1499.0, 0),
    ("rho", 1, 300.0, 0),  # a summation deficit (free surface, splash): not an error
    ("rho", 1, -1.0, 1), ("rho", 1, 0.0, 1),
    ("acc", 4, math.nan, 1), ("acc", 7, math.nan, 0),  # boundary accelerations are unused
])
def test_count_bad(array, slot, value, expected):
    pos, vel, rho, acc, kind = _state()
    arrays = {"pos": pos, "vel": vel, "rho": rho, "acc": acc}
    if array is not None:
        a = arrays[array]
        if a.ndim == 2:
            a[0, slot] = value
        else:
            a[slot] = value
    assert count_bad(pos, vel, rho, acc, kind, 10.0**2, 1500.0) == expected


def test_speed_bound():
    # 5 c0 plus the free fall over the domain diagonal.
    assert speed_bound(10.0, np.array([0.0, -9.81]), 5.0) == pytest.approx(
        50.0 + math.sqrt(2 * 9.81 * 5.0))
    assert speed_bound(10.0, np.zeros(3), 5.0) == 50.0


def test_diagnostics_show_a_nan_state_as_nan():
    """max() drops NaN: a blown-up state must not read as at rest (max speed 0.0)."""
    pos, vel, rho, _, kind = _state()
    vel[:] = 0.0
    d = frame_diagnostics(pos, vel, rho, kind, 1.0, np.array([0.0, -9.81]), 1000.0)
    assert d["max_speed"] == 0.0
    vel[1, 2] = math.nan
    d = frame_diagnostics(pos, vel, rho, kind, 1.0, np.array([0.0, -9.81]), 1000.0)
    assert math.isnan(d["max_speed"]) and math.isnan(d["kinetic_energy"])
    vel[1, 2] = 0.0
    rho[3] = math.nan
    d = frame_diagnostics(pos, vel, rho, kind, 1.0, np.array([0.0, -9.81]), 1000.0)
    assert math.isnan(d["max_density_error"]) and math.isnan(d["max_compression"])
