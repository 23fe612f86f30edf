#!/usr/bin/env python3
"""Time one surface reconstruction (sphcli.surface) of a lattice block at rest: the cost per
frame quoted in docs/surfaces.md. Median of --repeat runs after one warm-up (numba's 2D
kernels compile on the first).

    python postprocess/bench_surface.py --threads 1
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

# (lattice counts, dx): 3D dam break at dx = 0.05 and at its case dx = 0.027, 2D dam break
BLOCKS = (((20, 20, 40), 0.05), ((37, 37, 74), 0.027), ((100, 50), 0.02))


def lattice(counts, dx):
    axes = [(np.arange(n) + 0.5) * dx for n in counts]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(counts))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    os.environ.setdefault("RAYON_NUM_THREADS", str(args.threads))
    from sphcli.surface import SurfaceParams, reconstruct

    print(f"load average {os.getloadavg()[0]:.2f}")
    for counts, dx in BLOCKS:
        pts = lattice(counts, dx)
        p = SurfaceParams(dim=len(counts), dx=dx, H=2 * dx, threads=args.threads)
        reconstruct(pts, p)
        ts = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            mesh = reconstruct(pts, p)
            ts.append(time.perf_counter() - t0)
        print(f"{len(counts)}D {len(pts)} particles, {args.threads} thread(s): "
              f"{np.median(ts):.3f} s per frame (median of {args.repeat}), {len(mesh.cells)} cells")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
