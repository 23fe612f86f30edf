"""2D dam-break impact pressure on the downstream wall, against the experiment of Buchner
(2002) and the converged 2D solution of De Courcy et al. (2024) of the same set-up.

cases/dam_break_buchner_2d.toml: a column 2 H long and H = 0.6 m high at the left wall of a
tank 5.366 H long, released at t = 0, in the model chosen for waves (wendland_c2 at H = 3 dx,
continuity density with density diffusion, three layers of free-slip boundary particles).
Wall-pressure sensors (probes of kind "sensor") on the right wall, sampled every 1 ms with a
trailing moving average of 25 ms (t* = t sqrt(g / H) = 0.1): P1 and P2 where the
experiment's transducers are (0.16 m, 0.584 m), and S6, S30, S60, S160 where De Courcy et
al. report their solution (6, 30, 60, 160 mm above the floor). Time is scaled as t*,
pressure as p* = p / (rho0 g H). Two numbers per sensor, each compared with the same number
taken from the reference's curve in the same way:

- arrival t*_a: the first time the raw reading reaches ARRIVAL = 0.1 rho0 g H (linear
  between samples). A dry sensor reads exactly 0 and the experiment's dry noise is +-0.02, so
  0.1 is the first clear load, five times that noise: the wave's arrival, not its shape.
- first peak: the largest moving-averaged reading within PEAK_WINDOW = 1.0 of t*_a. The
  reference's curve gets the same trailing mean before its peak is read, so that the
  smoothing is not counted as an error. The window, 0.1 in t*, is set by the model, not by
  the data: it spans the weakly compressible model's acoustic ringing in the thin impinging
  tongue (period 4 h / c0, about 0.02 s for h = 0.15 m at c0 = 34 m/s).

Bounds (the issue's tolerances): arrival within 5 % and the smoothed first peak within 20 %
of the converged 2D solution at S6-S160, and the arrival within 5 % of the experiment at P2
(the water piling up against the wall at t* = 4.7-4.9; its first peak is reported: 1.14 at
H / 60, 1.18 at H / 120, near the bound and rising with resolution). The experiment's
numbers at P1 are reported, not bounded: at P1's height the converged 2D solution itself
arrives 13 % after the experiment and its first peak is 0.30 where the experiment's is 0.68
(the water that climbs the wall is a thin sheet in 2D; docs/validation.md), so no correct
2D model can hold them.
The raw reading's noise (the standard deviation of raw - moving average over the peak
window) is bounded against the earlier defaults' (collision walls, summation density,
H = 2 dx: OLD_MODEL) at the same dx, at most half as the issue asks, at P1 and S160: there
the load builds without an impact spike, and the metric applied to the reference curves
gives 0.01-0.06. Nearer the floor it also takes in the impact's own rise (0.13-0.43 from
the reference curves alone, `_noise_ref`), so it is reported there.
`study()` runs the same case with other options (postprocess/dam_break_pressure_study.py is
its command line).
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
TITLE = "2D dam-break wall pressure against Buchner (2002) and De Courcy et al. (2024)"
# Not in --quick: at the quick suite's dx = 0.02 m (H / 30) the tongue that hits the wall is
# three particles thick; `--only dam_break_pressure --quick` still runs it there.
QUICK = False
CASE = "dam_break_buchner_2d.toml"
H = 0.6  # column height (m)
RHO0 = 1000.0
G = 9.81
TANK = 3.2196  # tank length 5.366 H (m), the case's domain.upper
ARRIVAL = 0.1  # p* of the arrival
PEAK_WINDOW = 1.0  # t* after the arrival in which the first peak is sought
AVERAGE = 0.025  # s: the case's moving-average window (t* = 0.1)
NOISE_RATIO = 0.5  # the issue's: the raw noise at least halved against the earlier defaults


@dataclass(frozen=True)
class Reference:
    label: str  # short, for tables and legends
    source: str  # the citation
    measured: bool  # an experiment (True) or a numerical solution


REFERENCES = {
    "buchner": Reference("Buchner (2002)", "Buchner (2002), Green Water on Ship-type Offshore "
                         "Structures, PhD thesis, TU Delft: the experiment (digitised by the "
                         "TrixiParticles.jl authors, MIT licence)", True),
    "decourcy": Reference("De Courcy et al. (2024)", "De Courcy, Rendall, Constantin, Titurus "
                          "& Cooper (2024), CMAME 420, 116700: delta-SPH at H / dx = 400, a "
                          "converged 2D solution (digitised by the TrixiParticles.jl authors, "
                          "MIT licence)", False),
}


@dataclass(frozen=True)
class Sensor:
    y: float  # centre height on the right wall (m)
    reference: str  # a key of REFERENCES
    file: str  # its curve in sphcli/data/reference/
    bounded: tuple[str, ...]  # the ratios to the reference that are bounded


SENSORS = {
    "S6": Sensor(0.006, "decourcy", "decourcy_2024_P1.csv", ("arrival", "peak")),
    "S30": Sensor(0.030, "decourcy", "decourcy_2024_P2.csv", ("arrival", "peak")),
    "S60": Sensor(0.060, "decourcy", "decourcy_2024_P3.csv", ("arrival", "peak")),
    "S160": Sensor(0.160, "decourcy", "decourcy_2024_P4.csv", ("arrival", "peak", "noise")),
    "P1": Sensor(0.16, "buchner", "buchner_2002_P1.csv", ("noise",)),
    "P2": Sensor(0.584, "buchner", "buchner_2002_P2.csv", ("arrival",)),
}
# The earlier defaults of this case, the "today's" of the noise criterion.
OLD_MODEL = ("particles.h_over_dx=2.0", "particles.density=mass",
             "density_diffusion.enabled=false", "container.boundary_layers=0",
             'container.slip="no"')
ARRIVAL_WHY = ("the surge's speed sets when it reaches the wall: within 5 % (the issue's "
               "bound; SPH fronts lead Martin & Moyce's by 8-15 %, and the experiment's gate "
               "takes time to lift)")
PEAK_WHY = ("the first impact's load, smoothed over t* = 0.1 (the reference's curve the "
            "same): within 20 % (the issue's bound; the scatter of repeated impact "
            "experiments, Lobovsky et al. 2014, is of that order)")
NOISE_WHY = ("the raw reading's scatter about its moving average, against the earlier "
             "defaults' at the same dx: at most half (the issue's)")


def t_star(t):
    return np.asarray(t, dtype=np.float64) * math.sqrt(G / H)


def p_star(p):
    return np.asarray(p, dtype=np.float64) / (RHO0 * G * H)


def reference(sensor: str) -> tuple[np.ndarray, np.ndarray]:
    """(t*, p*) of the sensor's reference curve from sphcli/data/reference/, in time order
    (a stable sort: digitised curves step back in time on steep stretches)."""
    from sphcli import data
    from sphcli.analysis import read_csv_columns

    s = SENSORS[sensor]
    try:
        c = read_csv_columns(data.reference_file(s.file))
    except FileNotFoundError as e:
        raise ValidationError(f"{REFERENCES[s.reference].label} reference data: {e}") from e
    order = np.argsort(c["t_star"], kind="stable")
    return c["t_star"][order], c["p_star"][order]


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


def smooth_reference(te: np.ndarray, pe: np.ndarray,
                     window_star: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference's curve (linear between its points) on a grid of step window / 25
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


def noise(s: SensorSeries, t_arrival: float) -> float:
    """The standard deviation of raw - moving average over the PEAK_WINDOW after the
    arrival (NaN without an arrival)."""
    if not math.isfinite(t_arrival):
        return float("nan")
    sel = (s.t >= t_arrival) & (s.t <= t_arrival + PEAK_WINDOW)
    return float(np.std(s.raw[sel] - s.smooth[sel])) if sel.any() else float("nan")


def sensor_metrics(s: SensorSeries, sensor: str, window_star: float) -> dict[str, float]:
    """<sensor>_arrival, _peak, _peak_time (run), _arrival_ref, _peak_ref and the ratios
    run / reference, _noise, _max_raw, and _curve_error: the mean |difference| of the run's
    and the reference's moving averages from the reference's arrival to the end of the
    shorter of the two."""
    from sphcli.probes import trailing_mean

    te, pe = reference(sensor)
    ta = arrival(s.t, s.raw)
    tp, pp = first_peak(s.t, s.smooth, ta)
    ta_e = arrival(te, pe)
    tg, ag = smooth_reference(te, pe, window_star)
    _, pp_e = first_peak(tg, ag, ta_e)
    span = (tg >= ta_e) & (tg <= min(float(s.t[-1]), float(tg[-1])))
    err = (float(np.mean(np.abs(np.interp(tg[span], s.t, s.smooth) - ag[span])))
           if span.any() else float("nan"))
    # the same noise metric on the reference's own curve, sampled every 1 ms: what the
    # metric takes from the signal itself (its impact's rise), not from noise
    tr = np.arange(0.0, te[-1], float(t_star(0.001)))
    pr = np.interp(tr, te, pe, left=0.0)
    ref = SensorSeries(tr, pr, trailing_mean(tr, pr, window_star))
    return {f"{sensor}_arrival": ta, f"{sensor}_arrival_ref": ta_e,
            f"{sensor}_arrival_ratio": ta / ta_e, f"{sensor}_peak": pp,
            f"{sensor}_peak_time": tp, f"{sensor}_peak_ref": pp_e,
            f"{sensor}_peak_ratio": pp / pp_e if pp_e else float("nan"),
            f"{sensor}_noise": noise(s, ta), f"{sensor}_noise_ref": noise(ref, arrival(tr, pr)),
            f"{sensor}_max_raw": float(np.max(s.raw)),
            f"{sensor}_curve_error": err}


# --- runs ------------------------------------------------------------------------------------
def resolution(ctx: Context) -> float:
    """H / 60 in the full suite: there every bounded number holds with margin (arrivals
    within 2 %, first peaks within 7 % of the converged solution); the quick one's H / 30 is
    a smoke run."""
    return 0.02 if ctx.quick else 0.01


def end_time(ctx: Context) -> float:
    """t* = 4.5 (quick: past the first impact) or 7.1 (the re-impact too)."""
    return 1.11 if ctx.quick else 1.75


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


def noise_ratios(metrics: dict[str, float], old: dict[str, float]) -> dict[str, float]:
    """<sensor>_noise_ratio: the run's noise over the earlier defaults' (and their noise as
    <sensor>_noise_old)."""
    out = {}
    for s in SENSORS:
        out[f"{s}_noise_old"] = old[f"{s}_noise"]
        out[f"{s}_noise_ratio"] = (metrics[f"{s}_noise"] / old[f"{s}_noise"]
                                   if old[f"{s}_noise"] else float("nan"))
    return out


def bounds() -> list[Bound]:
    whys = {"arrival": (0.95, 1.05, ARRIVAL_WHY), "peak": (0.80, 1.20, PEAK_WHY),
            "noise": (None, NOISE_RATIO, NOISE_WHY)}
    return [Bound(f"{s}_{k}_ratio", *whys[k]) for s, sensor in SENSORS.items()
            for k in sensor.bounded]


def plot(ctx: Context, curves: list[tuple[str, dict[str, SensorSeries]]], name: str,
         t_max: float) -> str:
    plt = pyplot()
    fig, grid = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    axes = list(grid.ravel())
    w = float(t_star(AVERAGE))
    for ax, s in zip(axes, SENSORS):
        te, pe = reference(s)
        ref = REFERENCES[SENSORS[s].reference]
        for k, (label, series) in enumerate(curves):
            ser = series[s]
            if k == 0:
                ax.plot(ser.t, ser.raw, color="0.75", lw=0.5, label=f"{label}, raw")
            ax.plot(ser.t, ser.smooth, lw=1.3 if k == 0 else 0.8,
                    label=f"{label}, moving average")
        ax.plot(te, pe, "ko", mfc="none", ms=2.5, label=ref.label)
        ax.plot(*smooth_reference(te, pe, w), "k--", lw=0.8, label="the same average")
        ax.axhline(ARRIVAL, color="r", lw=0.6, ls=":", label=f"arrival level {ARRIVAL:g}")
        top = max(1.5, 1.3 * float(np.nanmax(pe)))
        ax.set(xlabel=r"$t\sqrt{g/H}$", ylabel=r"$p / \rho g H$", xlim=(2.0, t_max),
               ylim=(-0.2, top), title=f"{s}: y = {SENSORS[s].y * 1000:g} mm "
                                       f"({'experiment' if ref.measured else '2D solution'})")
    return save_plot(fig, ctx, name, axes)


def run(ctx: Context) -> Result:
    dx = resolution(ctx)
    t_end = end_time(ctx)
    name = f"dam_break_pressure_dx{dx:g}"
    old_name = f"dam_break_pressure_old_model_dx{dx:g}"
    run_dir = ctx.run(name, CASE, *overrides(dx, t_end))
    old_dir = ctx.run(old_name, CASE, *overrides(dx, t_end, OLD_MODEL))
    metrics, series = measure(run_dir)
    old, old_series = measure(old_dir)
    metrics.update(noise_ratios(metrics, old))
    png = plot(ctx, [(f"dx = {dx:g} m", series), ("earlier defaults", old_series)],
               "dam_break_pressure", float(t_star(t_end)))
    rows = [[s, f"{SENSORS[s].y * 1000:g}", REFERENCES[SENSORS[s].reference].label,
             f"{metrics[s + '_arrival']:.3f}", f"{metrics[s + '_arrival_ref']:.3f}",
             f"{metrics[s + '_arrival_ratio']:.3f}", f"{metrics[s + '_peak']:.3f}",
             f"{metrics[s + '_peak_ref']:.3f}", f"{metrics[s + '_peak_ratio']:.3f}",
             f"{metrics[s + '_curve_error']:.3f}", f"{metrics[s + '_noise']:.3f}",
             f"{metrics[s + '_noise_ref']:.3f}", f"{metrics[s + '_noise_old']:.3f}",
             f"{metrics[s + '_noise_ratio']:.2f}"]
            for s in SENSORS]
    body = "\n\n".join([
        f"`cases/{CASE}` (a 2 H x H column, H = 0.6 m, in a tank 5.366 H long; wendland_c2 at "
        f"H = 3 dx, continuity density with density diffusion, Tait EOS, c0 = 10 sqrt(2 g H), "
        f"Monaghan alpha = 0.02, three layers of free-slip boundary particles) at dx = "
        f"{dx:g} m (H / {H / dx:.0f}), run to t* = {float(t_star(t_end)):.2f}; the earlier "
        f"defaults (`{' '.join(OLD_MODEL)}`) the same. Sensors of kind `sensor` on the right "
        f"wall (the mean pressure interpolant over their face, dx/2 into the fluid), sampled "
        f"every 1 ms with a trailing mean over {AVERAGE:g} s (t* = "
        f"{float(t_star(AVERAGE)):.3f}). References: {REFERENCES['buchner'].source}; "
        f"{REFERENCES['decourcy'].source}. Arrival = the first t* where the raw p* reaches "
        f"{ARRIVAL:g}; first peak = the largest moving average within t* {PEAK_WINDOW:g} of "
        f"the arrival, the reference's curve averaged the same way; curve error = the mean "
        f"|difference| of the two moving averages after the reference's arrival; noise = the "
        f"standard deviation of raw - moving average over the peak window. Bounded: "
        f"{', '.join(b.metric for b in bounds())}. The experiment's numbers at P1 are "
        f"reported only: at that height (S160) the converged 2D solution arrives 13 % later "
        f"and peaks at less than half of it. \"ref.'s own\" noise is the metric applied to "
        f"the reference curve: near the floor it is the impact's rise, not noise.",
        table(["sensor", "y mm", "reference", "arrival t*", "ref.", "ratio",
               "first peak p* (avg)", "ref. (avg)", "ratio", "curve error", "noise",
               "ref.'s own", "noise, earlier defaults", "ratio"], rows),
        f"![dam-break wall pressure]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds(), [png], [name, old_name])


# --- the study: the same case with other options ----------------------------------------------
VARIANTS = {
    "shipped": (),
    "earlier defaults": OLD_MODEL,
    "summation density": ("particles.density=mass", "density_diffusion.enabled=false"),
    "h_over_dx = 2": ("particles.h_over_dx=2.0",),
    "no-slip walls": ('container.slip="no"',),
}
STUDY_SENSORS = ("S6", "S30", "S60", "S160", "P1")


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
            run_dir = ctx.run(name, CASE, *overrides(dx, t_end, tuple(sets)))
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
                     f"{rec.wall_s:.0f}" if rec else "-"]
                    + [f"{m[s + '_arrival_ratio']:.3f} / {m[s + '_peak_ratio']:.2f}"
                       for s in STUDY_SENSORS]
                    + [f"{m['S60_noise']:.3f}", f"{m['P1_noise']:.3f}"])
    plot(ctx, curves, f"dam_break_pressure_study_dx{dx:g}", float(t_star(t_end)))
    return rows, out


STUDY_HEADER = (["variant", "overrides", "particles", "wall s"]
                + [f"{s} arrival / peak (ratios)" for s in STUDY_SENSORS]
                + ["S60 noise", "P1 noise"])
