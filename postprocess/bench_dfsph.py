"""Time to solution, DFSPH against WCSPH: the same case run with both schemes (sphcli run,
same threads), printing wall time, steps, solver iterations, particle-steps/s and the
density error of each (docs/dfsph.md).

    python postprocess/bench_dfsph.py [CASE] [--end 0.1] [--threads 2] [--set KEY=VALUE ...]

CASE defaults to cases/dam_break_3d.toml. DFSPH runs with the container's walls as
--layers (default 2) layers of boundary particles (it needs them: collision planes give the
fluid at a wall no pressure); WCSPH as the case has it. The density error of both is read
the same way, from the frames: the compression max(rho/rho0 - 1, 0) over the fluid (a free
surface's summation deficit is not an error of either scheme), its mean over the fluid
averaged over the frames after t = 0, and its largest value in any frame. Runs go to a
scratch folder (--keep DIR keeps them).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _run(case: Path, out: Path, scheme: str, end: float, threads: int, frames: int,
         layers: int, sets: list[str]) -> dict:
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out), "-q",
           "--overwrite", "--threads", str(threads), "--end-time", str(end),
           "--set", f"output.every={end / frames!r}", "--set", 'output.formats=["vtkhdf"]',
           "--set", f"solver.scheme=\"{scheme}\""]
    if scheme == "dfsph":
        cmd += ["--set", f"container.boundary_layers={layers}"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{scheme}: sphcli run failed ({proc.returncode}):\n{proc.stderr}")
    return json.loads((out / "run.json").read_text())


def _density_errors(out: Path, rho0: float) -> tuple[float, float]:
    from sphcli.io import read_vtkhdf

    r = read_vtkhdf(out / "particles.vtkhdf")
    means, biggest = [], 0.0
    for k in range(1, r.n_frames):
        _, f = r.frame(k)
        c = np.maximum(f["density"][f["kind"] == 0] / rho0 - 1.0, 0.0)
        means.append(float(c.mean()))
        biggest = max(biggest, float(c.max()))
    return float(np.mean(means)), biggest


def _iterations(out: Path) -> tuple[float, float] | None:
    from sphcli.io import read_diagnostics

    d = read_diagnostics(out / "diagnostics.csv")
    if "density_iterations_mean" not in d:
        return None
    steps = np.diff(d["step"])
    dens = float(np.nansum(d["density_iterations_mean"][1:] * steps))
    div = float(np.nansum(d["divergence_iterations_mean"][1:] * steps))
    return dens, div


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(REPO / "cases" / "dam_break_3d.toml"))
    ap.add_argument("--end", type=float, default=0.1, help="simulated end time (s)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=4, help="frames after t = 0 (the density "
                    "error is read from them)")
    ap.add_argument("--layers", type=int, default=2, help="DFSPH's container boundary layers")
    ap.add_argument("--schemes", default="wcsph,dfsph")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--keep", type=Path, help="keep the runs in this folder")
    a = ap.parse_args(argv)
    from sphcli.case.load import load_case

    case = Path(a.case)
    rho0 = load_case(case, a.sets).fluid.rho0
    rows = []
    with tempfile.TemporaryDirectory(prefix="sphcli-bench-dfsph-") as tmp:
        base = a.keep or Path(tmp)
        for scheme in a.schemes.split(","):
            out = base / scheme
            info = _run(case, out, scheme, a.end, a.threads, a.frames, a.layers, a.sets)
            mean_err, max_err = _density_errors(out, rho0)
            its = _iterations(out)
            rows.append((scheme, info, mean_err, max_err, its))
    print(f"{case.name} to t = {a.end:g} s, {a.threads} thread(s)")
    print(f"{'scheme':>7} {'particles':>10} {'wall s':>8} {'setup s':>8} {'steps':>7} "
          f"{'mean dt':>9} {'dens it/step':>12} {'div it/step':>11} {'M part-steps/s':>15} "
          f"{'mean compr.':>11} {'max compr.':>10}")
    for scheme, info, mean_err, max_err, its in rows:
        steps = info["steps"]
        d_it = f"{its[0] / steps:12.2f}" if its else f"{'-':>12}"
        v_it = f"{its[1] / steps:11.2f}" if its else f"{'-':>11}"
        print(f"{scheme:>7} {info['particles']:>10d} {info['wall_time_s']:8.2f} "
              f"{info['setup_time_s']:8.2f} {steps:7d} {a.end / steps:9.2e} {d_it} {v_it} "
              f"{info['particle_steps_per_s'] / 1e6:15.3f} {mean_err:11.2e} {max_err:10.2e}")
    print("(wall s: the whole run, setup included; particles: with DFSPH's wall layers)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
