"""Dam break released by a gate lifted at constant speed V (cases/dam_break_gate_2d.toml,
--set bodies.0.motion.velocity=[0,V]): how the release time 2a / V shifts the front,
against the instantaneous release at the same dx and against Martin & Moyce (1952).

The shift is measured in time at fixed front positions: dT(Z) = T_gate(Z) - T_instant(Z)
for Z = 1.5, 2, 2.5, 3 (T of the first frame whose front reaches Z, interpolated), and the
experiment's own dT_exp(Z) = T_exp(Z) - T_instant(Z) beside it.
"""
from __future__ import annotations

import numpy as np

from sphcli.analysis import DamBreakSeries, dam_break_series
from sphcli.io import read_diagnostics
from sphcli.validation import analytic as an
from sphcli.validation import dam_break as db
from sphcli.validation.common import Bound, Context, Result, pyplot, save_plot, table

NAME = "dam_break_gate"
TITLE = "Dam break released by a lifted gate"
SPEEDS = (2.0, 4.0, 16.0)  # m/s: the gate clears the 2 m column in 1, 0.5, 0.125 s
Z_LEVELS = np.array([1.5, 2.0, 2.5, 3.0])


def spacing(ctx: Context) -> float:
    return 0.04 if ctx.quick else 0.02


def arrival_times(T: np.ndarray, Z: np.ndarray, levels=Z_LEVELS) -> np.ndarray:
    """T at which the front first reaches each level (its running maximum interpolated)."""
    reach = np.maximum.accumulate(Z)
    out = np.full(len(levels), np.nan)
    for i, z in enumerate(levels):
        k = int(np.searchsorted(reach, z))  # first frame with reach >= z
        if 0 < k < reach.size:
            z0, z1 = reach[k - 1], reach[k]
            out[i] = T[k - 1] + (T[k] - T[k - 1]) * (z - z0) / (z1 - z0)
    return out


def series_arrivals(s: DamBreakSeries) -> np.ndarray:
    return arrival_times(an.front_time(s.times, db.A), s.front / db.A)


def shift_text(metrics: dict, d_exp: np.ndarray) -> str:
    """What the numbers say, in words (from the numbers, never fixed text)."""
    slow = f"V{min(SPEEDS):g}_shift_mean"
    d = metrics[slow]
    words = (f"The experiment reaches these positions {np.mean(d_exp):+.2f} (mean dT) after the "
             f"instantaneous SPH release; the slowest gate ({min(SPEEDS):g} m/s) shifts the "
             f"simulated front by {d:+.2f} ({'earlier' if d < 0 else 'later'}).")
    if d < 0:
        words += (" A slow gate does not delay the simulated front here: while it is partly "
                  "open the water leaves through the slot under it as a jet along the "
                  "(free-slip) floor, driven by the full head of the column, and the jet runs "
                  "ahead of the front of the instantaneous collapse.")
    return words


