"""Initial pressure fields of a fluid block (`[[blocks]] pressure`, sphcli.initial_pressure):
the hydrostatic start against its formulas (density from the inverse equation of state, the
lattice compressed along gravity by rho0 / rho), the forces it starts with (the walls show
rho0, sphcli/physics/terms/walls.py), and a tank started so staying at rest while one
started at rho0 falls.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from sphcli.case.load import load_case_text
from sphcli.io import read_vtkhdf
from sphcli.model import derive
from sphcli.solver import Solver
from sphcli.state import FLUID, initial_state
from timeouts import scaled

G, DEPTH, WIDTH, DX, C0, RHO0 = 1.0, 0.3, 0.4, 0.02, 5.0, 1000.0


def tank(extra: str = "", pressure: str = "hydrostatic", eos: str = "tait",
         gravity=(0.0, -G), end: float = 0.5) -> str:
    """A tank WIDTH x DEPTH with walls of three layers of boundary particles (H = 3 dx), at
    c0 = C0 (about 10 sqrt(g D)), continuity density with the corrected diffusion."""
    w = 3 * DX
    return f"""
[domain]
dimension = 2
lower = [{-w}, {-w}]
upper = [{WIDTH + w}, 0.5]
[particles]
dx = {DX}
h_over_dx = 3.0
density = "continuity"
[density_diffusion]
enabled = true
[fluid]
c0 = {C0}
eos = "{eos}"
[forces]
gravity = [{gravity[0]}, {gravity[1]}]
[time]
end = {end}
[output]
every = 0.25
formats = ["vtkhdf"]
[[blocks]]
lower = [0.0, 0.0]
upper = [{WIDTH}, {DEPTH}]
pressure = "{pressure}"
[[blocks]]
kind = "boundary"
lower = [{-w}, {-w}]
upper = [{WIDTH + w}, 0.0]
[[blocks]]
kind = "boundary"
lower = [{-w}, 0.0]
upper = [0.0, 0.5]
[[blocks]]
kind = "boundary"
lower = [{WIDTH}, 0.0]
upper = [{WIDTH + w}, 0.5]
{extra}"""


def lattice_y() -> np.ndarray:
    """The undisturbed lattice's heights of the water block."""
    return (np.arange(round(DEPTH / DX)) + 0.5) * DX


@pytest.mark.parametrize("eos", ["tait", "linear"])
def test_hydrostatic_density_and_compressed_lattice_against_the_formulas(eos):
    case = load_case_text(tank(eos=eos))
    model = derive(case)
    s = initial_state(case, model.bodies, model.hydrostatics)
    fluid = s.kind == FLUID
    assert np.all(s.rho[~fluid] == RHO0)
    ep = model.eos_params
    # p(rho) = rho0 g d0, d0 the depth on the undisturbed lattice (the column's weight)
    y0 = lattice_y()
    d0 = DEPTH - y0
    rho = np.unique(np.round(s.rho[fluid], 9))[::-1]  # one density per row, deepest first
    assert rho.size == y0.size
    if eos == "tait":
        p = ep.stiffness * ((rho / RHO0) ** 7 - 1.0)
        k = RHO0 * G / ep.stiffness  # rho0 / rho = (1 + k s)^(-1/7)
        F = lambda s: (1.0 + k * s) ** (6.0 / 7.0) / (k * 6.0 / 7.0)  # noqa: E731
    else:
        p = ep.stiffness * (rho - RHO0)
        k = G / C0**2  # rho0 / rho = 1 / (1 + k s)
        F = lambda s: np.log1p(k * s) / k  # noqa: E731
    np.testing.assert_allclose(p, RHO0 * G * d0, rtol=1e-9, atol=1e-9)
    # each row moved down to y = int_{d0}^{D} rho0 / rho ds above the floor
    rows = np.unique(np.round(s.pos[1, fluid], 12))
    np.testing.assert_allclose(rows, F(DEPTH) - F(d0), rtol=0, atol=1e-7 * DX)  # quadrature
    # x untouched, and the top row lower by about g D^2 / (2 c0^2) than on the lattice
    np.testing.assert_allclose(np.unique(np.round(s.pos[0, fluid], 12)),
                               (np.arange(round(WIDTH / DX)) + 0.5) * DX, atol=1e-12)
    sink = y0[-1] - rows[-1]
    assert sink == pytest.approx(G * DEPTH**2 / (2 * C0**2), rel=0.1)


