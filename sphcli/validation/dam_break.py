"""2D dam break against Martin & Moyce (1952): surge front Z(T) and residual column height
H(tau) at two (quick) or three resolutions.

cases/dam_break_2d.toml: a 1 x 2 column (a = 1 m) against the wall of a 4 x 3 tank, released
at t = 0. Front and height are measured on every frame with sphcli.analysis (the farthest
dx-wide bin holding two particles of the body of fluid, plus dx/2; the filled part of a
6 dx strip at the wall). The shared helpers here also serve the 3D and the gate benchmarks.
"""
from __future__ import annotations

import numpy as np

from sphcli.analysis import DamBreakSeries, dam_break_series
from sphcli.validation import analytic as an
from sphcli.validation.common import (
    Bound,
    Context,
    Result,
    ValidationError,
    pyplot,
    save_plot,
    table,
)

NAME = "dam_break_2d"
TITLE = "2D dam break against Martin & Moyce (1952)"
A = 1.0  # column width a (m)
FRONT_RANGE = (0.5, 2.5)  # experimental points compared: after the first, before the far wall
TAU_MAX = 2.0  # height points compared: tau <= 2 (the column still a column)
FRAME_EVERY = 0.02  # s: T step 0.089
HEIGHT_WHY = ("the column drains under gravity alone; the gate barely matters at the wall, so "
              "the height follows the experiment to 10 % for tau <= 2")
RITTER_WHY = ("shallow-water (Ritter) bound Z < 1 + 2T: no front outruns 2 sqrt(g 2a), the "
              "speed of a dam-break wave on a dry floor")


def resolutions(ctx: Context) -> tuple[float, ...]:
    return (0.04, 0.02) if ctx.quick else (0.04, 0.02, 0.01)


def end_time(ctx: Context) -> float:
    """T = 2.66 (quick) or 3.10, tau = 1.88 or 2.19: past the compared ranges."""
    return 0.6 if ctx.quick else 0.7


def common_overrides(dx: float, t_end: float) -> tuple[str, ...]:
    return (f"particles.dx={dx!r}", f"output.every={FRAME_EVERY!r}", f"time.end={t_end!r}",
            'output.formats=["vtkhdf"]')


def run_2d(ctx: Context, dx: float) -> DamBreakSeries:
    """The instantaneous release at spacing dx (shared by the 2D, 3D and gate benchmarks)."""
    run_dir = ctx.run(f"dam_break_2d_dx{dx:g}", "dam_break_2d.toml",
                      *common_overrides(dx, end_time(ctx)))
    return dam_break_series(run_dir, dx)


def experiment():
    """Martin & Moyce's front (T, Z) and height (tau, H) tables."""
    try:
        return an.martin_moyce_front(), an.martin_moyce_height()
    except FileNotFoundError as e:
        raise ValidationError(f"Martin & Moyce (1952) reference data: {e}") from e


def front_ratios(s: DamBreakSeries, front_exp) -> tuple[np.ndarray, np.ndarray]:
    """Z_sph / Z_exp at the experimental points with T in FRONT_RANGE (the simulated front
    interpolated linearly in time)."""
    T_e, Z_e = front_exp
    sel = (T_e >= FRONT_RANGE[0]) & (T_e <= FRONT_RANGE[1])
    T = an.front_time(s.times, A)
    if T[-1] < T_e[sel].max():
        raise ValidationError(f"run ends at T = {T[-1]:.2f}, before T = {T_e[sel].max()}")
    return T_e[sel], np.interp(T_e[sel], T, s.front / A) / Z_e[sel]


def height_ratios(s: DamBreakSeries, height_exp) -> tuple[np.ndarray, np.ndarray]:
    tau_e, H_e = height_exp
    tau = an.height_time(s.times, A)
    sel = (tau_e <= TAU_MAX) & (tau_e <= tau[-1])  # never past the run's end
    return tau_e[sel], np.interp(tau_e[sel], tau, s.height / (2 * A)) / H_e[sel]


