"""Start-up Poiseuille and Couette flow (Morris, Fox & Zhu 1997) against their series
solutions (sphcli/data/reference/analytic.md): velocity profiles at several times, the
mid-gap speed and the profile's L2 error.

cases/poiseuille_2d.toml and couette_2d.toml: plates 1 mm apart (40 particles across),
nu = 1e-6 m^2/s, so nu t / L^2 = t in seconds; periodic along the plates, each plate three
layers of boundary particles with Adami's ghost velocity (no slip).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.io import read_vtkhdf
from sphcli.validation import analytic as an
from sphcli.validation.common import Bound, Context, Result, frame_at, pct, pyplot, save_plot, table

L, NU = an.CHANNEL_L, an.CHANNEL_NU
DX = 2.5e-5


def profile(run_dir: Path, t_star: float):
    """(fluid y, fluid u, time) of the frame at nu t / L^2 = t_star."""
    r = read_vtkhdf(Path(run_dir) / "particles.vtkhdf")
    k = frame_at(r, t_star * L * L / NU)
    pts, f = r.frame(k)
    fluid = f["kind"] == 0
    return pts[fluid, 1], f["velocity"][fluid, 0], float(r.times[k])


def mid_gap(y: np.ndarray, u: np.ndarray) -> float:
    """Mean u of the two particle rows next to mid-gap."""
    return float(u[np.abs(y - L / 2) < 0.6 * DX].mean())


@dataclass(frozen=True)
class StartupFlow:
    """One of the two channel flows; a benchmark (NAME, TITLE, run)."""

    NAME: str
    TITLE: str
    case: str
    exact: Callable  # u(y, t)
    scale: float  # speed the errors are relative to: u_max or V0
    scale_name: str
    times: tuple[float, ...]  # nu t / L^2 of the full suite
    quick_times: tuple[float, ...]
    centre_relative: bool  # the mid-gap error relative to the exact mid-gap speed (else / scale)
    centre_bound: float
    l2_bound: float
    why: str

    def run(self, ctx: Context) -> Result:
        times = self.quick_times if ctx.quick else self.times
        t_end = max(times)
        run_name = f"{self.NAME}_t{t_end:g}"
        run_dir = ctx.run(run_name, self.case, f"time.end={t_end!r}", "output.every=0.0225")
        metrics: dict[str, float] = {}
        rows, curves = [], []
        for ts in times:
            y, u, t = profile(run_dir, ts)
            um, ue = mid_gap(y, u), float(self.exact(L / 2, t))
            centre = um / ue - 1 if self.centre_relative else (um - ue) / self.scale
            l2 = float(np.sqrt(np.mean((u - self.exact(y, t)) ** 2)) / self.scale)
            metrics[f"t{ts:g}_centre_error"] = centre
            metrics[f"t{ts:g}_l2_error"] = l2
            curves.append((ts, y, u, t))
            rows.append([f"{ts:g}", f"{um / self.scale:.4f} / {ue / self.scale:.4f}",
                         pct(centre), f"{100 * l2:.3f} %"])
        metrics["centre_error_max"] = max(abs(metrics[f"t{ts:g}_centre_error"]) for ts in times)
        metrics["l2_error_max"] = max(metrics[f"t{ts:g}_l2_error"] for ts in times)
        centre_of = ("of the exact mid-gap speed" if self.centre_relative
                     else f"of {self.scale_name}")
        bounds = [Bound("centre_error_max", None, self.centre_bound, self.why),
                  Bound("l2_error_max", None, self.l2_bound,
                        f"the whole profile, relative to {self.scale_name}: the same wall "
                        f"placement error spread over the gap")]

        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
        ys = np.linspace(0, L, 101)
        for (ts, y, u, t), c in zip(curves, [f"C{i}" for i in range(10)]):
            order = np.argsort(y)
            ax.plot(u[order] / self.scale, y[order] / L, ".", ms=2, color=c)
            ax.plot(self.exact(ys, t) / self.scale, ys / L, "-", lw=1, color=c,
                    label=rf"$\nu t / L^2$ = {ts:g}")
        ax.plot([], [], "k.", label="SPH particles")
        ax.set(xlabel=f"u / {self.scale_name}", ylabel="y / L",
               title=f"{self.TITLE}: SPH (dots), series (lines)")
        png = save_plot(fig, ctx, self.NAME, (ax,))

        body = "\n\n".join([
            f"`cases/{self.case}`: plates 1 mm apart, 40 particles across, nu = 1e-6 m^2/s, "
            f"cubic spline at H = 2.6 dx, laminar viscosity (Morris), c0 = 0.01 m/s, three "
            f"layers of boundary particles per plate; run to nu t / L^2 = {t_end:g}. Profile L2 "
            f"error: sqrt(mean over the fluid particles of (u - u_exact)^2) / {self.scale_name}; "
            f"mid-gap error {centre_of}. Series solution with 200 terms.",
            table(["nu t / L^2", f"mid-gap u / {self.scale_name}: SPH / exact", "mid-gap error",
                   "profile L2 error"], rows),
            f"![{self.NAME}]({png})",
        ])
        return Result(self.NAME, self.TITLE, body, metrics, bounds, [png], [run_name])


POISEUILLE = StartupFlow(
    "poiseuille", "Poiseuille start-up (Morris et al. 1997)", "poiseuille_2d.toml",
    an.poiseuille, an.poiseuille_umax(), "u_max", times=(0.045, 0.1125, 0.225, 0.5),
    quick_times=(0.045, 0.1125, 0.225), centre_relative=True, centre_bound=0.05, l2_bound=0.02,
    why="no-slip walls of boundary particles place the wall to within a fraction of dx = L/40; "
        "a wall half a spacing off moves the centre-line speed by ~2.5 %, a wrong viscous "
        "operator by more (wendland_c2's Laplacian reads 4.7 % low)")
COUETTE = StartupFlow(
    "couette", "Couette start-up (Morris et al. 1997)", "couette_2d.toml",
    an.couette, an.COUETTE_V0, "V0", times=(0.0225, 0.045, 0.1125, 0.225),
    quick_times=(0.0225, 0.045, 0.1125), centre_relative=False, centre_bound=0.01,
    l2_bound=0.01,
    why="a linear profile in the steady state is exact for the SPH Laplacian; what is left is "
        "the moving wall's placement (a fraction of dx = L/40) during the start: 1 % of V0")
