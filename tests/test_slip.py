"""Free-slip and no-slip walls of boundary particles ([[bodies]] slip, with
boundary_layers > 0).

A layer of fluid 0.1 m deep slides at U along a floor of three layers of boundary particles
(an obstacle body), periodic along x, under gravity, with a laminar viscosity nu (and
Monaghan's default term). No slip is Stokes' first problem: the wall at rest brakes the
layer through a boundary layer of thickness ~ sqrt(nu t), and the layer's mean speed falls
by about 2 sqrt(nu t / pi) / depth (16 % here at t = 0.2 s). Free slip exerts no shear:
the layer keeps its speed, while the pressure still holds it on the floor.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sphcli.case import load_case_text
from sphcli.case.load import CaseError
from sphcli.io import read_vtkhdf
from timeouts import scaled

U = 0.5       # m/s, the layer's speed along the wall
NU = 1e-3     # m^2/s
DEPTH = 0.1   # m
END = 0.2     # s
L = 0.2       # m, the periodic length

CASE = f"""
[domain]
dimension = 2
lower = [0.0, -0.03]
upper = [{L}, 0.2]
periodic = [true, false]

[particles]
dx = 0.01

[fluid]
c0 = 20.0

[viscosity.laminar]
nu = {NU}

[time]
end = {END}

[output]
every = 0.1
formats = ["vtkhdf"]

[[blocks]]
lower = [0.0, 0.0]
upper = [{L}, {DEPTH}]
velocity = [{U}, 0.0]

[[bodies]]
name = "floor"
role = "obstacle"
lower = [0.0, -0.03]
upper = [{L}, 0.0]
boundary_layers = 3
"""


def run(tmp_path, slip):
    text = CASE + (f'slip = "{slip}"\n' if slip else "")
    (tmp_path / "layer.toml").write_text(text)
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", "layer.toml", "-o", "run",
                           "--threads", "1", "-q"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    r = read_vtkhdf(tmp_path / "run" / "particles.vtkhdf")
    pts, f = r.frame(r.n_frames - 1)
    fluid = f["kind"] == 0
    return pts[fluid], f["velocity"][fluid]


@pytest.fixture(scope="module")
def layers(tmp_path_factory):
    return {slip: run(tmp_path_factory.mktemp(slip), slip) for slip in ("free", "no")}


def test_free_slip_keeps_the_tangential_speed(layers):
    pts, vel = layers["free"]
    # No shear: the layer's mean speed along the wall is kept to the start-up waves'
    # order (U / c0 = 2.5 %, of which a fraction goes into the mean), here 0.5 %.
    assert vel[:, 0].mean() == pytest.approx(U, rel=0.005)
    # and the fluid next to the wall moves like the rest of it: no boundary layer (no slip
    # brakes these rows by tens of percent). Its two rows, sliding over the wall's lattice,
    # rearrange near t = 0.12 s, and the outcome moves their mean speed by up to the
    # start-up waves' order, U / c0 = 2.5 %: measured +0.3 % (c0 = 20 m/s), +1.5 % and
    # +0.6 % (c0 = 19.9 and 20.1 m/s) with walls showing the density of their pressure;
    # +2.2 %, +1.5 %, -1.1 % with walls showing rho0 (sphcli/physics/terms/walls.py).
    near = pts[:, 1] < 0.02
    assert vel[near, 0].mean() == pytest.approx(U, rel=0.025)


def test_no_slip_brakes_the_layer(layers):
    pts, vel = layers["no"]
    # Stokes' first problem: the mean speed falls by 2 sqrt(nu t / pi) / depth = 16 %
    # (the artificial viscosity adds to nu near the wall, the discrete wall sits within
    # dx/2 of y = 0): within a third of it.
    loss = 1.0 - vel[:, 0].mean() / U
    stokes = 2.0 * np.sqrt(NU * END / np.pi) / DEPTH
    assert loss == pytest.approx(stokes, rel=0.35)
    near = pts[:, 1] < 0.02
    assert vel[near, 0].mean() < 0.7 * U


def test_no_slip_is_the_default():
    """slip defaults to "no", which keeps the ghost velocity of before (a run with no-slip
    body layers was compared bit for bit with the code before the option)."""
    case = load_case_text(CASE)
    assert case.bodies[0].slip == "no"
    from sphcli.bodies import resolve_bodies

    assert resolve_bodies(case, (True, False))[-1].slip == "no"


def test_the_wall_holds_the_fluid_either_way(layers):
    """The pressure still holds the layer on the floor, and its normal motion is damped:
    no particle below the wall's face, vertical speeds those of the start-up waves."""
    rms = {}
    for slip in ("free", "no"):
        pts, vel = layers[slip]
        assert pts[:, 1].min() > 0.0, slip
        rms[slip] = float(np.sqrt((vel[:, 1] ** 2).mean()))
    # the start-up waves: the layer settles under gravity from a uniform pressure, with
    # speeds of order g depth / c0 = 0.05 m/s (measured rms: 0.057 free, 0.047 no slip),
    # and the free-slip wall damps them about as the no-slip one does
    assert max(rms.values()) < 2 * 9.81 * DEPTH / 20.0, rms
    assert rms["free"] < 1.5 * rms["no"], rms


