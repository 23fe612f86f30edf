"""Standing wave (first sloshing mode) in a rectangular tank against linear theory:
omega^2 = g k tanh(k h), k = pi / L, T = 2 pi / omega (sphcli/data/reference/analytic.md).

Two tanks, a deep one (cases/standing_wave_deep_2d.toml, k h = 2.2) and a shallow one
(cases/standing_wave_shallow_2d.toml, k h = 0.52), each started with a flat surface and
linear theory's velocity field, amplitude a / h = 0.02.

The signal is the fluid's horizontal momentum (diagnostics.csv, a row per frame): the first
mode's velocity u ~ sin(k x) has one sign across the tank, so its momentum oscillates as
cos(omega t), while the even modes and the vertical start-up (the column's compression)
carry none. It is a sum over every particle, so it has none of a gauge's granularity: at
a / dx ~ 0.5 a gauge's reading moves by a fraction of a spacing. The gauges (x = 0.1 L and
0.9 L, half their difference) are read too, as a check and for the settled depth.

The period is read by a least-squares fit of a damped sine,
s(t) = exp(-gamma t) (A cos(omega t) + B sin(omega t)) + C, over every sample after the
first half period (START_SKIP): all samples take part, so noise averages out, and the fit
gives the damping rate gamma too. The zero crossings of s - mean (linearly interpolated,
their times fitted by a straight line in their index: the slope is T / 2) are the check:
the two should agree to a fraction of the bound.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli.analysis import read_csv_columns
from sphcli.validation.common import (
    Bound,
    Context,
    Result,
    ValidationError,
    cases_dir,
    pyplot,
    save_plot,
    table,
)

NAME = "standing_wave"
TITLE = "Standing wave in a rectangular tank"
G = 9.81
PERIOD_BOUND = 0.02  # |T / T_linear - 1|
GAP_BOUND = 0.01  # |fit - crossings| of the period error: the signal is one clean mode
# The first half period is left out of the fits: the start-up's acoustic transient (the
# column compresses under its weight) and, with summation density, the water's settling
# (its level drops by 1-2 dx in ~0.1 s, see settled_depth) ride on it.
START_SKIP = 0.5


@dataclass(frozen=True)
class Tank:
    key: str
    case: str
    length: float
    depth: float
    amplitude: float


TANKS = (
    Tank("deep", "standing_wave_deep_2d.toml", 0.5, 0.35, 0.007),
    Tank("shallow", "standing_wave_shallow_2d.toml", 1.08, 0.18, 0.0036),
)


def linear_omega(length: float, depth: float, g: float = G, mode: int = 1) -> float:
    """omega_n of linear theory: omega^2 = g k tanh(k h), k = n pi / L."""
    k = mode * math.pi / length
    return math.sqrt(g * k * math.tanh(k * depth))


def linear_period(length: float, depth: float, g: float = G, mode: int = 1) -> float:
    return 2.0 * math.pi / linear_omega(length, depth, g, mode)


def zero_crossings(t: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Times where s changes sign, linearly interpolated between samples (a sample exactly
    at zero counts once)."""
    t, s = np.asarray(t, dtype=np.float64), np.asarray(s, dtype=np.float64)
    a, b = s[:-1], s[1:]
    i = np.nonzero(((a < 0.0) & (b >= 0.0)) | ((a > 0.0) & (b <= 0.0)))[0]
    return t[i] + (t[i + 1] - t[i]) * a[i] / (a[i] - b[i])


