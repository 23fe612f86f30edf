"""Taylor-Green vortex at Re = 100 (sphcli/data/reference/analytic.md): the kinetic-energy
decay against exp(-16 pi^2 nu t) and the velocity errors against the analytic field.

cases/taylor_green_2d.toml (transport-velocity formulation, wendland_c2 at H = 3.5 dx,
jittered lattice), at 50^2 (quick and full) and 100^2 particles (full).
Metrics (PySPH's and TrixiParticles'): the decay rate (least-squares slope of -ln KE/KE0
over 0 < t <= t_end) against 16 pi^2 nu; L_inf = |max|v| - U e^{bt}| / (U e^{bt}) on every
frame (its largest value over the run, and at t_end); L1 = mean | |v| - |v_exact| | /
mean |v_exact| at t_end.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sphcli.io import read_diagnostics, read_vtkhdf
from sphcli.validation import analytic as an
from sphcli.validation.common import Bound, Context, Result, pct, pyplot, save_plot, table

NAME = "taylor_green"
TITLE = "Taylor-Green vortex (Re = 100)"
NU = 0.01
T_END = 1.0


def resolutions(ctx: Context) -> tuple[int, ...]:
    return (50,) if ctx.quick else (50, 100)


def kinetic_energy_rate(run_dir: Path, t_end: float) -> float:
    """Least-squares slope of -ln(KE/KE0) over 0 < t <= t_end (diagnostics rows)."""
    d = read_diagnostics(Path(run_dir) / "diagnostics.csv")
    t, ke = d["time"], d["kinetic_energy"]
    sel = (t > 0) & (t <= t_end + 1e-9)
    return float(-np.polyfit(t[sel], np.log(ke[sel] / ke[0]), 1)[0])


def velocity_errors(run_dir: Path):
    """Per frame: time, L_inf of max |v| and L1 of the speed against the analytic field."""
    r = read_vtkhdf(Path(run_dir) / "particles.vtkhdf")
    rows = []
    for k in range(r.n_frames):
        pts, f = r.frame(k)
        t = float(r.times[k])
        speed = np.linalg.norm(f["velocity"][:, :2], axis=1)
        amp = float(an.taylor_green_amplitude(t, NU))
        exact = np.linalg.norm(an.taylor_green_velocity(pts[:, 0], pts[:, 1], t, NU), axis=1)
        rows.append((t, abs(speed.max() - amp) / amp, np.abs(speed - exact).mean() / exact.mean()))
    return np.array(rows)


def run(ctx: Context) -> Result:
    rate_exact = an.taylor_green_decay_rate(NU)
    metrics: dict[str, float] = {}
    rows, curves, names, bounds = [], [], [], []
    for n in resolutions(ctx):
        name = f"taylor_green_{n}"
        run_dir = ctx.run(name, "taylor_green_2d.toml", f"particles.dx={1.0 / n!r}",
                          f"time.end={T_END!r}", "output.every=0.05")
        names.append(name)
        p = f"n{n}_"
        rate = kinetic_energy_rate(run_dir, T_END)
        d = read_diagnostics(run_dir / "diagnostics.csv")
        ke = d["kinetic_energy"] / d["kinetic_energy"][0]
        err = velocity_errors(run_dir)
        metrics[p + "decay_rate_error"] = rate / rate_exact - 1
        metrics[p + "ke_ratio_end"] = float(ke[-1] / math.exp(-rate_exact * d["time"][-1]))
        metrics[p + "linf_end"] = float(err[-1, 1])
        metrics[p + "linf_max"] = float(err[:, 1].max())
        metrics[p + "l1_end"] = float(err[-1, 2])
        curves.append((n, d["time"], ke, err))
        rows.append([f"{n}^2", pct(metrics[p + "decay_rate_error"], 1),
                     f"{metrics[p + 'ke_ratio_end']:.3f}", f"{100 * metrics[p + 'linf_end']:.1f} %",
                     f"{100 * metrics[p + 'linf_max']:.1f} %",
                     f"{100 * metrics[p + 'l1_end']:.1f} %"])
        bounds += [
            Bound(p + "decay_rate_error", -0.10, 0.10,
                  "a right viscous flow decays at 16 pi^2 nu; 10 % separates it from plain WCSPH "
                  "(+13 % with this kernel, +48 % with the cubic spline: docs/validation.md)"),
            Bound(p + "linf_max", None, 0.10,
                  "the peak speed follows U e^{bt}; the particle noise of a disordered set "
                  "(measured 3-5 %) stays under 10 %"),
            Bound(p + "l1_end", None, 0.10,
                  "the whole field, not its peak: noisy but right passes (4 %), plain WCSPH "
                  "(speeds ~30 % low by t = 1) fails"),
        ]

    plt = pyplot()
    fig, (ax_k, ax_e) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    tt = np.linspace(0, T_END, 50)
    ax_k.semilogy(tt, np.exp(-rate_exact * tt), "k-", lw=1, label=r"$e^{-16\pi^2\nu t}$")
    for (n, t, ke, err), c in zip(curves, ("C0", "C1")):
        ax_k.semilogy(t, ke, "o", ms=3, mfc="none", color=c, label=f"SPH {n}$^2$")
        ax_e.plot(err[:, 0], 100 * err[:, 1], "-", lw=1.2, color=c, label=rf"$L_\infty$ {n}$^2$")
        ax_e.plot(err[:, 0], 100 * err[:, 2], "--", lw=1.2, color=c, label=f"$L_1$ {n}$^2$")
    ax_k.set(xlabel="t", ylabel="KE / KE$_0$", title="Kinetic energy")
    ax_e.set(xlabel="t", ylabel="error (%)", title="Velocity error", ylim=(0, None))
    png = save_plot(fig, ctx, "taylor_green", (ax_k, ax_e))

    body = "\n\n".join([
        "`cases/taylor_green_2d.toml`: periodic unit square, U = 1, nu = 0.01, c0 = 10 U, "
        "transport-velocity formulation (Adami, Hu & Adams 2013), linear EOS, wendland_c2 at "
        "H = 3.5 dx, velocity Verlet, lattice jittered by 0.1 dx, to t = 1, frames every "
        f"0.05. Exact decay rate 16 pi^2 nu = {rate_exact:.4f}.",
        table(["particles", "decay rate error", "KE / KE_exact at t = 1", "L_inf at t = 1",
               "L_inf, largest over the run", "L1 at t = 1"], rows),
        f"![Taylor-Green]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], names)
