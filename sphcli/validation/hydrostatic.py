"""Hydrostatic tank (Adami, Hu & Adams 2012; sphcli/data/reference/analytic.md): started at
rest (blocks.0.pressure = "hydrostatic"), with continuity density and the corrected density
diffusion, p = rho0 g (H - y) below the top layer of particles, the water at rest and
nothing through the walls.

Two readings of the pressure profile: the mean error of the particles' own pressure in depth
bands, and pressure gauges (the kernel-weighted mean of p around a point, as
postprocess/probe.py reads it) on three verticals.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from sphcli.io import read_diagnostics, read_vtkhdf
from sphcli.probes import Interpolator, shepard
from sphcli.validation import analytic as an
from sphcli.validation.common import Bound, Context, Result, frame_at, pct, pyplot, save_plot, table

NAME = "hydrostatic"
TITLE = "Hydrostatic tank"
RHO0, G, DEPTH, DX, H = 1000.0, 1.0, 0.9, 0.02, 0.06  # cases/hydrostatic_2d.toml
P_SCALE = RHO0 * G * DEPTH
BANDS = ((0.0, 0.05), (0.05, 0.15), (0.15, 0.3), (0.3, 0.6), (0.6, 0.85), (0.85, 0.9))
GAUGE_X = (0.5, 1.0, 1.5)
KERNEL = "wendland_c2"


END_TIME = 4.0  # s (issue 12: after 4 s); started at rest, the profile is steady from 0.5 s


def fluid_frame(run_dir: Path, t: float):
    """Positions (N, 2), pressure and velocity (N, 2) of the fluid at time t."""
    r = read_vtkhdf(Path(run_dir) / "particles.vtkhdf")
    pts, f = r.frame(frame_at(r, t))
    fluid = f["kind"] == 0
    return pts[fluid, :2], f["pressure"][fluid], f["velocity"][fluid, :2]


def relative_error(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(p - rho0 g (H - y)) / (rho0 g H) per particle."""
    return (p - an.hydrostatic_pressure(x[:, 1], DEPTH, RHO0, G)) / P_SCALE


def band_errors(x: np.ndarray, p: np.ndarray, bands=BANDS):
    """Per depth band, over the fluid below its top layer of particles: (lower, upper, mean
    error, largest single-particle |error|, particles)."""
    y = x[:, 1]
    below = y < y.max() - 1.01 * DX
    err = relative_error(x, p)
    out = []
    for a, b in bands:
        sel = below & (y >= a) & (y < b)
        out.append((a, b, float(err[sel].mean()), float(np.abs(err[sel]).max()), int(sel.sum())))
    return out


@functools.cache
def _interpolator(kernel: str, support: float) -> Interpolator:
    return Interpolator(kernel, 2, support)


def pressure_gauge(x: np.ndarray, p: np.ndarray, point, kernel: str = KERNEL,
                   support: float = H) -> float:
    """Kernel-weighted (Shepard) mean of p around a point: sum W p / sum W, by
    sphcli.probes.shepard with unit weights."""
    target = np.asarray(point, dtype=np.float64)[None, :2]
    value, _ = shepard(_interpolator(kernel, float(support)), target,
                       np.asarray(x, dtype=np.float64), np.asarray(p)[:, None])
    return float(value[0, 0])


def gauge_errors(x: np.ndarray, p: np.ndarray, verticals=GAUGE_X, step: float = 0.05):
    """Gauges on each vertical from 0.1 m above the floor to 0.1 m below the top particle:
    rows (x, y, relative error against rho0 g (H - y))."""
    top = x[:, 1].max()
    rows = []
    for xp in verticals:
        for yp in np.arange(0.1, top - 0.1, step):
            value = pressure_gauge(x, p, (xp, yp))
            rows.append((xp, float(yp), (value - RHO0 * G * (DEPTH - yp)) / P_SCALE))
    return np.array(rows)