def crossing_period(t: np.ndarray, s: np.ndarray, band: float = 0.25) -> float:
    """The period from the zero crossings of s - mean(s): twice the slope of a straight-line
    fit of the crossing times against their index. Noise makes a signal cross zero several
    times in a row; a crossing counts once the signal has gone from beyond -d to beyond +d
    (or back), d = band x its rms, and lies at the mean of the sign changes in between. NaN
    with fewer than three crossings."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(s, dtype=np.float64) - np.mean(s)
    d = band * float(np.sqrt(np.mean(x * x)))
    raw = zero_crossings(t, x)
    out, state, since = [], 0, 0.0  # state: the side last beyond the band (+1, -1, 0)
    for ti, xi in zip(t, x):
        side = 1 if xi > d else -1 if xi < -d else 0
        if side == 0:
            continue
        if state and side != state:
            z = raw[(raw >= since) & (raw <= ti)]
            if z.size:
                out.append(float(z.mean()))
        state, since = side, ti  # the last sample beyond the band
    if len(out) < 3:
        return math.nan
    return 2.0 * float(np.polyfit(np.arange(len(out)), np.array(out), 1)[0])


@dataclass(frozen=True)
class SineFit:
    omega: float
    gamma: float  # amplitude decay rate, 1/s
    amplitude: float  # at t = 0: sqrt(A^2 + B^2)
    offset: float
    rms_residual: float

    @property
    def period(self) -> float:
        return 2.0 * math.pi / self.omega


def _fit_linear(t, s, omegas, gamma):
    """For each omega (M,) at one gamma: least squares of s on [e cos, e sin, 1]; returns
    the coefficients (M, 3) and the residual sums of squares (M,)."""
    e = np.exp(-gamma * t)[None, :]
    wt = omegas[:, None] * t[None, :]
    X = np.stack([e * np.cos(wt), e * np.sin(wt), np.ones_like(wt)], axis=2)  # (M, N, 3)
    XtX = np.einsum("mni,mnj->mij", X, X)
    Xty = np.einsum("mni,n->mi", X, s)
    c = np.linalg.solve(XtX, Xty[..., None])[..., 0]
    r = s[None, :] - np.einsum("mni,mi->mn", X, c)
    return c, (r * r).sum(axis=1)


def damped_sine_fit(t: np.ndarray, s: np.ndarray, omega_guess: float,
                    span: float = 0.25) -> SineFit:
    """The least-squares damped sine exp(-gamma t) (A cos wt + B sin wt) + C: a grid over
    omega (within +-span of the guess) and gamma, refined three times around the best point
    (A, B, C solved exactly at each). Raises ValueError on fewer than 8 samples."""
    t, s = np.asarray(t, dtype=np.float64), np.asarray(s, dtype=np.float64)
    if t.size < 8:
        raise ValueError(f"{t.size} samples: too few for a damped-sine fit")
    w_lo, w_hi = omega_guess * (1.0 - span), omega_guess * (1.0 + span)
    g_lo, g_hi = 0.0, omega_guess / 2.0  # up to a damping ratio of 0.5
    best = None
    for _ in range(4):
        omegas = np.linspace(w_lo, w_hi, 161)
        for gamma in np.linspace(g_lo, g_hi, 41):
            c, rss = _fit_linear(t, s, omegas, gamma)
            k = int(np.argmin(rss))
            if best is None or rss[k] < best[0]:
                best = (float(rss[k]), float(omegas[k]), float(gamma), c[k])
        dw, dg = (w_hi - w_lo) / 160 * 4, max((g_hi - g_lo) / 40 * 4, 1e-12)
        w_lo, w_hi = best[1] - dw, best[1] + dw
        g_lo, g_hi = max(best[2] - dg, 0.0), best[2] + dg
    rss, omega, gamma, c = best
    return SineFit(omega, gamma, float(math.hypot(c[0], c[1])), float(c[2]),
                   math.sqrt(rss / t.size))


def gauge_signals(probes_csv: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, half the difference of the left and right gauges' heights (the first mode)
    and their mean (the still-water level, which the first mode leaves unchanged)."""
    d = read_csv_columns(probes_csv)
    try:
        left, right = d["gauge_left.height"], d["gauge_right.height"]
    except KeyError as e:
        raise ValidationError(f"{probes_csv}: no column {e} (the case's gauges gauge_left "
                              f"and gauge_right)") from None
    ok = np.isfinite(left) & np.isfinite(right)
    return d["time"][ok], 0.5 * (left[ok] - right[ok]), 0.5 * (left[ok] + right[ok])