def front_metrics(prefix: str, s: DamBreakSeries, front_exp) -> dict[str, float]:
    """Front against the experiment and the Ritter bound: <prefix>front_ratio_{mean,min,max}
    over 0.5 <= T <= 2.5 and <prefix>ritter_fraction, the largest (Z - 1) / 2T over the
    frames with T > 0: the front's mean speed since the release as a fraction of Ritter's
    2 sqrt(g 2a) (Z < 1 + 2T: below 1)."""
    _, r = front_ratios(s, front_exp)
    T = an.front_time(s.times, A)
    later = T > 0
    return {f"{prefix}front_ratio_mean": float(r.mean()),
            f"{prefix}front_ratio_min": float(r.min()),
            f"{prefix}front_ratio_max": float(r.max()),
            f"{prefix}ritter_fraction": float(np.max((s.front[later] / A - 1.0) / (2 * T[later])))}


def curve_distance(a: DamBreakSeries, b: DamBreakSeries, T_max: float = FRONT_RANGE[1]) -> float:
    """Mean |Z_a - Z_b| over the frames both have with 0 < T <= T_max (same output times)."""
    n = min(a.times.size, b.times.size)
    if not np.allclose(a.times[:n], b.times[:n]):
        raise ValidationError("the runs compared do not share their frame times")
    T = an.front_time(a.times[:n], A)
    sel = (T > 0) & (T <= T_max + 1e-9)
    return float(np.mean(np.abs(a.front[:n][sel] - b.front[:n][sel]))) / A


def plot_front(ax, s: DamBreakSeries, label: str, **kw):
    ax.plot(an.front_time(s.times, A), s.front / A, lw=1.4, label=label, **kw)


def plot_experiment_front(ax, front_exp, T_max: float):
    ax.plot(*front_exp, "ko", mfc="none", ms=5, label="Martin & Moyce (1952)")
    T = np.linspace(0.0, T_max, 30)
    ax.plot(T, an.ritter_front(T), "k--", lw=0.8, label="Ritter bound $1 + 2T$")
    ax.set(xlabel=r"$T = t\sqrt{2g/a}$", ylabel=r"$Z = x_{front}/a$", xlim=(0, T_max),
           ylim=(0.9, 1.1 * min(an.ritter_front(T_max), 4.5)))


def front_panels(ax_z, ax_r, curves, front_exp, T_max: float, title: str):
    """Front Z(T) with the experiment and the Ritter bound on ax_z, Z_sph / Z_exp at the
    experimental points on ax_r; curves: (series, label, matplotlib style keywords)."""
    for s, label, kw in curves:
        plot_front(ax_z, s, label, **kw)
        T_e, r = front_ratios(s, front_exp)
        ax_r.plot(T_e, r, marker="o", ms=3, lw=1, label=label, **kw)
    plot_experiment_front(ax_z, front_exp, T_max)
    ax_z.set_title(title)
    ax_r.axhline(1.0, color="k", lw=0.8)
    ax_r.set(xlabel="$T$", ylabel=r"$Z_{SPH} / Z_{exp}$", title="Front / experiment")


def ratio_text(metrics: dict, key: str) -> str:
    """'mean (min - max)' of the metrics <key>_mean, _min, _max."""
    return (f"{metrics[key + '_mean']:.3f} ({metrics[key + '_min']:.3f} - "
            f"{metrics[key + '_max']:.3f})")


