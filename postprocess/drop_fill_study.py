"""The elliptic drop (cases/drop_2d.toml) on its volume-fitted lattice (fill = "volume", the
default) and on the corner lattice (fill = "corner"): the semi-axes at A0 t = 0.8 against
the ODE's, measured as tests/test_drop.py measures them, at the test's dx = R / 12.5 and
the shipped dx = R / 25 (docs/geometry.md quotes its output). Four short runs, one thread.

    python postprocess/drop_fill_study.py          # runs in a temporary folder; prints a table
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sphcli.case import load_case  # noqa: E402
from sphcli.data import cases_dir  # noqa: E402
from sphcli.io.rundir import Run  # noqa: E402
from sphcli.simulation import run_case  # noqa: E402
from test_drop import CASE, R, ellipse, semi_axes  # noqa: E402 - the test's measurement


def main() -> None:
    print("| dx | fill | particles | long semi-axis | short semi-axis |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for dx in (0.008, 0.004):
            for fill in ("volume", "corner"):
                case = load_case(cases_dir() / CASE, (f"particles.dx={dx}",
                                                      'output.formats=["vtkhdf"]',
                                                      f"blocks.0.fill={fill}"))
                out = Path(tmp) / f"{dx}-{fill}"
                run_case(case, out, threads=1, overwrite=True)
                run = Run(out)
                a0, b0 = semi_axes(run.frame(0))
                a1, b1 = semi_axes(run.frame(-1))
                a, b = ellipse(float(run.times[-1]))
                n = run.frame(0).fields["density"].size
                print(f"| {dx} | {fill} | {n} | {(b1 / b0 * R / b - 1) * 100:+.2f} % | "
                      f"{(a1 / a0 * R / a - 1) * 100:+.2f} % |", flush=True)


if __name__ == "__main__":
    main()
