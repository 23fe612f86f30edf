"""The exit-1 path of `sphcli run`: a run whose state stops being finite.

The run is made to diverge on purpose: continuity density with a fixed time step at a
Courant number c0 dt / H of about 3, well past the explicit acoustic limit (the CFL
coefficient is 0.25). Nothing bounds a continuity density (a summation density is bounded by
the neighbour count, which is why the same step with the default density does not diverge),
so a sound mode grows by a factor per step until the pressure overflows. The run must then
stop with exit code 1 and one error line naming the step and time, record "failed: ..." in
run.json, and leave every frame written before the failure readable and finite.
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

from sphcli.io import read_diagnostics, read_pvd, read_vtkhdf
from timeouts import scaled
from vtkcheck import vtk_point_counts

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
END = 1.0
EVERY = 0.01
# 200 particles, H = 0.2 m, c0 = 62.6 m/s: c0 dt / H = 3.1 (adaptive stepping would take 0.25).
STEP = ("--set", "particles.dx=0.1", "--set", "time.dt=0.01", "--set", f"output.every={EVERY}",
        "--threads", "1")
DIVERGING = (*STEP, "--set", 'particles.density="continuity"', "--end-time", str(END))
MESSAGE = re.compile(r"non-finite velocity or acceleration at step (\d+), t = ([0-9.eE+-]+) s")


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("blowup") / "run"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(CASE_2D), "-o",
                           str(out), *DIVERGING], capture_output=True, text=True,
                          timeout=scaled(300))
    return out, proc


def test_exit_1_with_one_line_naming_step_and_time(failed_run):
    out, proc = failed_run
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("sphcli: error: ")]
    assert len(errors) == 1, proc.stderr
    m = MESSAGE.search(errors[0])
    assert m, errors[0]
    step, t = int(m.group(1)), float(m.group(2))
    info = json.loads((out / "run.json").read_text())
    assert step == info["steps"] and step > 0
    # The failure time is the run's last time, step dt = 0.01 s after step (fixed dt).
    assert t == pytest.approx(info["t_end"], rel=1e-5)
    assert t == pytest.approx(step * 0.01, rel=1e-9)
    assert 0 < t < END  # it did diverge before the end


def test_run_json_records_the_failure(failed_run):
    out, _ = failed_run
    info = json.loads((out / "run.json").read_text())
    assert info["status"].startswith("failed: non-finite velocity or acceleration at step ")
    assert MESSAGE.search(info["status"])
    assert info["t_end"] < END
    assert "signal" not in info


def test_frames_written_before_the_failure_are_intact(failed_run):

    out, _ = failed_run
    info = json.loads((out / "run.json").read_text())
    frames, t_fail = info["frames"], info["t_end"]
    # Frames every 0.01 s from t = 0 up to the failure time: at least a few before it.
    assert frames == round(t_fail / EVERY) + 1 and frames >= 4
    run = read_vtkhdf(out / "particles.vtkhdf")
    assert run.n_frames == frames
    assert list(run.times) == pytest.approx([EVERY * k for k in range(frames)])
    before = [k for k, t in enumerate(run.times) if t < t_fail - 0.5 * EVERY]
    assert len(before) == frames - 1
    for k in range(frames):
        pts, fields = run.frame(k)
        assert pts.shape == (200, 3) and fields["id"].tolist() == list(range(200))
        if k in before:
            # The divergence check passed at these states: every value is finite.
            assert np.isfinite(pts).all(), k
            for name in ("velocity", "density", "pressure"):
                assert np.isfinite(fields[name]).all(), (k, name)
    # The first frames are the column at rest, before the step has done damage.
    _, first = run.frame(0)
    assert np.abs(first["velocity"]).max() == 0.0
    # Every other writer closed its file cleanly too.
    assert len(read_pvd(out / "particles.pvd")) == frames
    for _, vtu in read_pvd(out / "particles.pvd"):
        assert vtu.stat().st_size > 0
    diag = read_diagnostics(out / "diagnostics.csv")
    assert len(diag["time"]) == frames
    assert diag["time"][-1] == pytest.approx(t_fail)
    assert all(math.isfinite(e) for e in diag["kinetic_energy"][:-1])
    # VTK's own reader (what ParaView uses) opens every frame.
    assert vtk_point_counts(out / "particles.vtkhdf") == [200] * frames


def test_the_same_step_with_summation_density_stays_finite(tmp_path):
    """The control: the divergence comes from the unbounded continuity density, not from a
    bug that any large fixed step triggers (a summation density is bounded)."""
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(CASE_2D), "-o",
                           str(tmp_path / "run"), *STEP, "--end-time", "0.3", "-q"],
                          capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["status"] == "completed"
