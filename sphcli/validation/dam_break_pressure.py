"""2D dam-break impact pressure on the downstream wall against the experiment of Buchner
(2002), as Colagrossi & Landrini (2003), Marrone et al. (2011) and Adami et al. (2012) use it.

cases/dam_break_buchner_2d.toml: a column 2 H long and H = 0.6 m high at the left wall of a
tank 5.366 H long, released at t = 0; wall-pressure sensors (probes of kind "sensor", 9 mm
faces) P1 and P2 on the right wall centred 0.16 m and 0.584 m above the floor, sampled every
1 ms with a trailing moving average of 25 ms (t* = t sqrt(g / H) = 0.1). Time is scaled as
t* = t sqrt(g / H), pressure as p* = p / (rho0 g H). Two numbers per sensor, each compared
with the same number taken from the experiment's curve in the same way:

- arrival t*_a: the first time the raw reading reaches ARRIVAL = 0.1 rho0 g H (linear
  between samples). A dry sensor reads exactly 0 and the experiment's dry noise is +-0.02, so
  0.1 is the first clear load, five times that noise, and early on the rise (whose top is
  about 0.7): the wave's arrival, not its shape.
- first peak: the largest moving-averaged reading within PEAK_WINDOW = 1.0 of t*_a (the
  experiment's first impact peaks 0.3 after its arrival; its plateau after that is lower).
  The experiment's curve gets the same trailing mean (on the run's sample times) before its
  peak is read, so that the smoothing is not counted as an error. The window, 0.1 in t*, is
  chosen from the model, not from the data: it spans the weakly compressible model's
  acoustic ringing in the thin impinging tongue (its period 4 h / c0 is about 0.02 s for a
  tongue h = 0.15 m deep at c0 = 34 m/s) and is a third of the experiment's rise time.

The bounds are the issue's: arrival within 5 %, the smoothed first peak within 20 %.
`study()` runs the same case with other options (density form, h_over_dx, walls of boundary
particles; postprocess/dam_break_pressure_study.py is its command line).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.validation.common import (
    Bound,
    Context,
    Result,
    ValidationError,
    pyplot,
    save_plot,
    table,
)

NAME = "dam_break_pressure"
TITLE = "2D dam-break wall pressure against Buchner (2002)"
# Not in --quick: at the quick suite's dx = 0.02 m (H / 30) the tongue that hits the wall is
# three particles thick and its arrival at P1 is a resolution effect (2.80 against 2.65 at
# H / 60); `--only dam_break_pressure --quick` still runs it there.
QUICK = False
CASE = "dam_break_buchner_2d.toml"
H = 0.6  # column height (m)
RHO0 = 1000.0
G = 9.81
TANK = 3.2196  # tank length 5.366 H (m), the case's domain.upper
TANK_HEIGHT = 1.8  # 3 H
SENSORS = {"P1": 0.16, "P2": 0.584}  # centre heights on the right wall (m)
ARRIVAL = 0.1  # p* of the arrival
PEAK_WINDOW = 1.0  # t* after the arrival in which the first peak is sought
AVERAGE = 0.025  # s: the case's moving-average window (t* = 0.1)
BUCHNER = ("Buchner (2002), Green Water on Ship-type Offshore Structures, PhD thesis, TU Delft "
           "(digitised by the TrixiParticles.jl authors, MIT licence)")
ARRIVAL_WHY = ("the surge's speed sets when it reaches the wall: within 5 % of the experiment "
               "(the issue's bound; SPH fronts lead Martin & Moyce's by 8-15 %, and the "
               "experiment's gate takes time to lift)")
PEAK_WHY = ("the first impact's load, smoothed over t* = 0.1 (the experiment's curve the same): "
            "within 20 % (the issue's bound; the scatter of repeated impact experiments, "
            "Lobovsky et al. 2014, is of that order)")


def t_star(t):
    return np.asarray(t, dtype=np.float64) * math.sqrt(G / H)


def p_star(p):
    return np.asarray(p, dtype=np.float64) / (RHO0 * G * H)


def experiment(sensor: str) -> tuple[np.ndarray, np.ndarray]:
    """(t*, p*) of the experiment's sensor (P1, P2) from sphcli/data/reference/."""
    from sphcli import data
    from sphcli.analysis import read_csv_columns

    try:
        c = read_csv_columns(data.reference_file(f"buchner_2002_{sensor}.csv"))
    except FileNotFoundError as e:
        raise ValidationError(f"Buchner (2002) reference data: {e}") from e
    return c["t_star"], c["p_star"]


