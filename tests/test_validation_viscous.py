"""Viscous flows against analytic solutions (sphcli/data/reference/analytic.md):
start-up Poiseuille and Couette flow (Morris, Fox & Zhu 1997), and the pairing
instability experiment of cases/pairing_2d.toml."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli.io import read_vtkhdf
from sphcli.validation.analytic import COUETTE_V0, couette, poiseuille, poiseuille_umax
from sphcli.validation.viscous import L, mid_gap, profile
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]


def run(case: str, out: Path, *sets: str) -> Path:
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases" / case), "-o",
           str(out), "--threads", "2", "-q"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def poiseuille_run(tmp_path_factory):
    # Frames at nu t / L^2 = 0.1125 and 0.5 (t = 0.1125 s, 0.5 s).
    return run("poiseuille_2d.toml", tmp_path_factory.mktemp("pois") / "run",
               "output.every=0.0125")


# Poiseuille to nu t / L^2 = 0.5 and Couette to 0.225 are slow (make test-slow); make test
# keeps both through the quick validation suite (test_validate.py: the same runs, shorter,
# against the same 5 % / 2 % and 1 % / 1 % bounds).
@pytest.mark.slow
@pytest.mark.parametrize("t_star", [0.1125, 0.5])
def test_poiseuille_centre_line(poiseuille_run, t_star):
    y, u, t = profile(poiseuille_run, t_star)
    uc = mid_gap(y, u)
    exact = poiseuille(L / 2, t)
    # Issue bound: 5 %. Measured here: +0.1 % (cubic spline, H = 2.6 dx, 40 particles
    # across, no-slip walls of boundary particles with Adami's ghost velocities).
    assert abs(uc / exact - 1) < 0.05
    # And the whole profile: L2 error relative to the steady centre-line speed.
    assert np.sqrt(np.mean((u - poiseuille(y, t)) ** 2)) / poiseuille_umax() < 0.02


@pytest.fixture(scope="module")
def couette_run(tmp_path_factory):
    return run("couette_2d.toml", tmp_path_factory.mktemp("cou") / "run",
               "output.every=0.0225", "time.end=0.225")


@pytest.mark.slow
@pytest.mark.parametrize("t_star", [0.045, 0.1125, 0.225])
def test_couette_mid_gap(couette_run, t_star):
    y, u, t = profile(couette_run, t_star)
    um, V0 = mid_gap(y, u), COUETTE_V0
    assert abs(um - couette(L / 2, t)) / V0 < 0.01
    assert np.sqrt(np.mean((u - couette(y, t)) ** 2)) / V0 < 0.01


def _min_neighbour_distance(points: np.ndarray) -> float:
    """Smallest particle separation in the periodic unit square."""
    x = points[:, :2] % 1.0
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d)
    r2 = (d**2).sum(-1)
    np.fill_diagonal(r2, np.inf)
    return float(np.sqrt(r2.min()))


@pytest.mark.parametrize("gradient_kernel,near,pairs", [
    ("poly6", False, True),  # slope -> 0 at r -> 0: particles pair up
    ("wendland_c2", False, False),
    ("spiky", False, False),
    ("poly6", True, False),  # near-pressure (Clavet et al. 2005) relieves it
])
def test_pairing_instability(tmp_path, gradient_kernel, near, pairs):
    sets = ["particles.density_kernel=poly6", f"particles.gradient_kernel={gradient_kernel}",
            "time.end=10.0"]
    if near:
        sets += ["near_pressure.enabled=true", "near_pressure.k=2.0",
                 "near_pressure.k_near=2.0"]
    out = run("pairing_2d.toml", tmp_path / "run", *sets)
    r = read_vtkhdf(out / "particles.vtkhdf")
    dx = 0.05
    start = _min_neighbour_distance(r.frame(0)[0]) / dx
    end = _min_neighbour_distance(r.frame(r.n_frames - 1)[0]) / dx
    assert start > 0.85  # the jittered lattice
    if pairs:
        assert end < 0.2, f"expected pairs, nearest neighbours at {end:.3f} dx"
    else:
        assert end > 0.8, f"expected no pairing, nearest neighbours at {end:.3f} dx"
