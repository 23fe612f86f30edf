"""Particle shifting (shifting.enabled; Skillen et al. 2013): x <- x - A h |v| dt grad C.

Physical expectations:
- shifting moves particles from crowded to sparse places, so it relaxes the disorder of a
  jittered lattice: the spread of nearest-neighbour distances falls, well below the same
  run's without shifting (where only the pressure noise of the jitter rearranges them);
- on a perfect lattice grad C vanishes by symmetry: a lattice carried at a uniform velocity
  stays a perfect lattice, translated rigidly;
- it never creates or loses particles, and in a tank with walls of boundary particles it does
  not push the fluid into the walls.
The periodic box has no walls and no gravity: every particle is an interior one.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sphcli.io import read_vtkhdf
from timeouts import scaled

DX = 0.01
L = 0.2                 # periodic box side: 20 x 20 particles
U = (1.0, 0.5)          # m/s, the uniform velocity the lattice is carried at
N = 400

PERIODIC = f"""
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [{L}, {L}]
periodic = [true, true]

[particles]
dx = {DX}
jitter = 0.2
seed = 3

[fluid]
c0 = 20.0

[forces]
gravity = [0.0, 0.0]

[time]
end = 0.1

[output]
every = 0.025
formats = ["vtkhdf"]

[[blocks]]
lower = [0.0, 0.0]
upper = [{L}, {L}]
velocity = [{U[0]}, {U[1]}]
"""

# A closed tank full of liquid (the use shifting is for: no free surface), walls of three
# layers of boundary particles, stirred by one Taylor-Green cell: the box [lambda/4,
# 3 lambda/4]^2 of wavelength lambda = 0.2 m has no normal flow on its walls.
WALL_LO, WALL_HI = 0.05, 0.15
TANK = f"""
[domain]
dimension = 2
lower = [0.035, 0.035]
upper = [0.165, 0.165]

[particles]
dx = 0.005
jitter = 0.2

[fluid]
c0 = 20.0

[forces]
gravity = [0.0, 0.0]

[shifting]
enabled = true

[time]
end = 0.2

[output]
every = 0.02
formats = ["vtkhdf"]

[[blocks]]
lower = [{WALL_LO}, {WALL_LO}]
upper = [{WALL_HI}, {WALL_HI}]
velocity_field = "taylor_green"
amplitude = 1.0
wavelength = 0.2

[[blocks]]
kind = "boundary"
lower = [0.035, 0.035]
upper = [0.165, {WALL_LO}]

[[blocks]]
kind = "boundary"
lower = [0.035, {WALL_HI}]
upper = [0.165, 0.165]

[[blocks]]
kind = "boundary"
lower = [0.035, {WALL_LO}]
upper = [{WALL_LO}, {WALL_HI}]

[[blocks]]
kind = "boundary"
lower = [{WALL_HI}, {WALL_LO}]
upper = [0.165, {WALL_HI}]
"""


def _run(folder, name, case, *sets):
    (folder / f"{name}.toml").write_text(case)
    args = [a for s in sets for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", f"{name}.toml", "-o", name,
                           "--threads", "1", "-q", *args], cwd=folder, capture_output=True,
                          text=True, timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    return read_vtkhdf(folder / name / "particles.vtkhdf")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shifting")
    return {
        "shifted": _run(folder, "shifted", PERIODIC, "shifting.enabled=true"),
        "unshifted": _run(folder, "unshifted", PERIODIC, "shifting.enabled=false"),
        "lattice": _run(folder, "lattice", PERIODIC, "shifting.enabled=true",
                        "particles.jitter=0.0"),
    }


def nearest_distances(pts: np.ndarray) -> np.ndarray:
    """Each particle's distance to its nearest neighbour in the periodic box (brute force)."""
    d = pts[:, None, :2] - pts[None, :, :2]
    d -= L * np.round(d / L)
    r = np.sqrt((d**2).sum(-1))
    np.fill_diagonal(r, np.inf)
    return r.min(axis=1)


def spread(run, k) -> float:
    """Standard deviation of the nearest-neighbour distances, in units of dx (0 on a lattice;
    0.095 for the jitter of 0.2 dx used here)."""
    return nearest_distances(run.frame(k)[0]).std() / DX


def test_shifting_relaxes_a_jittered_lattice(runs):
    shifted, unshifted = runs["shifted"], runs["unshifted"]
    last = shifted.n_frames - 1
    assert spread(shifted, 0) == spread(unshifted, 0) > 0.05  # the same jittered start
    # Over 0.1 s the shift can carry a particle A h |v| t ~ 0.25 dx per unit h |grad C|:
    # the size of the jitter itself, enough to remove most of it. Without shifting, the
    # jitter's pressure noise evens the particles out only a little.
    assert spread(shifted, last) < 0.5 * spread(shifted, 0)
    assert spread(shifted, last) < 0.75 * spread(unshifted, last)
    # The closest pairs (the jitter's clumps) are pulled apart.
    closest = [nearest_distances(shifted.frame(k)[0]).min() for k in (0, last)]
    assert closest[1] > closest[0] + 0.1 * DX


def test_a_perfect_lattice_is_carried_rigidly(runs):
    run = runs["lattice"]
    pts0, fields0 = run.frame(0)
    assert spread(run, 0) == pytest.approx(0.0, abs=1e-9)
    for k in range(1, run.n_frames):
        pts, fields = run.frame(k)
        d = pts[:, :2] - (pts0[:, :2] + np.array(U) * run.times[k])
        d -= L * np.round(d / L)  # periodic wrap
        # grad C = 0 by symmetry: no shift beyond round-off (t / dt ~ 400 drift steps).
        assert np.abs(d).max() < 1e-9 * DX, run.times[k]
        np.testing.assert_allclose(fields["velocity"][:, :2], np.broadcast_to(U, (N, 2)),
                                   rtol=0, atol=1e-9)


def test_shifting_keeps_every_particle(runs):
    for name in ("shifted", "lattice"):
        run = runs[name]
        for k in range(run.n_frames):
            pts, fields = run.frame(k)
            assert pts.shape == (N, 3) and np.isfinite(pts).all(), (name, k)
            assert np.array_equal(fields["id"], np.arange(N))
            assert np.all((pts[:, :2] >= 0.0) & (pts[:, :2] < L)), (name, k)  # wrapped


def test_shifting_does_not_push_fluid_into_walls(tmp_path):
    """Next to a wall the concentration gradient points away from it (fewer fluid
    neighbours on the wall side), so -grad C pushes wall-side particles towards it; the wall
    particles' density and pressure must keep them out. Every fluid particle stays on the
    fluid side of the wall faces (the boundary particles sit dx / 2 and more beyond them), and
    the flow stays a decaying vortex. (Measured: without shifting the jittered fluid's
    pressure noise pushes particles 0.19 dx past a face; with it they stay 0.28 dx inside.)"""
    run = _run(tmp_path, "tank", TANK)
    pts0, fields0 = run.frame(0)
    fluid = fields0["kind"] == 0
    n_fluid = int(fluid.sum())
    assert n_fluid == 20 * 20
    for k in range(run.n_frames):
        pts, fields = run.frame(k)
        assert pts.shape[0] == pts0.shape[0]
        assert np.array_equal(fields["kind"], fields0["kind"])
        inside = pts[fluid, :2]
        assert np.all((inside > WALL_LO) & (inside < WALL_HI)), run.times[k]
        # No pressure spike from particles forced together: the speed stays at most the
        # vortex's initial amplitude plus the jitter's noise.
        assert np.abs(fields["velocity"][fluid]).max() < 2.0, run.times[k]