def test_free_slip_needs_boundary_layers():
    text = CASE.replace("boundary_layers = 3", "boundary_layers = 0") + 'slip = "free"\n'
    with pytest.raises(CaseError) as e:
        load_case_text(text, file="layer.toml")
    n = text.splitlines().index('slip = "free"') + 1
    assert str(e.value).startswith(f"layer.toml:{n}: bodies.0.slip: free slip ")
    with pytest.raises(CaseError, match=r"bodies\.0\.slip.*allowed: free, no"):
        load_case_text(CASE + 'slip = "partial"\n')


# ---- the wall normals ------------------------------------------------------------------------
def normals_of(text):
    from sphcli.bodies import resolve_bodies, slip_normals
    from sphcli.state import initial_state

    case = load_case_text(text)
    per = tuple(case.domain.periodic or (False,) * case.domain.dimension)
    bodies = resolve_bodies(case, per)
    s = initial_state(case, bodies)
    n = slip_normals(bodies, s.pos, s.body_of, case.domain.lower, case.domain.upper, per,
                     case.particles.dx)
    return s, n


def test_normals_of_a_periodic_floor_point_up():
    """The obstacle's end faces lie on the periodic seam: no wall, never chosen, so every
    floor particle, those next to the seam too, takes the normal of its top or bottom face
    (the bottom layer lies nearer the bottom face; the ghost velocity is even in n, so the
    sign is immaterial)."""
    s, n = normals_of(CASE + 'slip = "free"\n')
    wall = s.body_of >= 0
    assert wall.sum() == 60
    assert np.all(n[0, wall] == 0.0) and np.all(np.abs(n[1, wall]) == 1.0)
    top = wall & (s.pos[1] > -0.01)
    assert np.all(n[1, top] == 1.0)
    assert np.all(n[:, ~wall] == 0.0)


def test_normals_of_a_container_and_an_obstacle():
    text = """
[domain]
dimension = 2
lower = [-0.1, -0.1]
upper = [1.1, 1.1]

[particles]
dx = 0.05

[time]
end = 0.1

[container]
enabled = false

[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]

[[bodies]]
name = "tank"
lower = [0.0, 0.0]
upper = [1.0, 1.0]
boundary_layers = 2
slip = "free"

[[bodies]]
name = "rock"
role = "obstacle"
lower = [0.4, 0.6]
upper = [0.6, 0.8]
boundary_layers = 1
slip = "free"
"""
    s, n = normals_of(text)
    x, y = s.pos
    tank = s.body_of == 0
    # below the floor (not beyond a side wall): up; beside the left wall: right; in the
    # corner the face the particle lies deeper behind
    floor = tank & (y < 0) & (x > 0) & (x < 1)
    left = tank & (x < 0) & (y > 0) & (y < 1)
    assert floor.any() and left.any()
    assert np.all(n[:, floor] == np.array([[0.0], [1.0]]))
    assert np.all(n[:, left] == np.array([[1.0], [0.0]]))
    corner = tank & (x < 0) & (y < 0)
    deeper_below = corner & (-y > -x)
    assert np.all(n[:, deeper_below] == np.array([[0.0], [1.0]]))
    # the obstacle's particles point out of it, through the face nearest to them
    rock = s.body_of == 1
    top = rock & (y > 0.75) & (x > 0.45) & (x < 0.55)  # not the corners (ties)
    assert top.any() and np.all(n[:, top] == np.array([[0.0], [1.0]]))
    assert np.allclose(np.linalg.norm(n[:, tank | rock], axis=0), 1.0)


def test_normals_turn_with_the_body():
    from sphcli.bodies import place_normals
    from sphcli.bodies.geometry import rotation_matrix

    nref = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # by particle id; id 2 no slip
    body_of = np.array([0, 0, -1])
    ids = np.array([2, 0, 1])  # slot -> particle
    R = rotation_matrix(2, 0.5)
    out = np.full((2, 3), np.nan)
    place_normals(out, ids, body_of, nref, R[None])
    np.testing.assert_allclose(out[:, 1], R @ nref[:, 0])
    np.testing.assert_allclose(out[:, 2], R @ nref[:, 1])
    assert np.all(out[:, 0] == 0.0)
