"""cases/dam_break_obstacle_3d.toml (the SPHERIC benchmark 2 set-up, Kleefsman et al.
2005): the obstacle read from its STL file is the box of the paper, filled with boundary
particles, and the surge that hits it does not get through its particles.

A penetration of a wall of boundary particles is a fluid particle deeper inside the solid
than dx/2, the centres of the wall's outer layer (the lattice puts them half a spacing in
from the surface): closer to the surface than that, the particles' volumes overlap, as
any two neighbours' do. Measured: fluid particles reach 0.002 m (dx = 0.025 m) and
0.009 m (dx = 0.05 m) inside the box's faces, a tenth to a fifth of a spacing."""
from __future__ import annotations

import numpy as np
import pytest

from sphcli.case import load_case
from sphcli.data import cases_dir
from sphcli.geometry.fill import block_contains
from sphcli.io.rundir import Run
from sphcli.simulation import run_case

CASE = "dam_break_obstacle_3d.toml"
BOX = (np.array([2.3955, 0.2985, 0.0]), np.array([2.5565, 0.7015, 0.161]))  # m


def test_the_obstacle_is_the_papers_box():
    c = load_case(cases_dir() / CASE)
    obstacle = c.blocks[1]
    rng = np.random.default_rng(3)
    lo, hi = BOX
    x = rng.uniform(lo - 0.05, hi + 0.05, size=(20000, 3))
    inside_box = np.all((x > lo) & (x < hi), axis=1)
    near_face = np.any(np.minimum(np.abs(x - lo), np.abs(x - hi)) < 1e-9, axis=1)
    got = block_contains(obstacle, 3, x.T)
    assert np.array_equal(got[~near_face], inside_box[~near_face])


def test_the_surge_hits_the_obstacle_and_stays_out_of_it(tmp_path):
    """dx = 0.05 m (5 400 fluid particles), to t = 0.8 s: the front passes the obstacle
    (x > 2.6 m by then: the surge reaches it at about 0.45 s) and no fluid particle is
    more than dx/2 inside the box in any frame."""
    c = load_case(cases_dir() / CASE, ("particles.dx=0.05", "time.end=0.8",
                                       "output.every=0.05"))
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    run = Run(tmp_path / "run")
    lo, hi = BOX
    inside = 0
    for k in range(run.n_frames):
        f = run.frame(k)
        x = f.points[np.asarray(f.fields["kind"]) == 0]
        depth = np.minimum(x - lo, hi - x).min(axis=1)  # > 0 inside the box
        inside += int((depth > 0.5 * 0.05).sum())
    assert inside == 0
    last = run.frame(run.n_frames - 1)
    fluid = last.points[np.asarray(last.fields["kind"]) == 0]
    assert fluid[:, 0].max() > 2.6
    assert run.times[-1] == pytest.approx(0.8)