def arrival(ts: np.ndarray, ps: np.ndarray, level: float = ARRIVAL) -> float:
    """The first t* where p* reaches `level`, linear between the samples before and at it
    (NaN if it never does)."""
    above = np.nonzero(ps >= level)[0]
    if above.size == 0:
        return float("nan")
    k = int(above[0])
    if k == 0:
        return float(ts[0])
    f = (level - ps[k - 1]) / (ps[k] - ps[k - 1])
    return float(ts[k - 1] + f * (ts[k] - ts[k - 1]))


def first_peak(ts: np.ndarray, smooth: np.ndarray, t_arrival: float,
               window: float = PEAK_WINDOW) -> tuple[float, float]:
    """(t*, p*) of the largest smoothed p* with t_arrival <= t* <= t_arrival + window (NaN,
    NaN without an arrival or a sample there)."""
    if not math.isfinite(t_arrival):
        return float("nan"), float("nan")
    sel = np.nonzero((ts >= t_arrival) & (ts <= t_arrival + window))[0]
    if sel.size == 0:
        return float("nan"), float("nan")
    k = sel[int(np.argmax(smooth[sel]))]
    return float(ts[k]), float(smooth[k])


def smooth_experiment(te: np.ndarray, pe: np.ndarray,
                      window_star: float) -> tuple[np.ndarray, np.ndarray]:
    """The experiment's curve (linear between its points) on a grid of step window / 25
    over its range, and there the trailing mean of the run's sensors (window in t*)."""
    from sphcli.probes import trailing_mean

    ts = np.arange(te[0], te[-1], window_star / 25.0)
    return ts, trailing_mean(ts, np.interp(ts, te, pe), window_star)


@dataclass
class SensorSeries:
    t: np.ndarray  # t*
    raw: np.ndarray  # p*
    smooth: np.ndarray  # p*, the probe's moving average


def sensor_series(run_dir: Path, sensor: str) -> SensorSeries:
    from sphcli.analysis import read_csv_columns

    path = Path(run_dir) / "probes.csv"
    c = read_csv_columns(path)
    if f"{sensor}.pressure_avg" not in c:
        raise ValidationError(f"{path}: no {sensor}.pressure_avg column (the case's sensor "
                              f"{sensor} with its average)")
    return SensorSeries(t_star(c["time"]), p_star(c[f"{sensor}.pressure"]),
                        p_star(c[f"{sensor}.pressure_avg"]))


def sensor_metrics(s: SensorSeries, sensor: str, window_star: float) -> dict[str, float]:
    """<sensor>_arrival, _peak, _peak_time (run) and _arrival_exp, _peak_exp, the ratios
    run / experiment, and _noise: the standard deviation of raw - moving average over the
    PEAK_WINDOW after the arrival (the raw reading's scatter about its smoothed value)."""
    te, pe = experiment(sensor)
    ta = arrival(s.t, s.raw)
    tp, pp = first_peak(s.t, s.smooth, ta)
    ta_e = arrival(te, pe)
    _, pp_e = first_peak(*smooth_experiment(te, pe, window_star), ta_e)
    sel = (s.t >= ta) & (s.t <= ta + PEAK_WINDOW) if math.isfinite(ta) else np.zeros(0, bool)
    noise = float(np.std(s.raw[sel] - s.smooth[sel])) if sel.any() else float("nan")
    return {f"{sensor}_arrival": ta, f"{sensor}_arrival_exp": ta_e,
            f"{sensor}_arrival_ratio": ta / ta_e, f"{sensor}_peak": pp,
            f"{sensor}_peak_time": tp, f"{sensor}_peak_exp": pp_e,
            f"{sensor}_peak_ratio": pp / pp_e if pp_e else float("nan"),
            f"{sensor}_noise": noise, f"{sensor}_max_raw": float(np.max(s.raw))}


# --- runs ------------------------------------------------------------------------------------
def resolution(ctx: Context) -> float:
    """H / 120 in the full suite: at the defaults the arrival and the first peak hold their
    bounds there and not at H / 60 (docs/validation.md: 1.13 / 1.54 at H / 30, 1.07 / 2.02 at
    H / 60, 1.03 / 1.08 at H / 120; one run each); the quick one's H / 30 is a smoke run."""
    return 0.02 if ctx.quick else 0.005