def test_hydrostatic_start_along_oblique_gravity():
    g = (-0.6, -0.8)  # |g| = 1, e = g: depth grows along it from the block's top corner
    case = load_case_text(tank(gravity=g))
    model = derive(case)
    lattice = initial_state(load_case_text(tank(gravity=g, pressure="none")))
    s = initial_state(case, model.bodies, model.hydrostatics)
    fluid = s.kind == FLUID
    e = np.array(g)
    moved = s.pos[:, fluid] - lattice.pos[:, fluid]
    # every site moved along gravity only, and downwards
    np.testing.assert_allclose(moved[0] * e[1] - moved[1] * e[0], 0.0, atol=1e-12)
    assert np.all(moved.T @ e >= -1e-15)
    top = min(0.0 * e[0], WIDTH * e[0]) + min(0.0 * e[1], DEPTH * e[1])
    depth = lattice.pos[:, fluid].T @ e - top
    ep = model.eos_params
    p = ep.stiffness * ((s.rho[fluid] / RHO0) ** 7 - 1.0)
    np.testing.assert_allclose(p, RHO0 * depth, rtol=1e-9, atol=1e-9)


def test_no_pressure_field_is_the_lattice_at_rho0():
    case = load_case_text(tank(pressure="none"))
    s = initial_state(case)
    assert np.all(s.rho == RHO0)
    fluid = s.kind == FLUID
    np.testing.assert_allclose(np.unique(np.round(s.pos[1, fluid], 12)), lattice_y())


def test_hydrostatic_start_is_balanced_at_the_floor():
    """The first force evaluation of the hydrostatic start: gravity balanced to the lattice's
    gradient error (wendland_c2 at H = 3 dx: -m sum_j y_ji d_y W_ij = 0.992 on the lattice,
    a residual of 0.8 % of g) everywhere below the surface rows, the floor's first rows
    included. With the density of the extrapolated pressure on the walls instead of rho0,
    the compressed fluid next to the floor was drawn into it at 0.35 g and 0.10 g (first and
    second row; measured in cases/hydrostatic_2d.toml, where g D / c0^2 is 1 %, as here)."""
    case = load_case_text(tank())
    model = derive(case)
    s = initial_state(case, model.bodies, model.hydrostatics)
    sol = Solver(model, s.pos, s.vel, s.kind, threads=1, rho=s.rho)
    sol.compute()
    fluid = sol.kind == FLUID
    y = sol.pos[1]
    inner = fluid & (y < DEPTH - 4 * DX) & (sol.pos[0] > 3 * DX) & (sol.pos[0] < WIDTH - 3 * DX)
    assert np.abs(sol.acc[1, inner]).max() < 0.05 * G, sol.acc[1, inner].min()
    floor_rows = inner & (y < 2 * DX)
    assert floor_rows.sum() > 20
    assert np.abs(sol.acc[1, floor_rows]).max() < 0.05 * G


def run_tank(tmp_path, pressure: str):
    (tmp_path / f"{pressure}.toml").write_text(tank(pressure=pressure))
    out = tmp_path / pressure
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", f"{pressure}.toml", "-o",
                           str(out), "--threads", "1", "-q"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    return read_vtkhdf(out / "particles.vtkhdf")


def test_tank_started_hydrostatic_stays_at_rest(tmp_path):
    """Started hydrostatic, the water stays at rest: its first frame holds p = rho0 g d0,
    and at t = 0.25 and 0.5 s the mean pressure of the lower half is within 2 % of
    rho0 g D of rho0 g (D - y) (measured: 0.16 %), the largest speed below 1 % of sqrt(g D)
    (0.75 %). Started at rho0 on the lattice it falls onto the floor: its pressure swings
    by tens of percent (measured 69 %)."""
    errors, speeds = {}, {}
    for pressure in ("hydrostatic", "none"):
        r = run_tank(tmp_path, pressure)
        pts, f = r.frame(0)
        fluid = f["kind"] == FLUID
        if pressure == "hydrostatic":
            ep = derive(load_case_text(tank())).eos_params
            p = ep.stiffness * ((f["density"][fluid] / RHO0) ** 7 - 1.0)
            np.testing.assert_allclose(f["pressure"][fluid], p, rtol=1e-9, atol=1e-9)
            assert f["pressure"][fluid].max() == pytest.approx(RHO0 * G * (DEPTH - DX / 2))
        errors[pressure] = speeds[pressure] = 0.0
        for k in range(1, r.n_frames):
            pts, f = r.frame(k)
            y = pts[fluid, 1]
            low = y < DEPTH / 2
            err = (f["pressure"][fluid] - RHO0 * G * (DEPTH - y))[low].mean() / (RHO0 * G * DEPTH)
            errors[pressure] = max(errors[pressure], abs(float(err)))
            speeds[pressure] = max(speeds[pressure], float(
                np.linalg.norm(f["velocity"][fluid], axis=1).max() / math.sqrt(G * DEPTH)))
    assert errors["hydrostatic"] < 0.02, errors
    assert speeds["hydrostatic"] < 0.01, speeds
    assert errors["none"] > 0.1, errors
