#!/usr/bin/env python3
"""Probe time series of a sphcli run: fields at points and water height at gauges, by SPH
interpolation with the run's own kernel and support radius H.

    python postprocess/probe.py RUN_DIR --point 0.5,0.1 --field pressure [-o probes.csv]
    python postprocess/probe.py RUN_DIR --point 3.9,0.1 --point 3.9,0.3 \\
        --field pressure --field velocity --gauge 2.0 --gauge 3.0 -o probes.csv --plot probes.png

One CSV row per frame: time, then a column per point and field (velocity gives its
components), then a column per gauge.

- Fields at a point x: the Shepard-normalised SPH interpolant
  A(x) = sum_j V_j A_j W(x - x_j) / sum_j V_j W(x - x_j), V_j = m / rho_j, over the fluid
  particles (with --with-boundary, the boundary particles too: their pressure is the wall
  pressure the fluid sees). The normalisation makes a constant field exact and keeps the
  interpolant right next to walls and the free surface, where the plain sum is short of
  neighbours. A point where the fluid's colour c(x) = sum_j (m / rho0) W(x - x_j) is below
  0.1 has no fluid within reach and reads NaN.
- Water height at a gauge x (2D) or x,y (3D): c(x) above is 1 in the bulk (the particle
  mass makes the initial lattice's density sum rho0) and falls through 0.5 at the free
  surface. Walking up the whole vertical line from the bottom of the container (domain),
  the first sample where c reaches 0.5 is the bottom (the lowest water, or boundary
  particles: they count in c, so a floor of wall particles is not a dry gap); the height is
  the first elevation above it where c falls below 0.5, interpolated linearly between
  samples dx/8 apart. Spray and droplets above the surface are not counted (as in
  DualSPHysics' GaugeSwl). A dry gauge reads the container's floor. The height is an
  elevation in the case's coordinates: the water depth where the floor is at 0.

The kernel is the run's density kernel (case.toml), H and the particle mass come from
run.json: the interpolant is the one the run's own density sum uses.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from _runio import Run, RunError, parse_vector, run_main, save_figure, use_agg
from sphcli.probes import FIELDS, GAUGE_STEP, Interpolator, interpolate, surface_height


def _label(v: np.ndarray) -> str:
    return "_".join(f"{x:g}" for x in v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Time series of fields at points (--point, --field) and of the water "
                    "height at gauges (--gauge) of a sphcli run, kernel-interpolated with the "
                    "run's kernel and H; one CSV row per frame.",
        epilog="Columns: time, then FIELD_at_X_Y[_Z] per point and field (velocity: "
               "velocity_x/_y/_z), then height_at_X[_Y] per gauge. NaN: no fluid near the "
               "point.")
    ap.add_argument("run", metavar="RUN_DIR", help="sphcli run directory")
    ap.add_argument("--point", action="append", default=[], metavar="X,Y[,Z]",
                    help="probe point (repeatable); needs --field")
    ap.add_argument("--field", action="append", default=[], choices=FIELDS,
                    help="field at the points (repeatable): pressure [Pa], velocity [m/s] or "
                         "density [kg/m^3]")
    ap.add_argument("--gauge", action="append", default=[], metavar="X[,Y]",
                    help="water-height gauge: x in 2D, x,y in 3D (repeatable)")
    ap.add_argument("--with-boundary", action="store_true",
                    help="interpolate fields over boundary particles too (default: fluid only)")
    ap.add_argument("-o", "--out", default="probes.csv", help="output CSV (default probes.csv)")
    ap.add_argument("--plot", metavar="PNG", help="also plot the series to this PNG")
    args = ap.parse_args(argv)

    if not args.point and not args.gauge:
        raise RunError("nothing to probe: give --point (with --field) or --gauge")
    if args.point and not args.field:
        raise RunError("--point needs --field")
    run = Run(args.run)
    dim, up = run.dim, run.up
    fields = list(dict.fromkeys(args.field))
    points = np.zeros((len(args.point), 3))
    for i, text in enumerate(args.point):
        points[i, :dim] = parse_vector(text, dim, "--point")
    horizontal = [a for a in range(dim) if a != up]
    gauges = np.zeros((len(args.gauge), 3))
    for i, text in enumerate(args.gauge):
        gauges[i, horizontal] = parse_vector(text, dim - 1, "--gauge")
    interp = Interpolator(run.kernel_name, dim, run.H)
    mass, rho0, dx = run.mass, run.rho0, run.dx
    lo, hi = run.bounds(container=True)

    columns = ["time"]
    for p in points:
        for name in fields:
            if name == "velocity":
                columns += [f"velocity_{c}_at_{_label(p[:dim])}" for c in "xyz"[:dim]]
            else:
                columns.append(f"{name}_at_{_label(p[:dim])}")
    columns += [f"height_at_{_label(g[horizontal])}" for g in gauges]

    rows = []
    for k in range(run.n_frames):
        frame = run.frame(k)
        row = [frame.time]
        if len(points):
            src = frame if args.with_boundary else frame.fluid()
            vals = interpolate(interp, src, points, fields, mass, rho0)
            for i in range(len(points)):
                for name in fields:
                    v = np.atleast_1d(vals[name][i])
                    row += list(v[:dim]) if name == "velocity" else [float(v[0])]
        for g in gauges:
            row.append(surface_height(interp, frame, g, up, lo[up], hi[up],
                                      GAUGE_STEP * dx, mass, rho0, dry=lo[up]))
        rows.append(row)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        w.writerows([[repr(float(v)) for v in r] for r in rows])
    print(out)
    if args.plot:
        plot(np.array(rows, dtype=np.float64).reshape(len(rows), len(columns)), columns,
             run, args.plot)
    return 0


def plot(data: np.ndarray, columns: list[str], run: Run, path) -> None:
    """One panel per quantity (pressure, velocity, density, height), a line per column."""
    plt = use_agg()
    kinds = list(dict.fromkeys(c.split("_at_")[0].split("_")[0] for c in columns[1:]))
    units = {"pressure": "Pa", "velocity": "m/s", "density": "kg/m^3", "height": "m"}
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 2.6 * len(kinds)), sharex=True,
                             squeeze=False, constrained_layout=True)
    for ax, kind in zip(axes[:, 0], kinds):
        for j, c in enumerate(columns[1:], start=1):
            if c.startswith(kind):
                ax.plot(data[:, 0], data[:, j], label=c)
        ax.set(ylabel=f"{kind} [{units[kind]}]")
    axes[-1, 0].set(xlabel="time [s]")
    fig.suptitle(f"{run.name} ({run.path})")
    save_figure(fig, path, axes[:, 0])


if __name__ == "__main__":
    sys.exit(run_main("probe", main))