def momentum_signal(diagnostics_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times and the fluid's horizontal momentum (diagnostics.csv's momentum_x)."""
    d = read_csv_columns(diagnostics_csv)
    if "momentum_x" not in d or d["momentum_x"].size < 8:
        raise ValidationError(f"{diagnostics_csv}: no momentum_x column, or fewer than 8 "
                              f"rows (the cases write a frame every 0.02 s)")
    return d["time"], d["momentum_x"]


def settled_depth(t: np.ndarray, level: np.ndarray) -> float:
    """The still-water depth after the start: the gauges' mean level over the second half
    of the run (the floor at y = 0). Summation density starts the fluid near walls and
    surface below rho0 (their kernels are cut), so the water settles lower than the blocks
    were filled: the depth linear theory should then be read at."""
    return float(np.mean(level[t >= 0.5 * t[-1]]))


@dataclass(frozen=True)
class Measured:
    period: float  # from the fit
    period_crossings: float
    error: float  # period / linear - 1
    error_crossings: float
    gamma: float
    damping_ratio: float  # gamma / omega
    amplitude: float  # of the fit, at t = 0
    rms_residual: float


def measure(t: np.ndarray, s: np.ndarray, length: float, depth: float,
            g: float = G) -> Measured:
    """The period, its error against linear theory and the damping of a run's signal."""
    T0 = linear_period(length, depth, g)
    keep = t >= START_SKIP * T0
    fit = damped_sine_fit(t[keep], s[keep], 2.0 * math.pi / T0)
    tc = crossing_period(t[keep], s[keep])
    return Measured(fit.period, tc, fit.period / T0 - 1.0, tc / T0 - 1.0, fit.gamma,
                    fit.gamma / fit.omega, fit.amplitude, fit.rms_residual)


# --quick: the deep tank at 21 particles per depth, 2.5 periods. The shallow tank runs in the
# full suite only: its period error falls as dx only from ~20 particles per depth on (-4.3 %
# at 15, -2.3 % at 30, within 2 % from ~45: docs/convergence.md), and 50 per depth take ~10
# minutes, too long for the quick suite.
QUICK_DX = {"deep": 0.05 / 3}
QUICK_PERIODS = 2.5


def quick_overrides(tank: Tank, quick: bool) -> tuple[str, ...]:
    """--quick: a coarse spacing (QUICK_DX) and 2.5 periods."""
    if not quick:
        return ()
    end = round(QUICK_PERIODS * linear_period(tank.length, tank.depth), 2)
    return (f"particles.dx={QUICK_DX[tank.key]!r}", f"time.end={end!r}")


PERIOD_WHY = ("the first mode's period within 2 % of linear theory at a / h = 0.02 "
              "(nonlinear and compressibility corrections are ~(a k)^2 and ~(omega h / c0)^2, "
              "well below 1 %)")
GAP_WHY = ("the fit and the zero crossings read the same period (to 0.2 % and 0.5 % on a "
           "clean damped sine with a gauge's noise, tests/test_standing_wave.py): a larger gap "
           "means the signal is not one clean mode, and the period is not known to 2 %")


def _measure_run(run_dir: Path, tank: Tank):
    t, s = momentum_signal(run_dir / "diagnostics.csv")
    m = measure(t, s, tank.length, tank.depth)
    tg, sg, level = gauge_signals(run_dir / "probes.csv")
    mg = measure(tg, sg, tank.length, tank.depth)
    return t, s, m, mg, settled_depth(tg, level)


