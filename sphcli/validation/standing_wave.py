"""Standing wave (first sloshing mode) in a rectangular tank against linear theory:
omega^2 = g k tanh(k h), k = pi / L, T = 2 pi / omega (sphcli/data/reference/analytic.md).

Two tanks, a deep one (cases/standing_wave_deep_2d.toml, k h = 2.2) and a shallow one
(cases/standing_wave_shallow_2d.toml, k h = 0.52), each started with a flat surface and
linear theory's velocity field, amplitude a / h = 0.02. Two gauges, at x = 0.1 L and 0.9 L,
give the elevation; half their difference is the first mode's signal (the even modes and
the start-up's change of the mean level, the same at both walls, cancel).

The period is read by a least-squares fit of a damped sine,
s(t) = exp(-gamma t) (A cos(omega t) + B sin(omega t)) + C, over every sample after the
first half period (the water's settling, START_SKIP): all samples take part, so the gauge noise
averages out, and the fit gives the damping rate gamma too. The zero crossings of
s - mean (linearly interpolated, their times fitted by a straight line in their index: the
slope is T / 2) are the check: the two should agree to a fraction of the bound.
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
    pyplot,
    save_plot,
    table,
)

NAME = "standing_wave"
TITLE = "Standing wave in a rectangular tank"
G = 9.81
PERIOD_BOUND = 0.02  # |T / T_linear - 1|
GAP_BOUND = 0.01  # |fit - crossings| of the period error: the signal is one clean mode
# The first half period is left out of the fits: with summation density the water settles
# (its level drops by 1-2 dx in ~0.1 s, see settled_depth) and the settling's waves cross
# zero several times there.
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


def mode_signal(probes_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times and half the difference of the left and right gauges' heights."""
    t, s, _ = gauge_signals(probes_csv)
    return t, s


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


QUICK_DX = {"deep": 0.05 / 3, "shallow": 0.018}  # the study's coarsest: 21 and 10 per depth
QUICK_PERIODS = 2.5


def quick_overrides(tank: Tank, quick: bool) -> tuple[str, ...]:
    """--quick: the coarsest spacing of the study (standing_wave_study.SPACINGS) and 2.5
    periods, about a third of the full runs' cost."""
    if not quick:
        return ()
    end = round(QUICK_PERIODS * linear_period(tank.length, tank.depth), 2)
    return (f"particles.dx={QUICK_DX[tank.key]!r}", f"time.end={end!r}",
            f"output.every={end!r}")


def run(ctx: Context) -> Result:
    metrics: dict[str, float] = {}
    rows, bounds, names = [], [], []
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for tank, ax in zip(TANKS, axes):
        name = f"standing_wave_{tank.key}" + ("_quick" if ctx.quick else "")
        run_dir = ctx.run(name, tank.case, *quick_overrides(tank, ctx.quick))
        names.append(name)
        t, s, level = gauge_signals(run_dir / "probes.csv")
        m = measure(t, s, tank.length, tank.depth)
        T0 = linear_period(tank.length, tank.depth)
        kh = math.pi / tank.length * tank.depth
        h_set = settled_depth(t, level)
        err_set = m.period / linear_period(tank.length, h_set) - 1.0
        metrics[f"{tank.key}_settled_depth"] = h_set
        metrics[f"{tank.key}_period_error_settled_depth"] = err_set
        metrics[f"{tank.key}_period_error"] = m.error
        metrics[f"{tank.key}_abs_period_error"] = abs(m.error)
        metrics[f"{tank.key}_period_error_crossings"] = m.error_crossings
        metrics[f"{tank.key}_estimator_gap"] = abs(m.error - m.error_crossings)
        metrics[f"{tank.key}_damping_ratio"] = m.damping_ratio
        metrics[f"{tank.key}_period_s"] = m.period
        bounds.append(Bound(f"{tank.key}_abs_period_error", None, PERIOD_BOUND,
                            f"{tank.key} tank (k h = {kh:.2f}): the first mode's period "
                            f"within 2 % of linear theory at a / h = 0.02 (nonlinear and "
                            f"compressibility corrections are ~(a k)^2 and ~(omega h / c0)^2, "
                            f"well below 1 %)"))
        bounds.append(Bound(f"{tank.key}_estimator_gap", None, GAP_BOUND,
                            "the fit and the zero crossings read the same period (to 0.2 % "
                            "and 0.5 % on a clean damped sine with the gauges' noise, "
                            "tests/test_standing_wave.py): a larger gap means the signal is "
                            "not one clean mode, and the period is not known to 2 %"))
        rows.append([tank.key, f"{tank.length:g} x {tank.depth:g} m", f"{kh:.3f}",
                     f"{T0:.4f} s", f"{m.period:.4f} s", f"{100 * m.error:+.2f} %",
                     f"{100 * m.error_crossings:+.2f} %", f"{m.damping_ratio:.4f}",
                     f"{h_set:.4f} m", f"{100 * err_set:+.2f} %"])
        ax.plot(t, 1000 * s, ".", ms=2, label="SPH (gauges' half difference)")
        tt = np.linspace(t[0], t[-1], 600)
        a0 = tank.amplitude * math.cos(0.1 * math.pi)
        ax.plot(tt, 1000 * a0 * np.sin(2 * math.pi * tt / T0), "k-", lw=1,
                label="linear theory (a cos(0.1 pi))")
        ax.set(xlabel="t (s)", ylabel="elevation (mm)", title=f"{tank.key} tank, k h = {kh:.2f}")
    png = save_plot(fig, ctx, "standing_wave", axes)
    body = "\n\n".join([
        "`cases/standing_wave_deep_2d.toml` and `cases/standing_wave_shallow_2d.toml`: the "
        "first sloshing mode of a rectangular tank (collision walls), started flat with "
        "linear theory's velocity field, a / h = 0.02, as shipped (wendland_c2, h_over_dx = "
        "2, summation density, Monaghan alpha = 0.02, c0 = 10 sqrt(2 g h)). Signal: half the "
        "difference of gauges at x = 0.1 L and 0.9 L. Period from a least-squares damped "
        "sine fit (zero crossings as a check); damping ratio gamma / omega."
        + (f" Quick mode: dx = {QUICK_DX['deep']:.4g} m (deep) and {QUICK_DX['shallow']:g} m "
           f"(shallow), {QUICK_PERIODS:g} periods." if ctx.quick else ""),
        table(["tank", "L x h", "k h", "T linear", "T SPH", "error (fit)",
               "error (crossings)", "damping ratio", "settled depth",
               "error against the settled depth"], rows),
        "The settled depth is the gauges' mean level over the second half of the run: "
        "with summation density the fluid by walls and surface starts below rho0 (its "
        "kernels are cut) and the water settles lower than it was filled; the last column "
        "reads linear theory at that depth (a diagnostic, not bounded).",
        f"![standing wave]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], names)
