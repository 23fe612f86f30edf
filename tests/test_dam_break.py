"""Validation: the 2D dam break (cases/dam_break_2d.toml, a 1 x 2 column, a = 1 m) against
Martin, J. C. & Moyce, W. J. (1952), "An experimental study of the collapse of liquid
columns on a rigid horizontal plane", Phil. Trans. R. Soc. A 244, 312-324, Tables 2 and 6
(n^2 = 2), as shipped in sphcli/data/reference/ (a missing file fails these tests).

One run of the shipped case to t = 0.66 s, i.e. T = 2.9 and tau = 2.07, is shared by all
tests of this module: at dx = 0.04 (1 250 particles) in make test, at the shipped dx = 0.02
(5 000 particles, 6-10 s on 2 cores) in make test-slow.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from martin_moyce import check_front, check_height
from sphcli.analysis import column_height, dam_break_series, run_dx, surge_front
from sphcli.io import read_diagnostics, read_vtkhdf
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASE = REPO / "cases" / "dam_break_2d.toml"
G, A = 9.81, 1.0  # gravity; column width a (the case's block is 1 m wide, 2 m tall)
END_TIME = 0.66  # T = 2.92 > 2.5 and tau = 2.07 > 2 (the ranges checked below)


# The shipped resolution is slow (make test-slow); make test runs the same checks at twice
# the spacing (1 250 particles, an eighth of the work), where they hold as well (measured
# at dx = 0.04: front 4.5-10 % ahead of the experiment, height within 4 %).
@pytest.fixture(scope="module", params=[pytest.param(0.04, id="dx0.04"),
                                        pytest.param(0.02, id="dx0.02", marks=pytest.mark.slow)])
def run_dir(tmp_path_factory, request):
    out = tmp_path_factory.mktemp("dam_break") / "dam_break_2d"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(CASE), "-o", str(out),
                           "--end-time", str(END_TIME), "--set", "output.every=0.02",
                           "--set", f"particles.dx={request.param}", "--threads", "2", "-q"],
                          capture_output=True, text=True, timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def series(run_dir):
    return dam_break_series(run_dir, run_dx(run_dir))


def test_run_completed(run_dir):
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"] == "completed"
    dx = info["dx"]
    assert dx in (0.04, 0.02) and info["particles"] == round(2.0 / dx**2)  # the 1 x 2 column
    assert math.isclose(info["t_end"], END_TIME)
    frames = read_vtkhdf(run_dir / "particles.vtkhdf")
    assert frames.n_frames == 34  # t = 0, 0.02, ..., 0.66
    d = read_diagnostics(run_dir / "diagnostics.csv")
    assert len(d["time"]) == frames.n_frames
    # No particle left the tank, and the flow only dissipates energy (no blow-up).
    assert (d["penetrations"] == 0).all()
    energy = d["kinetic_energy"] + d["potential_energy"]
    assert np.all(np.diff(energy) <= 1e-4 * energy[0])
    assert energy[-1] > 0.9 * energy[0]  # but not wildly (3.6 % is lost by t = 0.66 s)
    assert d["kinetic_energy"][-1] > 0.01 * energy[0]


def test_surge_front_against_martin_moyce(series):
    check_front(series, A)


def test_column_height_against_martin_moyce(series):
    """Measured at dx = 0.02: within 4 % of the experiment for tau <= 2 (within 11 % to
    tau = 2.45). The bound leaves room for the height estimator's resolution (dx / 2 of a
    2 m column, 0.5 %) and for run-to-run changes of the solver."""
    assert series.height[0] / (2.0 * A) == pytest.approx(1.0, abs=0.01)
    check_height(series, A)


def test_front_estimators_ignore_droplets_and_wall_films():
    dx = 0.02
    # A 1 x 1 block of lattice fluid against the wall at x = 0, lying on the floor y = 0.
    x, y = np.meshgrid((np.arange(50) + 0.5) * dx, (np.arange(50) + 0.5) * dx)
    block = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    assert surge_front(block, dx) == pytest.approx(1.0, abs=1e-9)
    assert column_height(block, dx) == pytest.approx(1.0, abs=1e-9)
    droplet = np.array([[1.5, 0.1, 0.0], [1.505, 0.11, 0.0], [1.51, 0.1, 0.0]])
    lone_tip = np.array([[1.01, 0.01, 0.0]])
    pts = np.vstack([block, droplet, lone_tip])
    assert surge_front(pts, dx) == pytest.approx(1.0, abs=1e-9)
    # A film one particle wide climbing the wall to y = 1.5, and a droplet above the column.
    film = np.column_stack([np.zeros(40), 1.005 + 0.0125 * np.arange(40), np.zeros(40)])
    pts = np.vstack([block, film, [[0.05, 1.8, 0.0]]])
    assert column_height(pts, dx) == pytest.approx(1.0, abs=1e-9)


def test_postprocess_plot(run_dir, tmp_path):
    script = REPO / "postprocess" / "dam_break_front.py"
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                          text=True, timeout=scaled(60))
    assert proc.returncode == 0 and "RUN_DIR" in proc.stdout
    png = tmp_path / "plots" / "front.png"
    proc = subprocess.run([sys.executable, str(script), str(run_dir), str(run_dir), "-o",
                           str(png)], capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000
    proc = subprocess.run([sys.executable, str(script), str(tmp_path), "-o",
                           str(tmp_path / "x.png")], capture_output=True, text=True,
                          timeout=scaled(60))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