def run(ctx: Context) -> Result:
    front_exp, _ = db.experiment()
    dx = spacing(ctx)
    instant = db.run_2d(ctx, dx)
    t_inst = series_arrivals(instant)
    d_exp = arrival_times(*front_exp) - t_inst
    metrics: dict[str, float] = {"experiment_shift_mean": float(np.mean(d_exp))}
    metrics.update(db.front_metrics("instant_", instant, front_exp))
    rows = [["instant", "0", "0", db.ratio_text(metrics, "instant_front_ratio"),
             " / ".join("0.00" for _ in Z_LEVELS), "0.000", "-"]]
    curves, names = [], [f"dam_break_2d_dx{dx:g}"]
    for V in SPEEDS:
        name = f"dam_break_gate_V{V:g}_dx{dx:g}"
        run_dir = ctx.run(name, "dam_break_gate_2d.toml", f"bodies.0.motion.velocity=[0.0, {V!r}]",
                          *db.common_overrides(dx, db.end_time(ctx)))
        names.append(name)
        s = dam_break_series(run_dir, dx)
        curves.append((V, s))
        p = f"V{V:g}_"
        metrics.update(db.front_metrics(p, s, front_exp))
        shift = series_arrivals(s) - t_inst
        metrics[p + "shift_mean"] = float(np.mean(shift))
        metrics[p + "front_change"] = db.curve_distance(s, instant)
        metrics[p + "penetrations_max"] = float(
            read_diagnostics(run_dir / "diagnostics.csv")["penetrations"].max())
        t_open = 2.0 / V
        rows.append([f"{V:g} m/s", f"{t_open:.3g} s", f"{float(an.front_time(t_open, db.A)):.2f}",
                     db.ratio_text(metrics, p + "front_ratio"),
                     " / ".join(f"{d:+.2f}" for d in shift), f"{metrics[p + 'front_change']:.3f}",
                     f"{metrics[p + 'penetrations_max']:.0f}"])
    rows.append(["experiment", "", "", "1", " / ".join(f"{d:+.2f}" for d in d_exp), "", ""])
    changes = [metrics[f"V{V:g}_front_change"] for V in SPEEDS]  # fastest gate last
    metrics["change_decreases_with_speed"] = float(all(a >= b for a, b in zip(changes,
                                                                               changes[1:])))
    fast = f"V{max(SPEEDS):g}_"
    bounds = [Bound(f"V{V:g}_penetrations_max", None, 0,
                    "the gate is a wall: no fluid particle may be left inside it") for V in SPEEDS]
    bounds += [Bound(f"V{V:g}_ritter_fraction", None, 1.0,
                     db.RITTER_WHY + "; a jet under the gate, at most sqrt(2 g 2a), is slower")
               for V in SPEEDS]
    bounds += [
        Bound(fast + "front_change", None, 0.02,
              f"a gate lifted at {max(SPEEDS):g} m/s clears the column before the fluid behind "
              f"it has moved (it outruns the free fall of the column's top, < sqrt(2 g 2a) = "
              f"6.3 m/s): the release is instantaneous, the fronts agree to the estimator's dx"),
        Bound("change_decreases_with_speed", 1, None,
              "the slower the gate, the more the flow departs from the instantaneous release "
              "(mean |Z_gate - Z_instant| grows as V falls)"),
    ]

    plt = pyplot()
    fig, (ax_z, ax_r) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    db.front_panels(ax_z, ax_r, [(instant, "instantaneous", {"color": "k"})]
                    + [(s, f"gate {V:g} m/s", {}) for V, s in curves], front_exp,
                    float(an.front_time(db.end_time(ctx), db.A)), f"Surge front, dx = {dx:g} m")
    png = save_plot(fig, ctx, "dam_break_gate", (ax_z, ax_r))

    body = "\n\n".join([
        f"`cases/dam_break_gate_2d.toml`: the column of the 2D dam break held by a 0.04 m "
        f"thick gate (an obstacle body, collisions only) lifted at V = "
        f"{', '.join(f'{V:g}' for V in SPEEDS)} m/s from t = 0 (`--set "
        f"bodies.0.motion.velocity=[0,V]`), at dx = {dx:g} m to t = {db.end_time(ctx):g} s, "
        f"against the instantaneous release at the same dx and {an.MARTIN_MOYCE}. "
        f"dT: the delay in T of the front's arrival at Z = "
        f"{', '.join(f'{z:g}' for z in Z_LEVELS)} against the instantaneous release (negative: "
        f"earlier); change: mean |Z_gate - Z_instant| over 0 < T <= 2.5.",
        table(["release", "gate clears the column at t", "at T", "Z / Z_exp: mean (min - max)",
               "dT at Z = " + " / ".join(f"{z:g}" for z in Z_LEVELS), "change (a)",
               "penetrations"], rows),
        shift_text(metrics, d_exp),
        f"![dam break with a gate]({png})",
    ])
    return Result(NAME, TITLE, body, metrics, bounds, [png], names)
