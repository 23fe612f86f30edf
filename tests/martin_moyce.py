"""The bands the 2D dam break is held to against Martin & Moyce (1952) (tests/test_dam_break.py
for WCSPH, tests/test_dfsph.py for DFSPH): the surge front within 20 % of the experiment and
never more than 5 % behind it for 0.5 <= T <= 2.5, under Ritter's bound; the column height
within 10 % for tau <= 2."""
from __future__ import annotations

import math

import numpy as np

from sphcli.analysis import read_csv_columns
from sphcli.validation import analytic

G = 9.81


def check_front(series, a: float = 1.0) -> None:
    """series: sphcli.analysis.dam_break_series of a run of a column a wide."""
    exp = read_csv_columns(analytic.reference_dir() / analytic.FRONT_CSV)
    T = series.times * math.sqrt(2.0 * G / a)
    Z = series.front / a
    checked = 0
    for T_e, Z_e in zip(exp["T"], exp["Z"]):
        if not 0.5 <= T_e <= 2.5:
            continue
        assert T_e <= T[-1]
        z = float(np.interp(T_e, T, Z))
        assert z >= 0.95 * Z_e, f"T = {T_e}: front Z = {z:.3f} lags the experiment {Z_e}"
        assert abs(z - Z_e) <= 0.20 * Z_e, f"T = {T_e}: Z = {z:.3f} vs experiment {Z_e}"
        assert z < 1.0 + 2.0 * T_e, f"T = {T_e}: Z = {z:.3f} beyond the Ritter bound"
        checked += 1
    assert checked == 8
    # Ritter's bound holds over the whole run, not only at the experimental points.
    assert np.all(Z < 1.0 + 2.0 * T + 1e-12)


def check_height(series, a: float = 1.0) -> None:
    """The column (2 a tall at the start) within 10 % of the experiment for tau <= 2."""
    exp = read_csv_columns(analytic.reference_dir() / analytic.HEIGHT_CSV)
    tau = series.times * math.sqrt(G / a)
    Hs = series.height / (2.0 * a)
    checked = 0
    for tau_e, H_e in zip(exp["tau"], exp["H"]):
        if tau_e > 2.0:
            continue
        h = float(np.interp(tau_e, tau, Hs))
        assert abs(h - H_e) <= 0.10 * H_e, f"tau = {tau_e}: H = {h:.3f} vs experiment {H_e}"
        checked += 1
    assert checked == 9