def end_time(ctx: Context) -> float:
    """t* = 4.5 (quick: past the first impact) or 7.1 (the re-impact too)."""
    return 1.11 if ctx.quick else 1.75


def wall_overrides(walls: str, dx: float, layers: int = 3) -> tuple[str, ...]:
    """collision: the case's [container] box; particles: the tank as a body with `layers`
    layers of boundary particles (no slip), the domain widened to hold them."""
    if walls == "collision":
        return ()
    if walls != "particles":
        raise ValidationError(f"walls {walls!r} (allowed: collision, particles)")
    pad = layers * dx
    return ("container.enabled=false", "bodies.0.name=tank", "bodies.0.lower=[0.0, 0.0]",
            f"bodies.0.upper=[{TANK!r}, {TANK_HEIGHT!r}]", f"bodies.0.boundary_layers={layers}",
            f"domain.lower=[{-pad:.6g}, {-pad:.6g}]",
            f"domain.upper=[{TANK + pad:.6g}, {TANK_HEIGHT + pad:.6g}]")


def overrides(dx: float, t_end: float, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    return (f"particles.dx={dx!r}", f"time.end={t_end!r}", "output.every=0.05",
            'output.formats=["vtkhdf"]', *extra)


def measure(run_dir: Path) -> tuple[dict[str, float], dict[str, SensorSeries]]:
    series = {s: sensor_series(run_dir, s) for s in SENSORS}
    w = float(t_star(AVERAGE))
    metrics: dict[str, float] = {}
    for s, ser in series.items():
        metrics.update(sensor_metrics(ser, s, w))
    return metrics, series


def plot(ctx: Context, curves: list[tuple[str, dict[str, SensorSeries]]], name: str,
         t_max: float) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, len(SENSORS), figsize=(12, 3.8), constrained_layout=True)
    w = float(t_star(AVERAGE))
    for ax, s in zip(axes, SENSORS):
        te, pe = experiment(s)
        for k, (label, series) in enumerate(curves):
            ser = series[s]
            if k == 0:
                ax.plot(ser.t, ser.raw, color="0.75", lw=0.5, label=f"{label}, raw")
            ax.plot(ser.t, ser.smooth, lw=1.3, label=f"{label}, moving average")
        ax.plot(te, pe, "ko", mfc="none", ms=3, label="Buchner (2002)")
        ax.plot(*smooth_experiment(te, pe, w), "k--", lw=0.8, label="Buchner, same average")
        ax.axhline(ARRIVAL, color="r", lw=0.6, ls=":", label=f"arrival level {ARRIVAL:g}")
        top = max(1.5, 1.2 * float(np.nanmax(pe)))
        ax.set(xlabel=r"$t\sqrt{g/H}$", ylabel=r"$p / \rho g H$", xlim=(1.5, t_max),
               ylim=(-0.2, top), title=f"sensor {s} (y = {SENSORS[s]:g} m)")
    return save_plot(fig, ctx, name, axes)


