"""Density diffusion in the hydrostatic tank (cases/hydrostatic_2d.toml: water 0.9 m deep,
g = 1, walls of three layers of boundary particles, H = 3 dx, the water started at rest,
blocks.0.pressure = "hydrostatic") with continuity density, after 4 s: the mean pressure
error of each depth band below the top layer (% of rho0 g H,
sphcli.validation.hydrostatic.band_errors), with the corrected diffusion (Fourtakas et al.
2019; the shipped case), the uncorrected one (Molteni & Colagrossi 2009) and none.

Measured at dx = 0.02 m (postprocess/diffusion_hydrostatic.py; docs/physics.md has the
tables), bands y 0-0.05, 0.05-0.15, 0.15-0.3, 0.3-0.6, 0.6-0.85 m:
  2 m wide (shipped)  none      +0.75 +0.69 +0.32 +0.03 -0.32 %
                      fourtakas +0.89 +0.64 +0.35 +0.02 -0.33 %
                      molteni   -2.61 -0.01 +0.12 -0.19 -0.51 %
  0.5 m wide          see test_corrected_diffusion_holds_one_percent_narrow
Started hydrostatic, these are steady from t = 0.5 s on (to 0.2 %): a static profile, not a
reading of the start-up oscillation (started at rho0, that oscillation is still 1-2 % of
rho0 g H at t = 4 s, and the t = 4 s reading depends on its phase). What is left is mostly
the kernel's lattice gradient error: with wendland_c2 at H = 3 dx, -m sum_j y_ji d_y W_ij
is 0.992 on the lattice, so the pressure gradient at rest is 0.8 % steep, +0.8 % of
rho0 g H at the floor. The corrected term keeps continuity's profile, band for band; the
uncorrected one lowers the pressure at the floor, its known drift.

Coarser tanks do not answer the 1 % question: at dx = 0.04 m the lattice fills 22 rows
(0.88 m, not 0.9: -2.2 % in every band) and the floor band is one row.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli.validation.hydrostatic import DEPTH, G, band_errors, fluid_frame
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "postprocess"))
from diffusion_hydrostatic import settings  # noqa: E402

END = 4.0
BANDS = ((0.0, 0.05), (0.05, 0.15), (0.15, 0.3), (0.3, 0.6), (0.6, 0.85))


def tank(out: Path, variant: str, dx: float = 0.02, end: float = END):
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases/hydrostatic_2d.toml"),
           "-o", str(out), "--threads", "2", "-q", "--set", f"time.end={end}",
           "--set", f"output.every={end}", "--set", 'output.formats=["vtkhdf"]']
    for s in settings(variant, dx):
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(900))
    assert proc.returncode == 0, proc.stderr
    x, p, v = fluid_frame(out, end)
    errors = np.array([mean for _a, _b, mean, _mx, _n in band_errors(x, p, BANDS)])
    return errors, float(np.linalg.norm(v, axis=1).max() / np.sqrt(G * DEPTH))


def check_profile(runs):
    """Issue 12: with the corrected diffusion, every band within 1 % of rho0 g H, the water
    at rest, and the profile continuity density alone gives."""
    none, fou = runs["continuity"][0], runs["fourtakas"][0]
    # at rest: speeds below 1 % of sqrt(g H), the start-up waves' scale
    assert max(s for _e, s in runs.values()) < 0.01, runs
    assert np.abs(fou).max() < 0.01, fou
    # the corrected term keeps continuity's profile, band for band (0.5 % of rho0 g H:
    # measured 0.14 % at most)
    assert np.abs(fou - none).max() < 0.005, (fou, none)


def check_drift(runs, drift):
    """The uncorrected term drifts at the floor: its floor band lies `drift` below the
    corrected one's, and less so above (the drift is the floor's, a cut-off kernel, not the
    profile's)."""
    fou, mol = runs["fourtakas"][0], runs["molteni"][0]
    assert mol[0] < fou[0] - drift, (mol, fou)
    assert abs(mol[0]) > abs(fou[0]), (mol, fou)
    assert fou[1] - mol[1] < fou[0] - mol[0], (mol, fou)


def test_corrected_diffusion_holds_one_percent_at_the_shipped_dx(tmp_path):
    """The shipped tank and resolution (dx = 0.02 m) to t = 1 s: started at rest, the profile
    is steady from t = 0.5 s (the floor band of the corrected form reads +0.85, +0.80,
    +0.84, +0.89 % at t = 1, 2, 3, 4 s, measured), so t = 1 s shows the state of t = 4 s:
    every band within 1 % (measured +0.85 % at most)."""
    runs = {v: tank(tmp_path / v, v, 0.02, 1.0) for v in ("continuity", "fourtakas")}
    check_profile(runs)


def test_uncorrected_diffusion_drifts_at_the_floor_coarse(tmp_path):
    """dx = 0.04 m (walls and H scaled with it) to t = 4 s: the uncorrected floor band lies
    6.5 % of rho0 g H below the corrected one (measured: -7.71 against -1.24 %); bound 3 %.
    (The 1 % bound is not asked of this resolution: its lattice fills 0.88 m of the 0.9.)"""
    runs = {v: tank(tmp_path / v, v, 0.04) for v in ("fourtakas", "molteni")}
    check_drift(runs, 0.03)


@pytest.mark.slow
def test_corrected_diffusion_holds_one_percent(tmp_path):
    """The shipped tank, dx = 0.02 m, to t = 4 s: the corrected form within 1 % of rho0 g H
    in every band (measured +0.89 % at the floor); the uncorrected floor drift 3.5 % below
    it (measured: -2.61 against +0.89 %); bound 2 %."""
    runs = {v: tank(tmp_path / v, v) for v in ("continuity", "fourtakas", "molteni")}
    check_profile(runs)
    check_drift(runs, 0.02)
