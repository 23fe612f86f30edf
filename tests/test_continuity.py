"""Continuity density (particles.density = "continuity"): d rho_i/dt = sum_j m_j v_ij . grad W_ij
integrated from rho0, checked against the compression it must follow.

A column of fluid between two walls of boundary particles, periodic along x, no gravity: the
upper wall moves down at V from t = 0 and compresses the column uniformly (slowly: V / c0 =
0.005, so the sound waves of the impulsive start are small). Mass conservation fixes the
density the fluid must have: rho / rho0 = L0 / L, with L the height the fluid particles
occupy (measured from their positions, independently of the density field). The continuity
form integrates d rho/dt = -rho div v, so it must follow that ratio; a summation would too,
but here the density is state that only the rate equation changes.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sphcli.io import read_vtkhdf
from timeouts import scaled

DX = 0.01
V = 0.1      # m/s, the upper wall's speed (down)
C0 = 20.0    # m/s: V / c0 = 0.005
END = 0.2    # s: the wall moves 0.02 m, 10 % of the column
WIDTH = 0.1  # m, 10 particles along x
N_FLUID = 10 * 20

# H = 3 dx: at the default 2 dx the lattice-calibrated mass is 3.6 % below rho0 dx^2 (it is
# 0.5 % at 3 dx), and sum_j m v_ij . grad W_ij carries that factor into the rate (measured:
# the density then lags the compression by 5 % of the change).
CASE = f"""
[domain]
dimension = 2
lower = [0.0, -0.03]
upper = [{WIDTH}, 0.23]
periodic = [true, false]

[particles]
dx = {DX}
h_over_dx = 3.0
density = "continuity"

[fluid]
c0 = {C0}

[forces]
gravity = [0.0, 0.0]

[time]
end = {END}

[output]
every = 0.025
formats = ["vtkhdf"]

[[blocks]]           # the fluid, 20 layers
lower = [0.0, 0.0]
upper = [{WIDTH}, 0.2]

[[blocks]]           # the floor: three layers, H thick
kind = "boundary"
lower = [0.0, -0.03]
upper = [{WIDTH}, 0.0]

[[blocks]]           # the piston
kind = "boundary"
velocity = [0.0, {-V}]
lower = [0.0, 0.2]
upper = [{WIDTH}, 0.23]
"""


@pytest.fixture(scope="module")
def compressed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("continuity")
    (folder / "piston.toml").write_text(CASE)
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", "piston.toml", "-o", "run",
                           "--threads", "1", "-q"], cwd=folder, capture_output=True, text=True,
                          timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    return read_vtkhdf(folder / "run" / "particles.vtkhdf")


def _fluid(run, k):
    pts, fields = run.frame(k)
    fluid = fields["kind"] == 0
    return pts[fluid], fields["density"][fluid], fields["velocity"][fluid]


def test_density_follows_the_compression(compressed):
    run = compressed
    pts0, rho0, _ = _fluid(run, 0)
    assert rho0.size == N_FLUID and np.all(rho0 == 1000.0)
    extent0 = np.ptp(pts0[:, 1])
    for k in range(1, run.n_frames):
        pts, rho, _ = _fluid(run, k)
        # The fluid's own height (its lattice spans extent + one spacing, in proportion).
        ratio = extent0 / np.ptp(pts[:, 1])
        mean = rho.mean() / 1000.0
        # Tolerance V / c0: the impulsive start sends a sound wave of relative amplitude
        # V / c0 through the column, which moves the end layers the height is measured from.
        assert mean == pytest.approx(ratio, abs=V / C0), (run.times[k], mean, ratio)
    # The compression did happen, and the density rose with it: by about the wall's sweep.
    assert ratio - 1.0 > 0.08 and mean - 1.0 > 0.08


def test_compression_is_uniform(compressed):
    """The column is compressed as a whole: density deviations are the sound wave's, of
    amplitude V / c0 (twice that where it reflects), not a pile-up at the piston."""
    run = compressed
    for k in range(1, run.n_frames):
        _, rho, _ = _fluid(run, k)
        assert np.ptp(rho) / rho.mean() < 4 * V / C0, run.times[k]


def test_momentum_across_the_channel_stays_zero(compressed):
    """Along the periodic x axis nothing pushes: the pair terms cancel in pairs, so the
    fluid's x momentum stays zero to round-off; along y the column moves with the piston."""
    run = compressed
    for k in range(run.n_frames):
        _, _, vel = _fluid(run, k)
        assert abs(vel[:, 0].sum()) < 1e-10 * N_FLUID * V, run.times[k]
    # Uniform compression against the fixed floor moves the fluid's centre of mass down by
    # V t / 2. The sound wave's velocities are of order V themselves, but its displacements
    # only of order V L / c0 (one crossing time), which sets the tolerance.
    pts0, _, _ = _fluid(run, 0)
    for k in range(1, run.n_frames):
        pts, _, _ = _fluid(run, k)
        drop = pts0[:, 1].mean() - pts[:, 1].mean()
        assert drop == pytest.approx(0.5 * V * run.times[k], abs=V * 0.2 / C0), run.times[k]


# --- the density floor under clamped pressure ------------------------------------------------
PULL = """
[domain]
dimension = 2
lower = [-0.5, -0.5]
upper = [0.5, 0.5]

[particles]
dx = 0.02
h_over_dx = 3.0
density = "continuity"

[fluid]
c0 = 20.0
clamp_negative_pressure = {clamp}

[forces]
gravity = [0.0, 0.0]

[container]
enabled = false

[time]
end = 0.02

[output]
every = 0.01
formats = ["vtkhdf"]

[[blocks]]
lower = [-0.2, -0.1]
upper = [0.0, 0.1]
velocity = [-1.0, 0.0]

[[blocks]]
lower = [0.0, -0.1]
upper = [0.2, 0.1]
velocity = [1.0, 0.0]
"""


@pytest.mark.parametrize("clamp", [True, False])
def test_density_stops_at_rho0_where_negative_pressure_is_clamped(tmp_path, clamp):
    """Two blocks pulled apart at 2 m/s (a fragment stretching): along the seam the pairs
    separate and continuity integrates the density down. With negative pressure clamped
    nothing can hold the liquid in tension, and the density stops at rho0 (integrate.
    kick_density); without the clamp the seam goes into tension, below rho0."""
    from sphcli.case.load import load_case_text
    from sphcli.io.rundir import Run
    from sphcli.simulation import run_case

    case = load_case_text(PULL.format(clamp="true" if clamp else "false"), file="pull.toml")
    run_case(case, tmp_path / "run", threads=1, overwrite=True)
    rho = np.asarray(Run(tmp_path / "run").frame(-1).fields["density"])
    if clamp:
        assert rho.min() >= 1000.0
    else:
        assert rho.min() < 1000.0 * (1 - 1e-3)