def run(ctx: Context) -> Result:
    front_exp, height_exp = experiment()
    dxs = resolutions(ctx)
    series = {dx: run_2d(ctx, dx) for dx in dxs}
    metrics: dict[str, float] = {}
    rows = []
    for dx, s in series.items():
        p = f"dx{dx:g}_"
        metrics.update(front_metrics(p, s, front_exp))
        _, hr = height_ratios(s, height_exp)
        metrics.update({f"{p}height_ratio_mean": float(hr.mean()),
                        f"{p}height_ratio_min": float(hr.min()),
                        f"{p}height_ratio_max": float(hr.max())})
        rec = ctx.runs[f"dam_break_2d_dx{dx:g}"]
        rows.append([f"{dx:g} m", rec.particles, ratio_text(metrics, p + "front_ratio"),
                     ratio_text(metrics, p + "height_ratio"),
                     f"{metrics[p + 'ritter_fraction']:.3f}"])
    conv, changes = [], []
    for coarse, fine in zip(dxs, dxs[1:]):
        d = curve_distance(series[coarse], series[fine])
        metrics[f"front_change_dx{coarse:g}_to_dx{fine:g}"] = d
        changes.append(d)
        conv.append(f"{coarse:g} -> {fine:g} m: {d:.4f} a")
    if len(changes) > 1:  # the last halving of dx against the one before
        a, b = changes[-2], changes[-1]
        metrics["front_change_ratio"] = b / a if a > 0 else float("nan")

    bounds = []
    for dx in dxs:
        p = f"dx{dx:g}_"
        bounds += [
            Bound(p + "front_ratio_min", 0.95, None,
                  "an instantaneous release cannot trail a gate-released experiment; 5 % is the "
                  "front estimator's resolution (dx/2) plus the reading of the table"),
            Bound(p + "front_ratio_max", None, 1.20,
                  "the experiment's gate took time to lift: SPH codes lead it by 10-20 % at early "
                  "T (docs/validation.md); more is a front running too fast"),
            Bound(p + "ritter_fraction", None, 1.0, RITTER_WHY),
            Bound(p + "height_ratio_min", 0.90, None, HEIGHT_WHY),
            Bound(p + "height_ratio_max", None, 1.10, HEIGHT_WHY),
        ]

    plt = pyplot()
    fig, (ax_z, ax_r, ax_h) = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    T_max = float(an.front_time(end_time(ctx), A))
    front_panels(ax_z, ax_r, [(s, f"SPH dx = {dx:g} m", {}) for dx, s in series.items()],
                 front_exp, T_max, "Surge front")
    ax_r.axhspan(0.95, 1.20, color="g", alpha=0.08, label="bounds")
    for dx, s in series.items():
        ax_h.plot(an.height_time(s.times, A), s.height / (2 * A), lw=1.4, label=f"dx = {dx:g} m")
    ax_h.plot(*height_exp, "ko", mfc="none", ms=5, label="Martin & Moyce (1952)")
    ax_h.set(xlabel=r"$\tau = t\sqrt{g/a}$", ylabel=r"$H = \eta / 2a$", ylim=(0.3, 1.05),
             xlim=(0, float(an.height_time(end_time(ctx), A))), title="Column height at the wall")
    png = save_plot(fig, ctx, "dam_break_2d", (ax_z, ax_r, ax_h))

    body = "\n\n".join([
        f"`cases/dam_break_2d.toml` (a 1 x 2 column, a = 1 m, in a 4 x 3 tank, released at "
        f"t = 0; wendland_c2 at H = 2 dx, Tait EOS, Monaghan alpha = 0.02, collision walls), "
        f"run to t = {end_time(ctx):g} s with frames every {FRAME_EVERY:g} s at dx = "
        f"{', '.join(f'{dx:g}' for dx in dxs)} m. Compared with {an.MARTIN_MOYCE}: front at "
        f"the experimental points with {FRONT_RANGE[0]} <= T <= {FRONT_RANGE[1]}, height at "
        f"those with tau <= {TAU_MAX:g} (the simulated curves interpolated in time).",
        table(["dx", "particles", "Z_sph / Z_exp: mean (min - max)",
               "H_sph / H_exp: mean (min - max)", "max (Z - 1) / 2T"], rows),
        "Convergence: mean |Z_dx - Z_dx/2| over the frames with 0 < T <= 2.5: "
        + "; ".join(conv)
        + (f" (ratio {metrics['front_change_ratio']:.2f}; first order in dx would be 0.5)."
           if "front_change_ratio" in metrics else "."),
        f"![dam break 2D]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png],
                  [f"dam_break_2d_dx{dx:g}" for dx in dxs])
