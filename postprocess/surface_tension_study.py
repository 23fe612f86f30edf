"""Surface tension (csf) on the 2D drop of cases/drop_surface_tension_2d.toml, measured as
tests/test_surface_tension.py measures it, at the test's resolution and finer, and with
the default H = 2 dx: the Laplace jump of the resting drop (over sigma / R), the aspect
ratio a square of the same area relaxes to, and the n = 2 mode's period over Rayleigh's.
Nine short runs, one thread (docs/physics.md quotes its output).

    python postprocess/surface_tension_study.py [H/dx ...]  # in a temporary folder; a table
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sphcli.case import load_case  # noqa: E402
from sphcli.guards import BlowUp  # noqa: E402
from sphcli.io.rundir import Run  # noqa: E402
from sphcli.simulation import run_case  # noqa: E402
from test_surface_tension import (  # noqa: E402 - the test's measurements
    CASE,
    MODE2,
    SQUARE,
    _centred,
    aspect,
    laplace_ratio,
    period,
    rayleigh_period,
)

VARIANTS = ((0.0008, 3.0), (0.0005, 3.0), (0.0004, 3.0), (0.0008, 2.0), (0.0008, 2.6))


def _run(folder: Path, dx: float, kappa: float, *sets: str) -> Run:
    c = load_case(CASE, (f"particles.dx={dx}", f"particles.h_over_dx={kappa}", *sets))
    run_case(c, folder, threads=1, overwrite=True)
    return Run(folder)


def _measure(base: Path, dx: float, kappa: float) -> str:
    rest = _run(base / "rest", dx, kappa, "viscosity.dissipation.rate=200",
                "output.every=0.025")
    sq = _run(base / "sq", dx, kappa, SQUARE, "viscosity.dissipation.rate=50",
              "time.end=0.3", "output.every=0.1")
    osc = _run(base / "osc", dx, kappa, MODE2, "time.end=0.5", "output.every=0.005")
    measured, _ = period(osc)
    ratio = measured / rayleigh_period(osc.frame(0).points.shape[0], dx)
    return (f"{laplace_ratio(rest, -1, dx):.3f} | {aspect(_centred(sq.frame(-1))):.4f} | "
            f"{ratio:.3f}")


def main(only: list[float]) -> None:
    print("| dx | R / dx | H / dx | Laplace jump / (sigma / R) | square's aspect at 0.3 s | "
          "n = 2 period / Rayleigh's | wall s |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for dx, kappa in VARIANTS:
            if only and kappa not in only:
                continue
            t0 = time.perf_counter()
            base = Path(tmp) / f"{dx}_{kappa}"
            try:
                cells = _measure(base, dx, kappa)
            except BlowUp as e:
                cells = f"blew up: {str(e).splitlines()[0][:60]} | | "
            print(f"| {dx} | {0.01 / dx:.1f} | {kappa:g} | {cells} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]])
