"""Rigid bodies (spec section 7): polytope geometry, prescribed motions, the collision
response against moving faces, free bodies coupled to the fluid, and the shipped
sloshing / floating cases."""
from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphcli.bodies import geometry, resolve_bodies
from sphcli.bodies.collide import collide_body
from sphcli.bodies.motion import MOTIONS, MotionSpec, Schedule
from sphcli.case import CaseError, load_case, load_case_text
from sphcli.io import read_vtkhdf
from sphcli.model import derive
from sphcli.solver import Solver
from sphcli.state import initial_state
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]


def run(case, out: Path, *sets: str, threads: int = 1) -> Path:
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out), "--threads",
           str(threads), "-q"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(900))
    assert proc.returncode == 0, proc.stderr
    return out


def diagnostics(run_dir: Path) -> dict[str, np.ndarray]:
    with open(run_dir / "diagnostics.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def body_rows(run_dir: Path, name: str) -> list[dict]:
    with open(run_dir / "bodies.csv") as fh:
        return [r for r in csv.DictReader(fh) if r["body"] == name]


# ---- geometry ------------------------------------------------------------------------------
def test_box_2d_planes_and_moments():
    p = geometry.box([1.0, 2.0], [4.0, 3.0])
    assert p.measure == pytest.approx(3.0)
    np.testing.assert_allclose(p.centroid, [2.5, 2.5])
    # polar moment of a rectangle about its centre: A (a^2 + b^2) / 12
    assert p.inertia[0, 0] == pytest.approx(3.0 * (9.0 + 1.0) / 12.0)
    inside = np.array([2.5, 2.5])
    assert np.all(p.planes[:, :2] @ inside - p.planes[:, 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(p.planes[:, :2], axis=1), 1.0)


def test_polyhedron_cube_and_hull():
    cube = geometry.box([0, 0, 0], [2.0, 1.0, 1.0])
    assert len(cube.planes) == 6 and len(cube.faces) == 6
    assert cube.measure == pytest.approx(2.0)
    np.testing.assert_allclose(cube.centroid, [1.0, 0.5, 0.5])
    # I_xx = M (b^2 + c^2) / 12 with M = volume (unit density)
    np.testing.assert_allclose(cube.inertia, np.diag([2 * 2 / 12, 2 * 5 / 12, 2 * 5 / 12]),
                               atol=1e-12)
    tet = geometry.polyhedron([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert tet.measure == pytest.approx(1 / 6)
    np.testing.assert_allclose(tet.centroid, [0.25] * 3)
    with pytest.raises(geometry.GeometryError, match="inside the hull"):
        geometry.polyhedron([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.1, 0.1, 0.1]])


def test_polygon_rejects_non_convex_and_accepts_either_sense():
    tri = [[0, 0], [1, 0], [0, 1]]
    a = geometry.polygon(tri)
    b = geometry.polygon(tri[::-1])
    assert a.measure == pytest.approx(0.5) == b.measure
    # triangle's polar moment about its centroid: 1/6 - A |c|^2 = 1/18
    assert a.inertia[0, 0] == pytest.approx(1 / 18)
    with pytest.raises(geometry.GeometryError, match="not convex"):
        geometry.polygon([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]])


def test_planes_give_back_the_polygon():
    hexagon = [[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
    p = geometry.polygon(hexagon)
    q = geometry.from_planes(p.planes, 2)
    assert q.measure == pytest.approx(p.measure) == pytest.approx(1.5 * math.sqrt(3))


# ---- prescribed motion ---------------------------------------------------------------------
def _spec(kind, **kw):
    base = dict(dim=2, pivot=np.array([0.5, 0.25]), axis=np.array([0.0, 0.0, 1.0]))
    base.update(kw)
    return MotionSpec(kind, **base)


@pytest.mark.parametrize("spec", [
    _spec("rotation", omega=0.7, phase=0.1),
    _spec("oscillation", angle_amplitude=0.2, translation_amplitude=np.array([0.1, -0.05]),
          period=1.3, phase=0.4),
], ids=["rotation", "oscillation"])
def test_prescribed_velocity_is_the_pose_derivative(spec):
    f = MOTIONS[spec.kind].pose
    for t in (0.0, 0.37, 1.1):
        e = 1e-6
        a, b = f(spec, t - e), f(spec, t + e)
        p = f(spec, t)
        np.testing.assert_allclose(p.V, (b.X - a.X) / (2 * e), atol=1e-8)
        assert p.omega[2] == pytest.approx((b.angle - a.angle) / (2 * e), abs=1e-8)
        # the pose maps the pivot to X and is a rotation
        np.testing.assert_allclose(p.R @ p.R.T, np.eye(2), atol=1e-14)


def test_oscillation_starts_at_the_case_pose():
    spec = _spec("oscillation", angle_amplitude=0.3, period=2.0, phase=1.0)
    p = MOTIONS["oscillation"].pose(spec, 0.0)
    assert p.angle == 0.0 and np.allclose(p.X, spec.pivot)


def test_schedule_interpolates_exactly(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text("time,angle,x\n0,0,0\n1,0.5,0.2\n3,-0.5,0.2\n")
    s = Schedule.read(f, 2)
    spec = _spec("schedule", schedule=s)
    p = MOTIONS["schedule"].pose(spec, 0.5)
    assert p.angle == pytest.approx(0.25) and p.omega[2] == pytest.approx(0.5)
    np.testing.assert_allclose(p.X - spec.pivot, [0.1, 0.0])
    np.testing.assert_allclose(p.V, [0.2, 0.0])
    p = MOTIONS["schedule"].pose(spec, 2.0)
    assert p.angle == pytest.approx(0.0) and p.omega[2] == pytest.approx(-0.5)
    p = MOTIONS["schedule"].pose(spec, 5.0)  # held after the end
    assert p.angle == pytest.approx(-0.5) and p.omega[2] == 0.0


@pytest.mark.parametrize("row,what", [
    ("1,nan,0", "column angle: 'nan' is not finite (allowed: finite numbers)"),
    ("1,0.5,inf", "column x: 'inf' is not finite"),
    ("1,0.5,fast", "column x: 'fast' is not a number"),
])
def test_schedule_values_must_be_finite_numbers(tmp_path, row, what):
    f = tmp_path / "s.csv"
    f.write_text(f"time,angle,x\n0,0,0\n{row}\n")
    with pytest.raises(ValueError) as e:
        Schedule.read(f, 2)
    assert str(e.value).startswith(f"{f}:3: {what}")


def test_schedule_file_that_is_not_text_is_refused(tmp_path):
    f = tmp_path / "s.csv"
    f.write_bytes(b"time,angle\n0,0\n1,\xb0\n")
    with pytest.raises(ValueError, match=r"s\.csv:3: not UTF-8 text: byte 0xb0"):
        Schedule.read(f, 2)
    with pytest.raises(ValueError, match="not a regular file"):
        Schedule.read(Path("/dev/zero"), 2)


def test_non_finite_schedule_is_refused_at_load_with_the_key(tmp_path):
    (tmp_path / "s.csv").write_text("time,angle\n0,0\n1,nan\n")
    text = BASE + ('[[bodies]]\nname = "b"\nrole = "obstacle"\nlower = [0.4, 0.6]\n'
                   'upper = [0.6, 0.8]\n[bodies.motion]\nkind = "schedule"\nfile = "s.csv"\n')
    path = tmp_path / "case.toml"
    path.write_text(text)
    with pytest.raises(CaseError) as e:
        load_case(path)
    assert e.value.key == "bodies.0.motion.file"
    assert "s.csv:3: column angle: 'nan' is not finite" in str(e.value)


@pytest.mark.parametrize("inertia,what", [
    ([1, 0, 0, 0, 1, 0, 0, 0, 0], "positive definite"),
    ([1, 0, 0, 0, 1, 0, 0, 0, -1], "positive definite"),
    ([1, 0.5, 0, 0, 1, 0, 0, 0, 1], "symmetric"),
])
def test_3d_inertia_must_be_symmetric_positive_definite(inertia, what):
    from sphcli.bodies.motion import MotionError, _check_inertia

    with pytest.raises(MotionError) as e:
        _check_inertia(inertia, 3)
    assert e.value.key == "inertia" and what in str(e.value)
    _check_inertia([2, 0.1, 0, 0.1, 3, 0, 0, 0, 4], 3)  # a proper tensor passes


# ---- collision response ----------------------------------------------------------------------
def test_collision_against_a_moving_rotating_face():
    # floor y >= 0 of a container moving with V and spinning about X: a particle behind it
    # lands on it and its normal speed relative to the face point becomes -e times it.
    planes = np.array([[0.0, 1.0, 0.0]])
    X = np.array([0.0, 0.0, 0.0])
    V = np.array([0.3, 0.2])
    omega = np.array([0.0, 0.0, 0.5])
    pos = np.array([[0.4], [-0.01]])
    vel = np.array([[0.0], [-1.0]])
    kind = np.zeros(1, dtype=np.int8)
    e = 0.3
    bad, dv, dl = collide_body(pos, vel, kind, planes, True, e, X, V, omega)
    assert bad == 0 and pos[1, 0] == 0.0
    vb = V + omega[2] * np.array([-pos[1, 0], pos[0, 0] - X[0]])
    vn_before = -1.0 - vb[1]
    vn_after = vel[1, 0] - vb[1]
    assert vn_after == pytest.approx(-e * vn_before)
    assert vel[0, 0] == 0.0  # tangential velocity untouched
    # the velocity change and its moment about X, for the body's share of the impulse
    np.testing.assert_allclose(dv, [0.0, vel[1, 0] + 1.0, 0.0])
    np.testing.assert_allclose(dl, [0.0, 0.0, pos[0, 0] * (vel[1, 0] + 1.0)])


def test_corner_particle_and_obstacle():
    box = geometry.box([0.0, 0.0], [1.0, 1.0]).planes
    pos = np.array([[-0.02, 0.5], [-0.03, 0.52]])  # behind two faces; inside the box
    vel = np.array([[-1.0, 0.0], [-1.0, 0.0]])
    kind = np.zeros(2, dtype=np.int8)
    z = np.zeros(3)
    # particle 0 against the container (behind x = 0 and y = 0 faces)
    bad, _, _ = collide_body(pos, vel, kind, box, True, 0.0, z, np.zeros(2), z)
    assert bad == 0
    np.testing.assert_allclose(pos[:, 0], [0.0, 0.0])
    np.testing.assert_allclose(vel[:, 0], [0.0, 0.0])
    # particle 1 is inside the box seen as an obstacle: out through the nearest face (y = 1)
    pos = np.array([[0.5], [0.97]])
    vel = np.array([[0.0], [-0.5]])
    bad, _, _ = collide_body(pos, vel, np.zeros(1, dtype=np.int8), box, False, 0.0, z,
                             np.zeros(2), z)
    assert bad == 0
    np.testing.assert_allclose(pos[:, 0], [0.5, 1.0])
    assert vel[1, 0] == 0.0


# ---- case files ------------------------------------------------------------------------------
BASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
[particles]
dx = 0.05
[fluid]
c0 = 10.0
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
"""


@pytest.mark.parametrize("body,key,text", [
    ('name = "b"\nshape = "polygon"', "bodies.0.vertices", "missing"),
    # non-convex: a wall of boundary particles alone (tests/test_walls.py), which needs layers
    ('name = "b"\nshape = "polygon"\nvertices = [[0, 0], [1, 0], [0.5, 0.1], [1, 1], [0, 1]]',
     "bodies.0.boundary_layers", "non-convex polygon has no collision planes"),
    ('name = "container"\nlower = [0, 0]\nupper = [1, 1]', "bodies.0.name", "container"),
    ('name = "b"\nlower = [0, 0]\nupper = [1, 1]\nvertices = [[0, 0], [1, 0], [0, 1]]',
     "bodies.0.vertices", "not used"),
    ('name = "b"\nlower = [0, 0]\nupper = [1, 1]\n[bodies.motion]\nkind = "free"',
     "bodies.0.motion.density", "density or mass"),
    ('name = "b"\nlower = [0, 0]\nupper = [1, 1]\n[bodies.motion]\nkind = "schedule"\n'
     'file = "nope.csv"', "bodies.0.motion.file", "cannot read"),
    ('name = "b"\nlower = [0, 0]\nupper = [1, 1]\n[bodies.motion]\nkind = "spin"',
     "bodies.0.motion.kind", "allowed: expression, fixed, free, oscillation, rotation, schedule, translation"),
    # issue 11, defect 8: a free body's inertia must be one the dynamics can divide by
    ('name = "b"\nrole = "obstacle"\nlower = [0.4, 0.6]\nupper = [0.6, 0.8]\n'
     '[bodies.motion]\nkind = "free"\ndensity = 500.0\ninertia = [0.0]',
     "bodies.0.motion.inertia", "must be > 0, got 0 (allowed: > 0)"),
    ('name = "b"\nrole = "obstacle"\nlower = [0.4, 0.6]\nupper = [0.6, 0.8]\n'
     '[bodies.motion]\nkind = "free"\ndensity = 500.0\ninertia = [-1.0]',
     "bodies.0.motion.inertia", "must be > 0"),
    # a body wholly outside the domain, a fluid block wholly inside an obstacle
    ('name = "b"\nrole = "obstacle"\nlower = [2.0, 0.0]\nupper = [3.0, 1.0]',
     "bodies.0.lower", "wholly outside the domain"),
    ('name = "b"\nrole = "obstacle"\nshape = "polygon"\n'
     'vertices = [[0.9, 1.2], [1.2, 0.9], [1.2, 1.2]]',
     "bodies.0.vertices", "wholly outside the domain"),
    ('name = "b"\nrole = "obstacle"\nlower = [-0.1, -0.1]\nupper = [1.1, 0.6]',
     "blocks.0", "wholly inside the obstacle bodies.0"),
    ('name = "b"\nlower = [0.0, 0.6]\nupper = [1.0, 1.0]',
     "blocks.0", "wholly outside the container bodies.0"),
])
def test_bad_bodies_are_rejected_with_the_key(body, key, text):
    with pytest.raises(CaseError) as e:
        load_case_text(BASE + "[[bodies]]\n" + body + "\n", file="case.toml")
    assert key in str(e.value) and text in str(e.value)


def test_fluid_inside_an_obstacle_is_left_out_and_layers_are_built():
    case = load_case_text(BASE + """
[[bodies]]
name = "block"
role = "obstacle"
lower = [0.4, 0.2]
upper = [0.6, 0.8]
boundary_layers = 2
""")
    model = derive(case)
    s = initial_state(case, model.bodies)
    fluid = s.pos[:, s.kind == 0]
    inside = (fluid[0] > 0.4 - 0.025) & (fluid[0] < 0.6 + 0.025) & (fluid[1] > 0.2 - 0.025)
    assert not inside.any()
    assert s.removed["block"] == 4 * 6  # columns x = 0.425 .. 0.575, rows y = 0.225 .. 0.475
    layer = s.pos[:, s.body_of == 1]
    # two layers inside the block along its four faces: a 4 x 12 block of sites, all
    assert layer.shape[1] == 4 * 12
    assert np.all(s.kind[s.body_of == 1] == 1)


# ---- free bodies: exact momentum exchange ----------------------------------------------------
@pytest.mark.parametrize("layers", [0, 2], ids=["collisions", "boundary-particles"])
def test_free_body_momentum_balance(layers):
    # A box thrown into water, coupled by collisions alone or also through its boundary
    # particles: over every step the fluid's and the box's momentum change equals gravity's
    # impulse on both minus what the tank's walls received (its recorded impulses), to
    # round-off: every impulse and pair force is applied to both sides.
    case = load_case(REPO / "cases/floating_box_2d.toml",
                     ["particles.dx=0.03", "bodies.0.motion.velocity=[0.5, -1.5]",
                      f"bodies.0.boundary_layers={layers}"])
    model = derive(case)
    init = initial_state(case, model.bodies)
    s = Solver(model, init.pos, init.vel, init.kind, threads=1, body_of=init.body_of)
    B = s.bodies
    box = [b.name for b in B.specs].index("box")
    tank = [b.name for b in B.specs].index("container")
    M = B.specs[box].motion.mass
    m = model.mass

    def total():
        return m * s.vel[:, s.kind == 0].sum(axis=1) + M * B.poses[box].V

    p0 = total()
    n_fluid = int((s.kind == 0).sum())
    hit = 0.0
    for _ in range(300):
        s.step()
        hit += np.abs(B.impulse[box]).sum()
    expect = p0 + (n_fluid * m + M) * model.gravity * s.t - B.impulse[tank]
    scale = np.abs(B.impulse[tank]).sum() + (n_fluid * m + M) * 9.81 * s.t
    assert hit > 0  # the box was hit by the fluid
    np.testing.assert_allclose(total(), expect, atol=1e-10 * scale)


# ---- shipped cases ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def floating(tmp_path_factory):
    return run(REPO / "cases/floating_box_2d.toml", tmp_path_factory.mktemp("float") / "run",
               "particles.dx=0.02", "time.end=3.0", threads=2)


def submerged_fraction(run_dir: Path, t_from: float, dx: float) -> float:
    """Mean over frames t >= t_from of (water level - box bottom) / box height. The level
    is the median over dx-wide columns away from the box of the top fluid particle, plus
    dx/2 (the highest particle alone would follow the splashes)."""
    r = read_vtkhdf(run_dir / "particles.vtkhdf")
    rows = body_rows(run_dir, "box")
    out = []
    for k, t in enumerate(r.times):
        if t < t_from:
            continue
        pts, f = r.frame(k)
        fluid = f["kind"] == 0
        x, y = pts[fluid, 0], pts[fluid, 1]
        far = (x < 0.45) | (x > 1.05)
        col = np.floor(x[far] / dx).astype(int)
        tops = [y[far][col == c].max() for c in np.unique(col)]
        level = float(np.median(tops)) + 0.5 * dx
        bottom = float(rows[k]["y"]) - 0.15
        out.append((level - bottom) / 0.3)
    return float(np.mean(out))


def test_floating_box_half_submerged(floating):
    # Measured 0.509 at dx = 0.02 (0.522 at dx = 0.01); collisions alone (no boundary
    # layers) give 0.614. The bound: within 10 % of one half.
    frac = submerged_fraction(floating, 1.5, 0.02)
    assert abs(frac - 0.5) < 0.05
    d = diagnostics(floating)
    assert d["penetrations"].max() == 0


def test_dense_box_sinks_to_the_floor(tmp_path):
    out = run(REPO / "cases/floating_box_2d.toml", tmp_path / "run", "particles.dx=0.03",
              "time.end=1.5", "bodies.0.motion.density=2000")
    rows = body_rows(out, "box")
    bottom = np.array([float(r["y"]) for r in rows]) - 0.15
    assert bottom[-1] < 0.03 and bottom[-1] > -1e-9  # on the floor, not through it
    with h5py.File(out / "bodies.h5") as f:
        np.testing.assert_allclose(f["box/position"][:, 1] - 0.15, bottom)


def test_rotating_container_spins_fluid_up(tmp_path):
    case = tmp_path / "spin.toml"
    case.write_text("""
[domain]
dimension = 2
lower = [-0.45, -0.45]
upper = [1.45, 1.45]
[particles]
dx = 0.025
kernel = "cubic_spline"
h_over_dx = 2.6
[fluid]
c0 = 10.0
[viscosity.monaghan]
alpha = 0.0
[viscosity.laminar]
nu = 0.1
[forces]
gravity = [0.0, 0.0]
[container]
enabled = false
[[bodies]]
name = "drum"
lower = [0.0, 0.0]
upper = [1.0, 1.0]
boundary_layers = 3
[bodies.motion]
kind = "rotation"
omega = 1.0
[time]
end = 2.5
[output]
every = 0.5
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
""")
    out = run(case, tmp_path / "run")
    r = read_vtkhdf(out / "particles.vtkhdf")
    errs = []
    for k in range(r.n_frames):
        pts, f = r.frame(k)
        fluid = f["kind"] == 0
        x = pts[fluid, :2] - 0.5
        v = f["velocity"][fluid, :2]
        solid = np.stack([-x[:, 1], x[:, 0]], axis=1)  # omega x r, omega = 1
        errs.append(math.sqrt(((v - solid) ** 2).sum(1).mean() / (solid**2).sum(1).mean()))
    assert errs[0] == pytest.approx(1.0)  # starts at rest
    # steady solid-body rotation, t >= 1.5 (spin-up time ~ L^2 / (pi^2 nu) = 0.25 s x a few)
    assert max(errs[3:]) < 0.05


@pytest.mark.parametrize("case,sets", [
    ("sloshing_rotating_2d.toml", ()),
    ("sloshing_rotating_2d.toml", ("bodies.0.motion.angle_amplitude=0.6",
                                   "bodies.0.motion.period=0.5")),  # throws fluid at the walls
    ("sloshing_rotating_3d.toml", ()),
], ids=["2d", "2d-fast", "3d"])
def test_sloshing_never_penetrates(tmp_path, case, sets):
    out = run(REPO / "cases" / case, tmp_path / "run", "time.max_steps=400", *sets)
    d = diagnostics(out)
    assert d["step"][-1] == 400
    assert d["penetrations"].max() == 0
    # The tank's pose in the output is the prescribed one at every frame.
    c = load_case(REPO / "cases" / case, list(sets))
    spec = resolve_bodies(c, (False,) * c.domain.dimension)[0]
    for row in body_rows(out, "tank"):
        p = MOTIONS["oscillation"].pose(spec.motion, float(row["time"]))
        if c.domain.dimension == 2:
            assert float(row["angle"]) == pytest.approx(p.angle, abs=1e-12)
    assert (out / "bodies" / "tank.pvd").exists()
    info = subprocess.run([sys.executable, "-m", "sphcli.cli", "info", str(out), "--json"],
                          capture_output=True, text=True)
    import json
    bodies = json.loads(info.stdout)["bodies"]
    assert bodies["tank"]["motion"] == "oscillation"
    assert bodies["tank"]["frames"] == len(body_rows(out, "tank"))


@pytest.mark.parametrize("probe,key,text", [
    ('name = "a"\nposition = [2.0, 0.5]', "probes.0.position", "outside the domain"),
    ('name = "a.b"\nposition = [0.5, 0.5]', "probes.0.name", "without spaces"),
    ('name = "a"\nposition = [0.5, 0.5]\nfields = ["vorticity"]', "probes.0.fields",
     "allowed: density, pressure, velocity"),
])
def test_bad_probes_are_rejected_with_the_key(probe, key, text):
    with pytest.raises(CaseError) as e:
        load_case_text(BASE + "[[probes]]\n" + probe + "\n", file="case.toml")
    assert key in str(e.value) and text in str(e.value)


def test_3d_free_cube_sinks_and_stays_upright(tmp_path):
    # 3D free-body dynamics (inertia tensor, rotation): a dense cube dropped flat into a
    # shallow pool sinks to the floor and rests there; by symmetry it must not tip.
    case = tmp_path / "cube.toml"
    case.write_text("""
[domain]
dimension = 3
lower = [0.0, 0.0, 0.0]
upper = [0.6, 0.6, 0.6]
[particles]
dx = 0.03
[fluid]
rho0 = 1000.0
v_ref = 1.5
clamp_negative_pressure = true
[viscosity.monaghan]
alpha = 0.05
[[bodies]]
name = "cube"
role = "obstacle"
lower = [0.21, 0.21, 0.2]
upper = [0.39, 0.39, 0.38]
elasticity = 0.0
[bodies.motion]
kind = "free"
density = 3000.0
[time]
end = 0.8
[output]
every = 0.1
[[blocks]]
lower = [0.0, 0.0, 0.0]
upper = [0.6, 0.6, 0.15]
""")
    out = run(case, tmp_path / "run")
    rows = body_rows(out, "cube")
    z = np.array([float(r["z"]) for r in rows])
    q = np.array([[float(r[k]) for k in ("qw", "qx", "qy", "qz")] for r in rows])
    assert z[-1] - 0.09 == pytest.approx(0.0, abs=0.02)  # bottom on the floor
    assert z[-1] - 0.09 > -1e-9
    # still level: the rotation's angle 2 acos(qw) stays small
    assert np.degrees(2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))).max() < 5.0
    assert diagnostics(out)["penetrations"].max() == 0
