#!/usr/bin/env python3
"""Plot the per-frame diagnostics of a sphcli run (its diagnostics.csv) against time.

    python postprocess/plot_diagnostics.py RUN_DIR [-o diagnostics.png]

Four panels: energy (kinetic, potential and total, as changes since the first frame, since
the potential energy is measured from the origin and dwarfs the rest), total momentum per
component, density error (max |rho/rho0 - 1|, dominated by the free-surface deficit of
summation density, and the max compression max(rho/rho0 - 1), what weak compressibility
bounds), and the time step: the mean dt between frames (time / steps between rows) and the
last step's dt before each frame (shortened so that the frame time is hit exactly). All
over the fluid particles, as the run recorded them. In 2D the energies and momenta are per
metre of depth.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from _runio import Run, run_main, save_figure, use_agg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Energy, momentum, density error and time step of a sphcli run, from its "
                    "diagnostics.csv (four-panel PNG).")
    ap.add_argument("run", metavar="RUN_DIR", help="sphcli run directory")
    ap.add_argument("-o", "--out", default="diagnostics.png", help="output PNG file "
                    "(default: diagnostics.png)")
    args = ap.parse_args(argv)

    run = Run(args.run)
    d = run.diagnostics()
    plt = use_agg()
    t = d["time"]
    per = " / m" if run.dim == 2 else ""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    ax_e, ax_p, ax_rho, ax_dt = axes.ravel()

    ke, pe = d["kinetic_energy"], d["potential_energy"]
    ax_e.plot(t, ke - ke[0], label="kinetic")
    ax_e.plot(t, pe - pe[0], label="potential")
    ax_e.plot(t, ke + pe - ke[0] - pe[0], "k", lw=2, label="total")
    ax_e.set(ylabel=f"energy change since t = {t[0]:g} s [J{per}]", title="Energy")

    for c in ("x", "y", "z"):
        if f"momentum_{c}" in d:
            ax_p.plot(t, d[f"momentum_{c}"], label=c)
    ax_p.set(ylabel=f"total momentum [kg m/s{per}]", title="Momentum (fluid)")

    ax_rho.plot(t, d["max_density_error"], label=r"max $|\rho/\rho_0 - 1|$")
    ax_rho.plot(t, d["max_compression"], label=r"max $(\rho/\rho_0 - 1)$ (compression)")
    ax_rho.set(xlabel="time [s]", ylabel="relative density error", title="Density error")

    steps = d["step"]
    if t.size > 1:
        dsteps = np.diff(steps).astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean_dt = np.where(dsteps > 0, np.diff(t) / dsteps, np.nan)
        ax_dt.stairs(mean_dt, t, baseline=None, label="mean dt between frames")
    last = d["dt"] > 0  # frame 0 has taken no step
    ax_dt.plot(t[last], d["dt"][last], ".", ms=4, alpha=0.6,
               label="last step before the frame (shortened to hit it)")
    ax_dt.set(xlabel="time [s]", ylabel="dt [s]", title="Time step", yscale="log")

    fig.suptitle(f"{run.name} ({run.path}): {t.size} frames, {int(steps[-1])} steps")
    save_figure(fig, args.out, axes.ravel())
    return 0


if __name__ == "__main__":
    sys.exit(run_main("plot_diagnostics", main))
