"""Hydrostatic tank with walls of boundary particles (sphcli/data/reference/analytic.md,
Adami, Hu & Adams 2012): after the damped start, p = rho0 g (H - y) below the top layer of
particles, the water at rest, nothing through the walls."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli.validation.hydrostatic import (
    DEPTH,
    DX,
    P_SCALE,
    RHO0,
    G,
    band_errors,
    fluid_frame,
    gauge_errors,
)
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]

# Slow (make test-slow). make test keeps these checks through the quick validation suite
# (test_validate.py), which runs the same tank to t = 4 s and bounds the same band, gauge,
# speed and penetration errors. There is no coarser counterpart: at dx = 0.04 (walls 3 layers,
# H = 3 dx) the top band reads -2.2 %, the gauges 3.5 % and particles enter the side walls.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tank(tmp_path_factory):
    out = tmp_path_factory.mktemp("hydro") / "run"
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases/hydrostatic_2d.toml"),
           "-o", str(out), "--threads", "2", "-q", "--set", "time.end=4.0",
           "--set", "output.every=1.0", "--set", "output.probe_every=0.25",
           # probes sampled during the run (probes.csv)
           "--set", "probes.0.name=p03", "--set", "probes.0.position=[1.0, 0.3]",
           "--set", "probes.1.name=level", "--set", "probes.1.kind=gauge",
           "--set", "probes.1.position=[1.0, 0.0]"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(900))
    assert proc.returncode == 0, proc.stderr
    return out


def last_frame(run_dir):
    return fluid_frame(run_dir, 4.0)


def test_pressure_profile_in_depth_bands(tank):
    # Measured at t = 4 s: every band's mean within 0.8 % of rho0 g H (docs/validation.md); the bound
    # is the 2 %. At H = 2 dx the floor band drifts to +5 % and fails.
    x, p, v = last_frame(tank)
    bands = [(0, 0.05), (0.05, 0.15), (0.15, 0.3), (0.3, 0.6), (0.6, 0.85)]
    for a, b, mean, _largest, count in band_errors(x, p, bands):  # below the top layer
        assert count > 50
        assert abs(mean) < 0.02, (a, b, mean)


def test_pressure_at_probes(tank):
    # Kernel (Shepard) interpolation of p at points on three verticals, as a pressure gauge
    # reads it: within 2 % of rho0 g H from 0.1 m above the floor to 0.1 m below the top.
    x, p, v = last_frame(tank)
    for xp, yp, err in gauge_errors(x, p, (0.5, 1.0, 1.5)):
        assert abs(err) < 0.02, (xp, yp, err)


def test_water_at_rest_and_inside(tank):
    x, p, v = last_frame(tank)
    # "At rest": speeds below 1 % of sqrt(g H), the scale of the start-up waves.
    assert np.linalg.norm(v, axis=1).max() < 0.01 * np.sqrt(G * DEPTH)
    with open(tank / "diagnostics.csv") as fh:
        pen = [int(float(r["penetrations"])) for r in csv.DictReader(fh)]
    assert max(pen) == 0
    # no particle in a wall: inside the tank's inner faces
    assert x[:, 0].min() > 0 and x[:, 0].max() < 2.0 and x[:, 1].min() > 0


def test_probes_sampled_during_the_run(tank):
    with open(tank / "probes.csv") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["time"]) for r in rows])
    np.testing.assert_allclose(t, np.arange(0.0, 4.0 + 1e-9, 0.25), atol=1e-9)
    last = rows[-1]
    # The gauge at x = 1 reads the free surface (within a particle spacing of the top
    # particle + dx/2) and the pressure probe 0.6 m below the surface the hydrostatic value.
    x, p, v = last_frame(tank)
    top = x[:, 1].max() + 0.5 * DX
    assert abs(float(last["level.height"]) - top) < DX
    assert abs(float(last["p03.pressure"]) - RHO0 * G * (DEPTH - 0.3)) < 0.02 * P_SCALE
