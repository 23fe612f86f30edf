"""3D dam break: the surge front against the 2D run at the same spacing and against Martin &
Moyce (1952).

cases/dam_break_3d.toml is the 2D case extruded between side walls 1 m apart (the column
spans the tank's width), so with free-slip collision walls the flow is two-dimensional: the
3D front should follow the 2D one at the same dx, and both the experiment.
"""
from __future__ import annotations

import numpy as np

from sphcli.analysis import dam_break_series
from sphcli.validation import analytic as an
from sphcli.validation import dam_break as db
from sphcli.validation.common import Bound, Context, Result, pyplot, save_plot, table

NAME = "dam_break_3d"
TITLE = "3D dam break: front against 2D and the experiment"
END_TIME = 0.6  # T = 2.66: past the compared range T <= 2.5


def resolutions(ctx: Context) -> tuple[float, ...]:
    """Lattice spacings that fit the 1 m column a whole number of times (1/15 = 15 particles
    across); 0.027 m is the shipped case (101 306 particles)."""
    return (1.0 / 15.0,) if ctx.quick else (0.04, 0.027)


def twin_2d(ctx: Context, dx: float):
    """The 2D instantaneous release at dx: the 2D benchmark's run where it has one."""
    if dx in db.resolutions(ctx):
        return db.run_2d(ctx, dx)
    run_dir = ctx.run(f"dam_break_2d_dx{dx:.4g}", "dam_break_2d.toml",
                      *db.common_overrides(dx, END_TIME))
    return dam_break_series(run_dir, dx)


def relative_gap(s3, s2) -> np.ndarray:
    """|Z_3D - Z_2D| / Z_2D on the frames both have with 0 < T <= 2.5."""
    n = min(s3.times.size, s2.times.size)
    T = an.front_time(s3.times[:n], db.A)
    sel = (T > 0) & (T <= db.FRONT_RANGE[1] + 1e-9)
    return np.abs(s3.front[:n][sel] - s2.front[:n][sel]) / s2.front[:n][sel]


def run(ctx: Context) -> Result:
    front_exp, _ = db.experiment()
    metrics: dict[str, float] = {}
    bounds: list[Bound] = []
    rows = []
    curves = []
    names = []
    for dx in resolutions(ctx):
        name = f"dam_break_3d_dx{dx:.4g}"
        run_dir = ctx.run(name, "dam_break_3d.toml", *db.common_overrides(dx, END_TIME))
        s3 = dam_break_series(run_dir, dx, up=2)
        s2 = twin_2d(ctx, dx)
        names += [name] + [n for n in ctx.runs if n.startswith(f"dam_break_2d_dx{dx:.4g}")]
        p = f"dx{dx:.4g}_"
        metrics.update(db.front_metrics(p + "3d_", s3, front_exp))
        metrics.update(db.front_metrics(p + "2d_", s2, front_exp))
        gap = relative_gap(s3, s2)
        metrics[p + "gap_3d_2d_mean"] = float(gap.mean())
        metrics[p + "gap_3d_2d_max"] = float(gap.max())
        curves.append((dx, s3, s2))
        rows.append([f"{dx:.4g} m", ctx.runs[name].particles,
                     db.ratio_text(metrics, p + "3d_front_ratio"),
                     db.ratio_text(metrics, p + "2d_front_ratio"),
                     f"{100 * gap.mean():.1f} % / {100 * gap.max():.1f} %"])
        bounds += [
            Bound(p + "gap_3d_2d_max", None, 0.06,
                  "the 3D case is the 2D one extruded between free-slip walls, so its flow is "
                  "2D: the fronts may differ only by the estimator's resolution (a 1/2-dx bin of "
                  "a front >= 1.2 m: 3 % at dx = 1/15) and the lattice noise"),
            Bound(p + "3d_front_ratio_min", 0.90, None,
                  "as for 2D (an instantaneous release does not trail the experiment), less "
                  "the coarser 3D resolution (one dx of 0.07 m is 5 % of the front)"),
            Bound(p + "3d_front_ratio_max", None, 1.20,
                  "as for 2D: the experiment's gate delay makes SPH lead by up to 20 %"),
            Bound(p + "3d_ritter_fraction", None, 1.0, db.RITTER_WHY),
        ]

    plt = pyplot()
    fig, (ax_z, ax_r) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    styles = []
    for (dx, s3, s2), color in zip(curves, ("C0", "C1", "C2")):
        styles += [(s3, f"3D dx = {dx:.3g} m", {"color": color}),
                   (s2, f"2D dx = {dx:.3g} m", {"color": color, "ls": ":"})]
    db.front_panels(ax_z, ax_r, styles, front_exp, float(an.front_time(END_TIME, db.A)),
                    "Surge front, 3D (solid) and 2D (dotted)")
    png = save_plot(fig, ctx, "dam_break_3d", (ax_z, ax_r))

    body = "\n\n".join([
        f"`cases/dam_break_3d.toml`: the 1 x 1 x 2 column in a 4 x 1 x 3 tank (the 2D case "
        f"extruded between side walls; collision walls, free slip), run to t = {END_TIME:g} s "
        f"at dx = {', '.join(f'{dx:.3g}' for dx in resolutions(ctx))} m, next to the 2D case at "
        f"the same dx. Front: the 2D estimator on all particles (x is the flow direction). "
        f"Ratios at the experimental points with {db.FRONT_RANGE[0]} <= T <= "
        f"{db.FRONT_RANGE[1]}; the 3D-2D gap on every frame with 0 < T <= 2.5.",
        table(["dx", "3D particles", "3D Z / Z_exp: mean (min - max)",
               "2D Z / Z_exp: mean (min - max)", "|Z_3D - Z_2D| / Z_2D: mean / max"], rows),
        f"![dam break 3D]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], names)