def run(ctx: Context) -> Result:
    metrics: dict[str, float] = {}
    rows, bounds, names = [], [], []
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for tank, ax in zip(TANKS, axes):
        T0 = linear_period(tank.length, tank.depth)
        kh = math.pi / tank.length * tank.depth
        if ctx.quick and tank.key not in QUICK_DX:
            rows.append([tank.key, f"{tank.length:g} x {tank.depth:g} m", f"{kh:.3f}",
                         "full suite only"] + [""] * 8)
            ax.set_axis_off()
            continue
        name = f"standing_wave_{tank.key}" + ("_quick" if ctx.quick else "")
        run_dir = ctx.run(name, tank.case, *quick_overrides(tank, ctx.quick))
        names.append(name)
        n = tank.depth / (QUICK_DX[tank.key] if ctx.quick else _case_dx(tank))
        t, s, m, mg, h_set = _measure_run(run_dir, tank)
        err_set = m.period / linear_period(tank.length, h_set) - 1.0
        key = tank.key
        metrics[f"{key}_period_error_gauges"] = mg.error
        metrics[f"{key}_settled_depth"] = h_set
        metrics[f"{key}_period_error_settled_depth"] = err_set
        metrics[f"{key}_period_error"] = m.error
        metrics[f"{key}_abs_period_error"] = abs(m.error)
        metrics[f"{key}_period_error_crossings"] = m.error_crossings
        metrics[f"{key}_estimator_gap"] = abs(m.error - m.error_crossings)
        metrics[f"{key}_damping_ratio"] = m.damping_ratio
        metrics[f"{key}_period_s"] = m.period
        metrics[f"{key}_particles_per_depth"] = n
        bounds.append(Bound(f"{key}_abs_period_error", None, PERIOD_BOUND,
                            f"{key} tank (k h = {kh:.2f}): {PERIOD_WHY}"))
        bounds.append(Bound(f"{key}_estimator_gap", None, GAP_BOUND, GAP_WHY))
        rows.append([key, f"{tank.length:g} x {tank.depth:g} m", f"{kh:.3f}", f"{n:.0f}",
                     f"{T0:.4f} s", f"{m.period:.4f} s", f"{100 * m.error:+.2f} %",
                     f"{100 * m.error_crossings:+.2f} %", f"{100 * mg.error:+.2f} %",
                     f"{m.damping_ratio:.4f}", f"{h_set:.4f} m", f"{100 * err_set:+.2f} %"])
        ax.plot(t, s / s[0], ".", ms=2, label="SPH: momentum / its start")
        tt = np.linspace(0.0, t[-1], 600)
        ax.plot(tt, np.cos(2 * math.pi * tt / T0), "k-", lw=1, label="linear theory")
        ax.set(xlabel="t (s)", ylabel="horizontal momentum (-)",
               title=f"{key} tank, k h = {kh:.2f}, {n:.0f} particles per depth")
    png = save_plot(fig, ctx, "standing_wave", [a for a in axes if a.axison])
    body = "\n\n".join([
        "`cases/standing_wave_deep_2d.toml` and `cases/standing_wave_shallow_2d.toml`: the "
        "first sloshing mode of a rectangular tank, started flat with linear theory's "
        "velocity field, a / h = 0.02, as shipped: wendland_c2 at H = 3 dx, continuity "
        "density with density diffusion (delta = 0.1, Fourtakas), walls of three layers of "
        "boundary particles with free slip, Monaghan alpha = 0.02, c0 = 10 sqrt(2 g h); 28 "
        "(deep) and 50 (shallow) particles per depth. Signal: the fluid's horizontal "
        "momentum (a frame every 0.02 s). Period from a least-squares damped sine fit after "
        "half a period (zero crossings as a check; the gauges' half difference, x = 0.1 L "
        "and 0.9 L, read the same way as a third); damping ratio gamma / omega."
        + (f" Quick mode: the deep tank at dx = {QUICK_DX['deep']:.4g} m, "
           f"{QUICK_PERIODS:g} periods; the shallow tank is in the full suite only (it "
           f"needs ~45 particles per depth for 2 %, docs/convergence.md)." if ctx.quick
           else ""),
        table(["tank", "L x h", "k h", "per depth", "T linear", "T SPH", "error (fit)",
               "error (crossings)", "error (gauges)", "damping ratio", "settled depth",
               "error against the settled depth"], rows),
        "The settled depth is the gauges' mean level over the second half of the run; the "
        "last column reads linear theory at that depth (a diagnostic, not bounded).",
        f"![standing wave]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], names)


def _case_dx(tank: Tank) -> float:
    from sphcli.case import load_case

    return load_case(cases_dir() / tank.case).particles.dx
