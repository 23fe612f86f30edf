"""The elliptic drop (cases/drop_2d.toml; Monaghan 1994): a circular drop of radius R with
u = -A0 x, v = A0 y from velocity expressions, no gravity, no walls. For an inviscid
incompressible liquid the drop stays an ellipse, its semi-axes a (along x) and b (along y)
following

    da/dt = -A a,   db/dt = A b,   dA/dt = A^2 (a^2 - b^2) / (a^2 + b^2),

(from Euler's equations with p = P(t) (1 - x^2/a^2 - y^2/b^2), zero on the surface), so
a b = R^2. The run is measured by the second moments of the particle positions: for a
uniformly filled ellipse <x^2> = a^2 / 4 and <y^2> = b^2 / 4.
"""
from __future__ import annotations

import numpy as np
import pytest

from sphcli.case import load_case
from sphcli.data import cases_dir
from sphcli.io.rundir import Run
from sphcli.simulation import run_case

CASE = "drop_2d.toml"
A0 = 100.0
R = 0.1


def ellipse(t_end: float, steps: int = 20000) -> tuple[float, float]:
    """(a, b) at t_end by RK4 on the ODE above."""
    def f(y):
        a, b, A = y
        return np.array([-A * a, A * b, A * A * (a * a - b * b) / (a * a + b * b)])

    y = np.array([R, R, A0])
    h = t_end / steps
    for _ in range(steps):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(y[0]), float(y[1])


def semi_axes(frame) -> tuple[float, float]:
    x = frame.points[:, :2] - frame.points[:, :2].mean(axis=0)
    return 2.0 * float(np.sqrt(np.mean(x[:, 0] ** 2))), 2.0 * float(np.sqrt(np.mean(x[:, 1] ** 2)))


def test_the_ode_keeps_the_area_and_starts_stretching():
    a, b = ellipse(0.008)
    assert a * b == pytest.approx(R * R, rel=1e-9)
    assert 1.9 * R < b < 2.1 * R and 0.45 * R < a < 0.55 * R  # the ODE at A0 t = 0.8


def test_drop_follows_the_elliptic_solution(tmp_path):
    """dx = R / 12.5 (coarser than shipped), to A0 t = 0.8: the long semi-axis within 1 %
    of the ODE's (measured +0.29 %, at the shipped dx +0.40 %, on the drop's volume-fitted
    lattice; +0.09 % and +0.34 % with fill = "corner"), the mean density within
    0.5 % of rho0 (the start's pressure expression is the flow's own: without it the drop
    is compressed by 0.3 % until the pressure builds). Not bounded: the short semi-axis,
    2 R / 12.5 = 6 particles across at the end, reads 5 % wider than the ODE's at this dx
    and at the shipped one, with or without viscosity, diffusion, a stiffer c0 or the
    start's pressure (summation density: 3.4 %); not explained yet (docs/geometry.md)."""
    c = load_case(cases_dir() / CASE, ("particles.dx=0.008", 'output.formats=["vtkhdf"]'))
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    run = Run(tmp_path / "run")
    a0, b0 = semi_axes(run.frame(0))
    a1, b1 = semi_axes(run.frame(-1))
    a, b = ellipse(float(run.times[-1]))
    # the lattice's own moments at t = 0 scale the measurement (a disc filled on a
    # lattice is not exactly a disc of radius R)
    assert b1 / b0 * R == pytest.approx(b, rel=0.01)
    assert a1 / a0 * R < a * 1.10  # stretched, not left round (a0 = R = 2 a)
    rho = np.asarray(run.frame(-1).fields["density"])
    assert rho.mean() == pytest.approx(1000.0, rel=0.005)
