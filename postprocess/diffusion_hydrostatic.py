#!/usr/bin/env python3
"""Density diffusion in the hydrostatic tank (cases/hydrostatic_2d.toml): the pressure's
band means against rho0 g (H - y) after T seconds, for summation density, continuity density
without diffusion, with the corrected (Fourtakas et al. 2019; the shipped case) and with the
uncorrected (Molteni & Colagrossi 2009) diffusion, one run after another.

    python postprocess/diffusion_hydrostatic.py [--end 4] [--dx 0.02] [--start hydrostatic]
                                                [--threads 1] [-o DIR]

Prints one row per variant: each depth band's mean error (% of rho0 g H; the bands of
sphcli.validation.hydrostatic, below the top layer of particles) and the largest speed over
sqrt(g H). The floor band (y < 0.05 m) shows the uncorrected form's drift. --start none
starts the water at rho0 on the lattice (blocks.0.pressure = "none"): the column falls and
its start-up oscillation is still 1-2 % of rho0 g H at t = 4 s (docs/physics.md).
"""
from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from sphcli.validation.hydrostatic import BANDS, DEPTH, G, band_errors, fluid_frame

REUSE = False
REPO = Path(__file__).resolve().parents[1]
CASE = REPO / "cases" / "hydrostatic_2d.toml"
_CONTINUITY = ["particles.density=continuity"]
VARIANTS = {
    "summation": ["particles.density=mass", "density_diffusion.enabled=false"],
    "continuity": [*_CONTINUITY, "density_diffusion.enabled=false"],
    "fourtakas": [*_CONTINUITY, "density_diffusion.enabled=true",
                  "density_diffusion.form=fourtakas"],
    "molteni": [*_CONTINUITY, "density_diffusion.enabled=true",
                "density_diffusion.form=molteni"],
}
STARTS = ("hydrostatic", "none")  # blocks.0.pressure


def resolution(dx: float) -> list[str]:
    """--set overrides for another dx: the walls three layers (3 dx) thick, H = 3 dx, as in
    the shipped case (its blocks are cut for dx = 0.02 m)."""
    w = 3 * dx
    return [f"particles.dx={dx!r}", f"domain.lower=[{-w!r}, {-w!r}]",
            f"domain.upper=[{2 + w!r}, 1.2]",
            f"blocks.1.lower=[{-w!r}, {-w!r}]", f"blocks.1.upper=[{2 + w!r}, 0.0]",
            f"blocks.2.lower=[{-w!r}, 0.0]", "blocks.2.upper=[0.0, 1.2]",
            "blocks.3.lower=[2.0, 0.0]", f"blocks.3.upper=[{2 + w!r}, 1.2]"]


def settings(name: str, dx: float, start: str = "hydrostatic") -> list[str]:
    """The --set overrides of one variant at dx with the given start."""
    return [*VARIANTS[name], f"blocks.0.pressure={start}",
            *(resolution(dx) if dx != 0.02 else [])]


def run(name: str, out: Path, end: float, dx: float, threads: int,
        start: str = "hydrostatic") -> Path:
    run_dir = out / f"{name}_{start}_dx{dx:g}_t{end:g}"
    if (run_dir / "particles.vtkhdf").exists() and REUSE:
        return run_dir
    sets = [f"time.end={end!r}", f"output.every={end!r}", "output.formats=[\"vtkhdf\"]",
            *settings(name, dx, start)]
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(CASE), "-o", str(run_dir),
           "--threads", str(threads), "-q", "--overwrite"]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True)
    return run_dir


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--end", type=float, default=4.0)
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--start", choices=STARTS, default="hydrostatic",
                    help="the water's initial state (blocks.0.pressure)")
    ap.add_argument("--variant", action="append", choices=sorted(VARIANTS))
    ap.add_argument("-o", "--out", type=Path, default=Path("runs/diffusion_hydrostatic"))
    ap.add_argument("--reuse", action="store_true", help="read the runs already in -o")
    a = ap.parse_args(argv)
    global REUSE
    REUSE = a.reuse
    names = a.variant or list(VARIANTS)
    # the bands below the top layer of particles (at a coarse dx the top band holds none)
    bands_used = tuple(b for b in BANDS if b[1] <= DEPTH - a.dx + 1e-9) if a.dx > 0.02 else BANDS
    print("variant    " + "  ".join(f"y {lo:g}-{hi:g}" for lo, hi in bands_used)
          + "  max|v|/sqrt(gH)")
    for name in names:
        d = run(name, a.out, a.end, a.dx, a.threads, a.start)
        x, p, v = fluid_frame(d, a.end)
        bands = band_errors(x, p, bands_used)
        speed = float(np.linalg.norm(v, axis=1).max() / math.sqrt(G * DEPTH))
        print(f"{name:10s} " + "  ".join(f"{100 * m:+7.2f}%" for *_, m, _mx, _n in bands)
              + f"  {speed:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