def run(ctx: Context) -> Result:
    dx = resolution(ctx)
    name = f"dam_break_pressure_dx{dx:g}"
    run_dir = ctx.run(name, CASE, *overrides(dx, end_time(ctx)))
    metrics, series = measure(run_dir)
    bounds = [Bound("P1_arrival_ratio", 0.95, 1.05, ARRIVAL_WHY),
              Bound("P1_peak_ratio", 0.80, 1.20, PEAK_WHY)]
    png = plot(ctx, [(f"SPH dx = {dx:g} m", series)], "dam_break_pressure",
               float(t_star(end_time(ctx))))
    rows = [[s, f"{metrics[s + '_arrival']:.3f}", f"{metrics[s + '_arrival_exp']:.3f}",
             f"{metrics[s + '_arrival_ratio']:.3f}", f"{metrics[s + '_peak']:.3f}",
             f"{metrics[s + '_peak_exp']:.3f}", f"{metrics[s + '_peak_ratio']:.3f}",
             f"{metrics[s + '_max_raw']:.2f}", f"{metrics[s + '_noise']:.3f}"]
            for s in SENSORS]
    body = "\n\n".join([
        f"`cases/{CASE}` (a 2 H x H column, H = 0.6 m, in a tank 5.366 H long; wendland_c2 at "
        f"H = 2 dx, Tait EOS, c0 = 10 sqrt(2 g H), Monaghan alpha = 0.02, negative pressure "
        f"clamped, collision walls) at dx = {dx:g} m (H / {H / dx:.0f}), run to t* = "
        f"{float(t_star(end_time(ctx))):.2f}. Sensors of kind `sensor` (9 mm faces, the mean "
        f"pressure interpolant dx/2 into the fluid) P1 and P2 on the right wall, sampled every "
        f"1 ms with a trailing mean over {AVERAGE:g} s (t* = {float(t_star(AVERAGE)):.3f}). "
        f"Compared with {BUCHNER}: arrival = the first t* where the raw p* reaches "
        f"{ARRIVAL:g}; first peak = the largest moving average within t* {PEAK_WINDOW:g} of "
        f"the arrival, the experiment's curve averaged the same way. Bounds on P1 (the "
        f"issue's); P2 is reported. Noise: the standard deviation of raw - moving average "
        f"over that window.",
        table(["sensor", "arrival t*", "exp.", "ratio", "first peak p* (avg)", "exp. (avg)",
               "ratio", "max raw p*", "noise"], rows),
        f"![dam-break wall pressure]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], [name])


# --- the study: the same case with other options ----------------------------------------------
VARIANTS = {
    "defaults": (),
    "continuity": ("particles.density=continuity",),
    "h_over_dx=3": ("particles.h_over_dx=3.0",),
    "boundary particles": ("@walls=particles",),
}


def variant_overrides(sets: tuple[str, ...], dx: float) -> tuple[str, ...]:
    """A variant's --set strings; "@walls=particles" stands for wall_overrides (the tank as
    a body of boundary particles, as many layers as the kernel reaches: ceil(h_over_dx))."""
    out, walls = [], "collision"
    hod = 2.0
    for s in sets:
        if s.startswith("@walls="):
            walls = s.split("=", 1)[1]
        else:
            if s.startswith("particles.h_over_dx="):
                hod = float(s.split("=", 1)[1])
            out.append(s)
    return tuple(out) + wall_overrides(walls, dx, max(2, math.ceil(hod)))


def study(ctx: Context, dx: float, t_end: float,
          variants: dict[str, tuple[str, ...]]) -> tuple[list[list], dict]:
    """Each variant's run and metrics: (table rows, {variant: metrics}). A variant whose run
    fails (a blow-up) gets a row saying so, measured on the samples it wrote before."""
    rows, out, curves = [], {}, []
    for label, sets in variants.items():
        tag = "".join(c if c.isalnum() else "_" for c in label)
        name = f"pressure_study_{tag}_dx{dx:g}"
        note = ""
        try:
            run_dir = ctx.run(name, CASE, *overrides(dx, t_end, variant_overrides(tuple(sets),
                                                                                 dx)))
        except ValidationError as e:
            run_dir = ctx.work / name
            if not (run_dir / "probes.csv").is_file():
                raise
            note = f" (failed: {str(e).split('): ', 1)[-1][:48]}...)"
        m, series = measure(run_dir)
        out[label] = m
        curves.append((label + note[:10], series))
        rec = ctx.runs.get(name)
        rows.append([label + note, " ".join(sets) or "-", rec.particles if rec else "-",
                     f"{rec.wall_s:.0f}" if rec else "-",
                     f"{m['P1_arrival']:.3f}", f"{m['P1_arrival_ratio']:.3f}",
                     f"{m['P1_peak']:.3f}", f"{m['P1_peak_ratio']:.3f}",
                     f"{m['P1_max_raw']:.2f}", f"{m['P1_noise']:.3f}",
                     f"{m['P2_arrival_ratio']:.3f}", f"{m['P2_peak_ratio']:.3f}"])
    plot(ctx, curves, f"dam_break_pressure_study_dx{dx:g}", float(t_star(t_end)))
    return rows, out


STUDY_HEADER = ["variant", "overrides", "particles", "wall s", "P1 arrival t*",
                "/ exp", "P1 peak p* (avg)", "/ exp", "P1 max raw", "P1 noise",
                "P2 arrival / exp", "P2 peak / exp"]