def run(ctx: Context) -> Result:
    t_end = END_TIME
    run_dir = ctx.run(f"hydrostatic_t{t_end:g}", "hydrostatic_2d.toml", f"time.end={t_end!r}",
                      "output.every=1.0")
    times = [t for t in (1.0, 2.0, 3.0, 4.0) if t <= t_end + 1e-9]
    metrics: dict[str, float] = {}
    rows = []
    for t in times:
        x, p, v = fluid_frame(run_dir, t)
        bands = band_errors(x, p)
        gauges = gauge_errors(x, p)
        speed = float(np.linalg.norm(v, axis=1).max() / math.sqrt(G * DEPTH))
        rows.append([f"{t:g} s"] + [f"{pct(m, 1)} / {100 * mx:.1f} %" for *_, m, mx, _n in bands]
                    + [f"{100 * np.abs(gauges[:, 2]).max():.2f} %", f"{speed:.4f}"])
    # The final frame's numbers are the benchmark's metrics.
    metrics["band_mean_error_max"] = max(abs(m) for *_, m, _mx, _n in bands)
    metrics["particle_error_max"] = max(mx for *_, mx, _n in bands)
    for a, b, m, _mx, _n in bands:
        metrics[f"band_{a:g}_{b:g}_mean_error"] = m
    metrics["gauge_error_max"] = float(np.abs(gauges[:, 2]).max())
    metrics["gauge_error_mean"] = float(gauges[:, 2].mean())
    metrics["max_speed_over_sqrt_gH"] = speed
    d = read_diagnostics(run_dir / "diagnostics.csv")
    metrics["penetrations_max"] = float(d["penetrations"].max())
    outside = (x[:, 0] <= 0) | (x[:, 0] >= 2.0) | (x[:, 1] <= 0)
    metrics["fluid_outside_tank"] = float(np.sum(outside))

    bounds = [
        Bound("band_mean_error_max", None, 0.02,
              "walls of boundary particles should give a linear profile to 1-2 % of rho0 g H "
              "away from the free surface (Adami et al. 2012, analytic.md)"),
        Bound("gauge_error_max", None, 0.02,
              "a gauge averages the particle noise over its kernel: the same 2 %"),
        Bound("max_speed_over_sqrt_gH", None, 0.01,
              "at rest: the start-up waves (speed scale sqrt(g H)) damped below 1 % of it"),
        Bound("penetrations_max", None, 0, "no particle may pass through a wall"),
        Bound("fluid_outside_tank", None, 0, "as above, checked on the positions"),
    ]

    plt = pyplot()
    fig, (ax_p, ax_e) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    y = np.linspace(0, DEPTH, 20)
    ax_p.plot(p / P_SCALE, x[:, 1], ".", ms=1.5, color="0.6", label="particles")
    ax_p.plot(an.hydrostatic_pressure(y, DEPTH, RHO0, G) / P_SCALE, y, "k-", lw=1,
              label=r"$\rho_0 g (H - y)$")
    for xp in GAUGE_X:
        g = gauges[gauges[:, 0] == xp]
        ax_p.plot((RHO0 * G * (DEPTH - g[:, 1]) / P_SCALE) + g[:, 2], g[:, 1], "o", ms=3,
                  mfc="none", label=f"gauges x = {xp:g} m")
        ax_e.plot(100 * g[:, 2], g[:, 1], "o-", ms=3, lw=1, label=f"gauges x = {xp:g} m")
    mids = [(a + b) / 2 for a, b, *_ in bands]
    ax_e.plot([100 * m for *_, m, _mx, _n in bands], mids, "ks-", ms=4, label="band means")
    lim = max(4.0, 110 * np.abs(gauges[:, 2]).max())
    ax_e.axvspan(-2, 2, color="g", alpha=0.08, label="bound 2 %")
    ax_p.set(xlabel=r"$p / \rho_0 g H$", ylabel="y (m)", title=f"Pressure at t = {times[-1]:g} s")
    ax_e.set(xlabel=r"error, % of $\rho_0 g H$", ylabel="y (m)", title="Pressure error",
             xlim=(-lim, lim))
    png = save_plot(fig, ctx, "hydrostatic", (ax_p, ax_e))

    body = "\n\n".join([
        "`cases/hydrostatic_2d.toml`: 2 m tank, water 0.9 m deep, g = 1, walls of three "
        "layers of boundary particles (Adami's wall pressure), wendland_c2 at H = 3 dx, "
        f"dx = {DX:g} m, continuity density with the corrected density diffusion (fourtakas), "
        "the water started at rest (pressure = \"hydrostatic\"), dissipation 2 1/s, run to "
        f"t = {t_end:g} s. "
        "Error of p against rho0 g (H - y), relative to rho0 g H; particles below the top "
        "layer, band mean / largest single particle; gauges (kernel-weighted mean of p) on "
        f"x = {', '.join(f'{v:g}' for v in GAUGE_X)} m every 0.05 m from 0.1 m above the floor "
        "to 0.1 m below the surface.",
        table(["t"] + [f"y {a:g}-{b:g} m" for a, b in BANDS] + ["gauges, max |error|",
                                                                "max speed / sqrt(gH)"], rows),
        f"At t = {times[-1]:g} s the gauges' mean error is {pct(metrics['gauge_error_mean'])}; "
        f"{metrics['penetrations_max']:.0f} penetrations over the run.",
        f"![hydrostatic tank]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], [f"hydrostatic_t{t_end:g}"])
