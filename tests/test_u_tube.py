"""The U-tube manometer (cases/u_tube_2d.toml): a non-convex container of boundary particles
(a polygon less the channel), water released with one leg's level 2 a above the other's.

Linear theory for a tube of uniform section: the level difference oscillates with
T = 2 pi sqrt(L / (2 g)), L the length of the liquid column along the tube's centre line
(0.37 + 0.5 + 0.33 = 1.2 m here: T = 1.554 s). The walls are no-slip boundary particles and
the model carries artificial viscosity, so the oscillation is damped (damping ratio
0.15-0.23): the period theory gives is the undamped one, 2 pi / sqrt(omega^2 + gamma^2) of a
damped sine exp(-gamma t) (A cos omega t + B sin omega t) fitted to the level difference.
Bound: within 3 % (the issue's), which leaves room for the corners (the centre line is
the column's length only where the section is uniform; the corners are w / L = 8 % of it).

Penetrations: no fluid particle may enter the wall's region (the block's polygon less the
channel) in any frame; the walls are non-convex, so the collision planes' counter does not
apply, and the region's own inside test counts them.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sphcli.case import load_case
from sphcli.data import cases_dir
from sphcli.geometry.fill import block_contains
from sphcli.io.rundir import Run
from sphcli.simulation import run_case
from sphcli.validation import standing_wave as sw

CASE = "u_tube_2d.toml"
G = 9.81
L_COLUMN = (0.42 - 0.05) + 0.5 + (0.38 - 0.05)  # m, along the centre line
T_LINEAR = 2.0 * math.pi * math.sqrt(L_COLUMN / (2.0 * G))


def level_difference(run_dir) -> tuple[np.ndarray, np.ndarray]:
    from sphcli.analysis import read_csv_columns

    c = read_csv_columns(run_dir / "probes.csv")
    return c["time"], c["left.height"] - c["right.height"]


def periods(t, s, after: float = 0.3) -> tuple[float, float, float]:
    """(damped period, undamped period, damping ratio) of a damped sine fitted to s after
    `after` seconds (the start's acoustic transient)."""
    m = t > after
    f = sw.damped_sine_fit(t[m], s[m], 2.0 * math.pi / T_LINEAR)
    w0 = math.hypot(f.omega, f.gamma)
    return 2.0 * math.pi / f.omega, 2.0 * math.pi / w0, f.gamma / w0


def penetrations(run_dir, case) -> int:
    """Fluid particles inside the tube's wall region, summed over the frames."""
    wall = next(b for b in case.blocks if b.kind == "boundary")
    run = Run(run_dir)
    n = 0
    for k in range(run.n_frames):
        f = run.frame(k)
        fluid = np.asarray(f.fields["kind"]) == 0
        n += int(block_contains(wall, 2, f.points[fluid, :2]).sum())
    return n


def test_the_theory_and_the_case_agree_on_the_column():
    c = load_case(cases_dir() / CASE)
    assert T_LINEAR == pytest.approx(1.5539, abs=1e-4)
    # the water's block: legs 0.1 m wide, levels 0.42 and 0.38 m, a bottom 0.1 m high
    water = next(b for b in c.blocks if b.kind == "fluid")
    v = np.asarray(water.vertices)
    assert v[:, 1].max() == pytest.approx(0.42) and sorted(set(v[:, 1]))[-2] == pytest.approx(0.38)


def _run(tmp_path, dx: float):
    c = load_case(cases_dir() / CASE, (f"particles.dx={dx!r}", "output.formats=[\"vtkhdf\"]"))
    run_case(c, tmp_path / "run", threads=2, overwrite=True)
    return c, tmp_path / "run"


def test_coarse_u_tube_period_and_no_penetration(tmp_path):
    """dx = 0.01 m (10 particles across a leg, 2 340 particles), two periods."""
    c, run_dir = _run(tmp_path, 0.01)
    t, s = level_difference(run_dir)
    assert s[0] == pytest.approx(0.04, abs=0.003)  # the gauges read the start's 2 a
    damped, undamped, zeta = periods(t, s)
    assert abs(undamped / T_LINEAR - 1.0) < 0.03, (damped, undamped, zeta)
    assert 0.05 < zeta < 0.3  # an oscillation, damped by the no-slip walls
    assert penetrations(run_dir, c) == 0


@pytest.mark.slow
def test_u_tube_period_at_the_shipped_resolution(tmp_path):
    """dx = 0.005 m, as shipped (20 across a leg): the damped and the undamped period both
    within 3 % of theory, and no penetration."""
    c, run_dir = _run(tmp_path, 0.005)
    t, s = level_difference(run_dir)
    damped, undamped, zeta = periods(t, s)
    assert abs(undamped / T_LINEAR - 1.0) < 0.03, (damped, undamped, zeta)
    assert abs(damped / T_LINEAR - 1.0) < 0.03, (damped, undamped, zeta)
    assert penetrations(run_dir, c) == 0
