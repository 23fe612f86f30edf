"""Density diffusion in the hydrostatic tank (cases/hydrostatic_2d.toml: water 0.9 m deep,
g = 1, walls of three layers of boundary particles, H = 3 dx) with continuity density,
after 4 s: the mean pressure error of each depth band below the top layer (% of
rho0 g H, sphcli.validation.hydrostatic.band_errors), with the corrected diffusion
(Fourtakas et al. 2019), the uncorrected one (Molteni & Colagrossi 2009) and none.

Measured (postprocess/diffusion_hydrostatic.py; docs/physics.md has the tables):
  dx = 0.02 m  none      +2.14 +1.83 +1.65 +0.99 +0.09 %
               fourtakas +1.96 +1.67 +1.34 +0.75 -0.04 %
               molteni   -1.47 +1.14 +1.20 +0.61 -0.21 %
  dx = 0.04 m  none      -0.25 -0.73 -0.96 -1.55 -2.32 %
               fourtakas -0.72 -1.07 -1.43 -1.89 -2.38 %
               molteni   -7.08 -3.01 -1.77 -2.22 -2.76 %
(bands y 0-0.05, 0.05-0.15, 0.15-0.3, 0.3-0.6, 0.6-0.85 m). The corrected term leaves the
profile as continuity density alone makes it, band for band; the uncorrected one lowers
the pressure at the floor, its known drift. The profile of continuity density itself is
not within 1 % at dx = 0.02 m (+2.1 % at the floor, with or without diffusion: a bias of
the continuity form in this tank, where summation density reads +0.8 %), so the bounds
below are relative to it.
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
from diffusion_hydrostatic import VARIANTS, resolution  # noqa: E402

END = 4.0
BANDS = ((0.0, 0.05), (0.05, 0.15), (0.15, 0.3), (0.3, 0.6), (0.6, 0.85))


def tank(out: Path, variant: str, dx: float):
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases/hydrostatic_2d.toml"),
           "-o", str(out), "--threads", "2", "-q", "--set", f"time.end={END}",
           "--set", f"output.every={END}", "--set", 'output.formats=["vtkhdf"]']
    for s in VARIANTS[variant] + (resolution(dx) if dx != 0.02 else []):
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(900))
    assert proc.returncode == 0, proc.stderr
    x, p, v = fluid_frame(out, END)
    errors = np.array([mean for _a, _b, mean, _mx, _n in band_errors(x, p, BANDS)])
    return errors, float(np.linalg.norm(v, axis=1).max() / np.sqrt(G * DEPTH))


def check(runs, drift):
    none, fou, mol = (runs[v][0] for v in ("continuity", "fourtakas", "molteni"))
    # at rest: speeds below 1 % of sqrt(g H), the start-up waves' scale
    assert max(s for _e, s in runs.values()) < 0.01, runs
    # the corrected term keeps continuity's profile, band for band (0.5 % of rho0 g H:
    # measured 0.18-0.47 %)
    assert np.abs(fou - none).max() < 0.005, (fou, none)
    # the uncorrected one drifts at the floor: its floor band lies `drift` below
    assert mol[0] < fou[0] - drift, (mol, fou)
    # and less so above: the drift is the floor's (a cut-off kernel), not the profile's
    assert fou[1] - mol[1] < fou[0] - mol[0]


def test_corrected_diffusion_keeps_the_profile_coarse(tmp_path):
    """dx = 0.04 m, walls and H scaled with it: the uncorrected floor drift is 6.4 % of
    rho0 g H below the corrected (measured); bound 3 %."""
    runs = {v: tank(tmp_path / v, v, 0.04) for v in ("continuity", "fourtakas", "molteni")}
    check(runs, 0.03)
    # at this resolution the corrected form is within 2.5 % everywhere (the top band's
    # -2.4 % is the coarse free surface's, every variant has it)
    assert np.abs(runs["fourtakas"][0]).max() < 0.025


@pytest.mark.slow
def test_corrected_diffusion_keeps_the_profile(tmp_path):
    """dx = 0.02 m, the shipped case: the uncorrected floor drift is 3.4 % below the
    corrected (measured); bound 2 %. The corrected form is within 2.5 % of rho0 g H in every
    band (continuity density's own +2.1 % bias at the floor; see the module's doc)."""
    runs = {v: tank(tmp_path / v, v, 0.02) for v in ("continuity", "fourtakas", "molteni")}
    check(runs, 0.02)
    assert np.abs(runs["fourtakas"][0]).max() < 0.025
