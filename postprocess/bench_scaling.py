"""How the step's cost and memory grow with the particle count (docs/performance.md, "Size"):
runs `sphcli bench` on one case at several resolutions, each in its own process, and prints
the particles, the throughput and that process's peak resident memory, then the bytes per
particle read off the peak memory's growth between the sizes (a least-squares line through
them: its slope is the memory per particle, its intercept the fixed baseline).

    python postprocess/bench_scaling.py [CASE] --sizes 1e4,1e5,1e6,1e7 --threads 2 --steps 5

CASE defaults to cases/dam_break_3d.toml. Each size sets particles.dx so that the case's
fluid particle count is about that size (the count scales as dx^-dim from the case's own
dx). The peak memory is the child's ru_maxrss (os.wait4): setup, the compiled passes and
the timed steps, measured, not estimated.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _run(case: Path, dx: float, threads: int, steps: int, sets: list[str]) -> tuple[dict, int]:
    """One `sphcli bench --json` at dx: (its result, peak RSS in bytes)."""
    cmd = [sys.executable, "-m", "sphcli.cli", "bench", str(case), "--json",
           "--threads", str(threads), "--steps", str(steps),
           "--set", f"particles.dx={dx!r}"]
    for s in sets:
        cmd += ["--set", s]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            raise SystemExit(f"sphcli bench at dx = {dx:g} failed ({proc.returncode}):\n"
                             f"{err.read()}")
        res = json.loads(out.read())
    return res, int(usage.ru_maxrss) * 1024  # Linux reports KiB


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(REPO / "cases" / "dam_break_3d.toml"))
    ap.add_argument("--sizes", default="1e4,1e5,1e6", help="comma-separated particle counts")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5, help="timed steps per size")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    from sphcli.case.load import CaseError, load_case
    from sphcli.model import derive
    from sphcli.state import initial_state

    case = Path(a.case)
    try:
        c = load_case(case, a.sets)
        model = derive(c)
    except (OSError, ValueError, CaseError) as e:  # say it (a ModelError is a ValueError)
        raise SystemExit(f"bench_scaling: {e}") from None
    n0 = int((initial_state(c, model.bodies, model.hydrostatics).kind == 0).sum())
    dim = c.domain.dimension
    rows = []
    for size in (float(s) for s in a.sizes.split(",")):
        dx = c.particles.dx * (n0 / size) ** (1.0 / dim)
        res, rss = _run(case, dx, a.threads, a.steps, a.sets)
        r = res["results"][0]
        rows.append((res["particles"], dx, r["particle_steps_per_s"], r["ms_per_step"], rss))
        print(f"{res['particles']:>10d} particles (dx = {dx:.5g}): "
              f"{r['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
              f"{r['ms_per_step']['total']:9.1f} ms a step, peak RSS {rss / 2**20:8.0f} MiB",
              flush=True)
    if len(rows) >= 2:
        n = np.array([row[0] for row in rows], dtype=np.float64)
        m = np.array([row[4] for row in rows], dtype=np.float64)
        slope, base = np.polyfit(n, m, 1)
        print(f"peak RSS = {base / 2**20:.0f} MiB + {slope:.0f} B x particles "
              f"(least squares over {len(rows)} sizes; {a.threads} thread(s))")
        for (p, _, _, _, rss) in rows:
            print(f"  {p:>10d}: {(rss - base) / p:7.0f} B a particle above the baseline")
    if not math.isfinite(rows[-1][2]):
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
