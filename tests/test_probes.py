"""Probes of sphcli.probes: the wall-pressure sensor (kind = "sensor"), the moving average
of any probe (average = SECONDS), and the gauge's bottom (the lowest water or wall on its
vertical, never the domain's bound) and its dry reading."""
from __future__ import annotations

import csv
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from sphcli.case import CaseError, load_case, load_case_text
from sphcli.io.rundir import Frame
from sphcli.probes import (
    SENSOR_OFFSET,
    Interpolator,
    ProbeSampler,
    _Window,
    sensor_geometry,
    sensor_points,
    sensor_pressure,
    surface_height,
    trailing_mean,
)
from sphcli.simulation import run_case

RHO0, G = 1000.0, 9.81
KERNEL = "wendland_c2"

TANK_2D = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [1.0, 0.8]

[particles]
dx = 0.01

[time]
end = 0.1

[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
"""


def lattice(lower, upper, dx):
    """Particle centres of a block filled as sphcli fills it: lower + (k + 1/2) dx."""
    axes = [np.arange(a + 0.5 * dx, b, dx) for a, b in zip(lower, upper)]
    pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    out = np.zeros((pts.shape[0], 3))
    out[:, :pts.shape[1]] = pts
    return out


def hydrostatic_frame(lower, upper, dx, dim, h_over_dx=2.0):
    """Water at rest on a lattice, p = rho0 g (surface - z) exactly, rho = rho0, the mass
    that gives the lattice rho0 (sphcli.model's calibration): what a settled tank holds
    without its particle noise, so that only the sensor's own error remains."""
    pts = lattice(lower, upper, dx)
    top = upper[dim - 1]
    p = RHO0 * G * (top - pts[:, dim - 1])
    interp = Interpolator(KERNEL, dim, h_over_dx * dx)
    # the mass that makes the lattice sum m sum W equal rho0 in the bulk
    centre = np.zeros((1, 3))
    grid = lattice([-3 * h_over_dx * dx] * dim, [3 * h_over_dx * dx] * dim, dx)
    centre[0, :dim] = grid[np.argmin(np.linalg.norm(grid, axis=1)), :dim]
    s = interp.sums(centre, grid, np.ones((grid.shape[0], 1)))[0, 0]
    mass = RHO0 / s
    frame = Frame(0.0, pts, {"pressure": p, "density": np.full(p.size, RHO0),
                             "velocity": np.zeros_like(pts)})
    return frame, interp, mass


def sensor_case(text_probe: str, base: str = TANK_2D):
    return load_case_text(base + "\n[[probes]]\n" + text_probe + "\n", file="case.toml")


# --- the sensor: geometry ------------------------------------------------------------------
def test_sensor_finds_the_wall_it_sits_on_and_its_normal():
    # 1 mm inside the tank's right wall: moved onto the wall, normal (-1, 0) into the fluid.
    c = sensor_case('name = "s"\nkind = "sensor"\nposition = [0.999, 0.2]\ndiameter = 0.009')
    centre, n = sensor_geometry(c, c.probes[0])
    np.testing.assert_allclose(centre, [1.0, 0.2])
    np.testing.assert_allclose(n, [-1.0, 0.0])
    # on the floor: normal up
    c = sensor_case('name = "s"\nkind = "sensor"\nposition = [0.3, 0.0]\ndiameter = 0.02')
    np.testing.assert_allclose(sensor_geometry(c, c.probes[0])[1], [0.0, 1.0])
    # an obstacle's face: the normal points out of the obstacle, into the fluid
    body = ('\n[[bodies]]\nname = "block"\nrole = "obstacle"\nlower = [0.4, 0.0]\n'
            'upper = [0.6, 0.1]\n')
    c = sensor_case('name = "s"\nkind = "sensor"\nposition = [0.5, 0.1]\ndiameter = 0.02',
                    TANK_2D + body)
    centre, n = sensor_geometry(c, c.probes[0])
    np.testing.assert_allclose(n, [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(centre, [0.5, 0.1])
    # a given normal is normalised and the position kept as it is
    c = sensor_case('name = "s"\nkind = "sensor"\nposition = [0.9, 0.2]\ndiameter = 0.02\n'
                    'normal = [-2.0, 0.0]')
    centre, n = sensor_geometry(c, c.probes[0])
    np.testing.assert_allclose(centre, [0.9, 0.2])
    np.testing.assert_allclose(n, [-1.0, 0.0])


def test_sensor_points_cover_the_face_half_a_spacing_into_the_fluid():
    dx = 0.01
    pts = sensor_points([1.0, 0.2], [-1.0, 0.0], 0.02, dx)
    assert pts.shape == (8, 3)  # 0.02 m at <= dx / 4
    np.testing.assert_allclose(pts[:, 0], 1.0 - SENSOR_OFFSET * dx)
    np.testing.assert_allclose(pts[:, 1].mean(), 0.2)
    assert pts[:, 1].min() > 0.19 and pts[:, 1].max() < 0.21
    # a face smaller than a sample cell: its centre
    np.testing.assert_allclose(sensor_points([1.0, 0.2], [-1.0, 0.0], 1e-4, dx)[:, :2],
                               [[1.0 - SENSOR_OFFSET * dx, 0.2]])
    # 3D: a disc of points in the wall's plane, centred, within the radius
    d = sensor_points([0.5, 1.0, 0.3], [0.0, -1.0, 0.0], 0.03, dx)
    np.testing.assert_allclose(d[:, 1], 1.0 - SENSOR_OFFSET * dx)
    np.testing.assert_allclose(d[:, [0, 2]].mean(axis=0), [0.5, 0.3], atol=1e-12)
    r = np.hypot(d[:, 0] - 0.5, d[:, 2] - 0.3)
    assert r.max() <= 0.015 and d.shape[0] > 80  # a 12 x 12 grid, about pi/4 of it


# --- the sensor: what it reads ---------------------------------------------------------------
@pytest.mark.parametrize("depth", [0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.45, 0.49])
def test_sensor_on_a_side_wall_reads_the_hydrostatic_pressure(depth):
    """Water 0.5 m deep at rest, p = rho0 g (0.5 - y) on its particles: a 9 mm sensor on the
    right wall at depth d reads rho0 g d. More than one kernel support H from the surface and
    the floor the kernel sees a symmetric stack of rows, and a Shepard interpolant of a
    linear field is exact but for the lattice's discreteness: within rho0 g dx / 4 (a
    quarter of a row's pressure step). Closer than H to the surface (the floor) it sees only
    the rows below (above) it and reads their mean depth: high (low) by up to rho0 g H / 2,
    the kernel smoothing every SPH pressure has there."""
    dx = 0.01
    frame, interp, mass = hydrostatic_frame([0.0, 0.0], [1.0, 0.5], dx, 2)
    c = sensor_case(f'name = "s"\nkind = "sensor"\nposition = [1.0, {0.5 - depth}]\n'
                    f'diameter = 0.009')
    pts = sensor_points(*sensor_geometry(c, c.probes[0]), 0.009, dx)
    p = sensor_pressure(interp, frame, pts, mass, RHO0)
    H = interp.H
    near = min(depth, 0.5 - depth) < H + 0.0045  # the face reaches within H of surface/floor
    tol = 0.5 * RHO0 * G * H if near else 0.25 * RHO0 * G * dx
    assert p == pytest.approx(RHO0 * G * depth, abs=tol)
    if not near:  # and far better than the bound in practice: report the true error
        assert abs(p / (RHO0 * G * depth) - 1.0) < 0.01


def test_sensor_3d_disc_on_a_side_wall_reads_the_hydrostatic_pressure():
    """The same in 3D: a 40 mm disc on the y = 0.2 wall of a 0.2 x 0.2 x 0.3 m pool, 0.15 m
    below the surface (more than H from surface and floor): rho0 g d within rho0 g dx / 4."""
    dx = 0.02
    frame, interp, mass = hydrostatic_frame([0.0, 0.0, 0.0], [0.2, 0.2, 0.3], dx, 3)
    pts = sensor_points([0.1, 0.2, 0.15], [0.0, -1.0, 0.0], 0.04, dx)
    p = sensor_pressure(interp, frame, pts, mass, RHO0)
    assert p == pytest.approx(RHO0 * G * 0.15, abs=0.25 * RHO0 * G * dx)


def test_dry_sensor_reads_ambient_zero_not_nan():
    # Above the water (no fluid within reach): 0, the ambient (gauge) pressure; a face half
    # in the water averages its wet part's pressure with zeros.
    dx = 0.01
    frame, interp, mass = hydrostatic_frame([0.0, 0.0], [1.0, 0.5], dx, 2)
    dry = sensor_points([1.0, 0.7], [-1.0, 0.0], 0.009, dx)
    assert sensor_pressure(interp, frame, dry, mass, RHO0) == 0.0
    empty = Frame(0.0, np.zeros((0, 3)), {"pressure": np.zeros(0), "density": np.zeros(0)})
    assert sensor_pressure(interp, empty, dry, mass, RHO0) == 0.0
    across = sensor_points([1.0, 0.5], [-1.0, 0.0], 0.2, dx)  # 0.4 .. 0.6 m
    p = sensor_pressure(interp, frame, across, mass, RHO0)
    wet = sensor_points([1.0, 0.45], [-1.0, 0.0], 0.1, dx)
    assert np.isfinite(p) and 0.0 < p < sensor_pressure(interp, frame, wet, mass, RHO0)


# --- moving average ------------------------------------------------------------------------
def test_trailing_mean_of_a_known_signal():
    # f(t) = t sampled every 0.01 s, window 0.05 s: the last 5 samples, mean t - 0.02 once
    # 5 are there, the mean of those there before; a constant stays itself; a step is a ramp.
    t = np.round(np.arange(0.0, 0.2 + 1e-12, 0.01), 12)
    m = trailing_mean(t, t, 0.05)
    np.testing.assert_allclose(m[4:], t[4:] - 0.02, atol=1e-12)
    np.testing.assert_allclose(m[:4], t[:4] / 2, atol=1e-12)
    np.testing.assert_allclose(trailing_mean(t, np.full(t.size, 3.0), 0.05), 3.0)
    step = (t >= 0.1).astype(float)
    np.testing.assert_allclose(trailing_mean(t, step, 0.05)[10:16], [0.2, 0.4, 0.6, 0.8, 1, 1])
    # a sine of period 0.05 s averages to 0 over its period
    s = np.sin(2 * np.pi * t / 0.05)
    np.testing.assert_allclose(trailing_mean(t, s, 0.05)[4:], 0.0, atol=1e-12)
    # the sampler's running window gives the same numbers, column by column
    w = _Window(0.05)
    both = np.stack([t, s], axis=1)
    run = np.array([w.add(float(a), [float(b), float(c)]) for a, (b, c) in zip(t, both)])
    np.testing.assert_allclose(run, trailing_mean(t, both, 0.05), atol=1e-12)


def fake_model(case):
    dx = case.particles.dx
    H = case.particles.h_over_dx * dx
    _, interp, mass = hydrostatic_frame([0.0, 0.0], [1.0, 0.5], dx, 2)
    return SimpleNamespace(dim=2, mass=mass, rho0=RHO0, dx=dx, H=H)


def test_sampler_writes_raw_and_averaged_columns_and_resumes_the_window(tmp_path):
    """probes.csv: a sensor's raw pressure and its trailing mean; a resumed run (keep rows)
    averages over the rows it kept, exactly as an unbroken run."""
    c = sensor_case('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.009\n'
                    'average = 0.03\n\n[[probes]]\nname = "q"\nposition = [0.5, 0.3]')
    model = fake_model(c)
    frame, _, _ = hydrostatic_frame([0.0, 0.0], [1.0, 0.5], c.particles.dx, 2)
    pos = frame.points[:, :2].T.copy()
    kind = np.zeros(pos.shape[1], dtype=np.int64)
    times = np.round(np.arange(10) * 0.01, 12)

    def sample_all(sampler, ts):
        for k, t in enumerate(ts):
            scale = 1.0 + k  # a pressure that grows sample by sample
            sampler.sample(t, k, pos, np.zeros_like(pos), frame.fields["density"],
                           scale * frame.fields["pressure"], kind)

    (tmp_path / "a").mkdir()
    full = ProbeSampler(c, model, tmp_path / "a")
    sample_all(full, times)
    full.close()
    with open(tmp_path / "a" / "probes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["time", "step", "s.pressure", "s.pressure_avg", "q.pressure"]
    raw = np.array([float(r["s.pressure"]) for r in rows])
    avg = np.array([float(r["s.pressure_avg"]) for r in rows])
    np.testing.assert_allclose(avg, trailing_mean(times, raw, 0.03), rtol=1e-12)
    assert raw[0] == pytest.approx(RHO0 * G * 0.2, rel=0.01)
    np.testing.assert_allclose(raw / raw[0], np.arange(1, 11), rtol=1e-9)
    # resume after 6 rows: the later ones are replaced, the averages the same
    (tmp_path / "b").mkdir()
    first = ProbeSampler(c, model, tmp_path / "b")
    sample_all(first, times[:8])
    first.close()
    again = ProbeSampler(c, model, tmp_path / "b", keep=6)

    for k in range(6, 10):
        again.sample(times[k], k, pos, np.zeros_like(pos), frame.fields["density"],
                     (1.0 + k) * frame.fields["pressure"], kind)
    again.close()
    assert (tmp_path / "b" / "probes.csv").read_text() == \
        (tmp_path / "a" / "probes.csv").read_text()


# --- bad keys ------------------------------------------------------------------------------
@pytest.mark.parametrize("probe, key, text, allowed", [
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]', "probes.0.diameter",
     "a sensor needs the diameter", None),
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.0',
     "probes.0.diameter", "", "> 0"),
    ('name = "s"\nkind = "sensor"\nposition = [0.5, 0.3]\ndiameter = 0.01',
     "probes.0.position", "no container or body face within H", None),
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.01\n'
     'normal = [0.0, 0.0]', "probes.0.normal", "non-zero", None),
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.01\n'
     'normal = [1.0, 0.0, 0.0]', "probes.0.normal", "", None),
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.01\n'
     'fields = ["velocity"]', "probes.0.fields", "pressure only", None),
    ('name = "s"\nposition = [0.5, 0.3]\ndiameter = 0.01', "probes.0.diameter",
     "not a key of a point probe (only of kind = 'sensor')",
     "name, position, kind, fields, average"),
    ('name = "s"\nkind = "gauge"\nposition = [0.5, 0.3]\nnormal = [0.0, 1.0]',
     "probes.0.normal", "not a key of a gauge probe", "name, position, kind, average"),
    ('name = "s"\nposition = [0.5, 0.3]\naverage = -1.0', "probes.0.average", "", "> 0"),
    ('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiametre = 0.01', "probes.0",
     "diametre", None),
    ('name = "s"\nkind = "wall"\nposition = [1.0, 0.3]', "probes.0.kind", "",
     "gauge, point, sensor"),
])
def test_bad_probe_keys_are_refused_with_file_line_key_and_allowed(probe, key, text, allowed):
    with pytest.raises(CaseError) as e:
        sensor_case(probe)
    msg = str(e.value)
    assert msg.startswith("case.toml:")
    assert re.match(r"case\.toml:\d+: ", msg), msg
    assert key in msg and text in msg, msg
    if allowed is not None:
        assert f"(allowed: {allowed}" in msg, msg


def test_sensor_on_a_moving_wall_is_refused():
    base = TANK_2D.replace("[[blocks]]", """[container]
enabled = false

[[bodies]]
name = "tank"
lower = [0.0, 0.0]
upper = [1.0, 0.8]
[bodies.motion]
kind = "oscillation"
angle_amplitude = 0.1
period = 1.0

[[blocks]]""")
    with pytest.raises(CaseError, match=r"probes\.0\.position: the nearest wall is body "
                                        r"'tank', which moves"):
        sensor_case('name = "s"\nkind = "sensor"\nposition = [1.0, 0.3]\ndiameter = 0.01',
                    base)


# --- gauges ----------------------------------------------------------------------------
def test_gauge_finds_the_water_above_a_domain_reaching_below_the_floor():
    """A tank floor at y = 0 in a domain from y = -0.35 (the rotating tank's case): the
    gauge's walk starts at the domain bound and finds the water's bottom rows, however far
    above they are, and reads the surface (0.25 m), not -0.35."""
    dx = 0.01
    frame, interp, mass = hydrostatic_frame([0.0, 0.0], [1.0, 0.25], dx, 2)
    for where in (0.5, 0.05):
        h = surface_height(interp, frame, np.array([where, 0.0, 0.0]), 1, -0.35, 0.85,
                           dx / 8, mass, RHO0)
        assert h == pytest.approx(0.25, abs=dx)
    # nothing on the vertical: the dry value (NaN by default)
    far = np.array([1.5, 0.0, 0.0])
    assert math.isnan(surface_height(interp, frame, far, 1, -0.35, 0.85, dx / 8, mass, RHO0))
    assert surface_height(interp, frame, far, 1, -0.35, 0.85, dx / 8, mass, RHO0,
                          dry=0.0) == 0.0


def probe_rows(run_dir):
    with open(run_dir / "probes.csv") as fh:
        return list(csv.DictReader(fh))


def test_gauge_in_the_rotating_tank_reads_the_depth(tmp_path):
    # The shipped case (domain from y = -0.35) with a gauge, one step: 0.25 m, not -0.35.
    from sphcli.data import cases_dir

    c = load_case(cases_dir() / "sloshing_rotating_2d.toml",
                  ["probes.0.name=g", "probes.0.kind=gauge", "probes.0.position=[0.5, 0.0]",
                   "particles.dx=0.025", "time.max_steps=2", "output.formats=[\"vtkhdf\"]"])
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    rows = probe_rows(tmp_path / "run")
    assert rows and all(float(r["g.height"]) == pytest.approx(0.25, abs=0.025) for r in rows)
    assert "no water" not in (tmp_path / "run" / "run.log").read_text()


def test_dry_gauge_reads_the_floor_and_says_so_once_naming_it(tmp_path):
    # x = 3.5 m in the dam break: dry until the surge comes (t > 0.1 s here); it reads the
    # container's floor 0 (a water depth of 0: a reading, not a fault) and run.log says so
    # once, naming the gauge, at INFO (the shipped case's gauge_x2 is dry at first too).
    from sphcli.data import cases_dir

    c = load_case(cases_dir() / "dam_break_2d.toml",
                  ["particles.dx=0.1", "time.end=0.1", "output.every=0.05",
                   "output.probe_every=0.025", "output.formats=[\"vtkhdf\"]",
                   "probes.0.position=[3.5, 0.0]", "probes.0.name=dry_one"])
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    rows = probe_rows(tmp_path / "run")
    assert len(rows) == 5 and all(float(r["dry_one.height"]) == 0.0 for r in rows)
    log = (tmp_path / "run" / "run.log").read_text()
    line = [ln for ln in log.splitlines() if "probe dry_one: no water" in ln]
    assert len(line) == 1 and " INFO " in line[0]
    assert "probe dry_one: no water on the vertical through 3.5 at t = 0 s: while dry, the " \
        "gauge reads the container's floor, 0 m" in line[0]
    assert "gauge_x05: no water" not in log  # the wet one is not named
    assert "WARNING" not in log


def test_dry_gauge_without_a_container_floor_reads_nan(tmp_path):
    # The rotating tank is a body, not the [container]: a gauge outside it reads NaN.
    from sphcli.data import cases_dir

    c = load_case(cases_dir() / "sloshing_rotating_2d.toml",
                  ["probes.0.name=g", "probes.0.kind=gauge", "probes.0.position=[1.05, 0.0]",
                   "particles.dx=0.025", "time.max_steps=1", "output.formats=[\"vtkhdf\"]"])
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    rows = probe_rows(tmp_path / "run")
    assert rows and all(math.isnan(float(r["g.height"])) for r in rows)
    warned = [ln for ln in (tmp_path / "run" / "run.log").read_text().splitlines()
              if "probe g: no water" in ln]
    assert len(warned) == 1 and " WARNING " in warned[0] and "reads NaN" in warned[0]


def test_sensor_in_3d_finds_the_container_face():
    c = load_case_text("""
[domain]
dimension = 3
lower = [0.0, 0.0, 0.0]
upper = [1.0, 0.5, 0.8]

[particles]
dx = 0.05

[time]
end = 0.1

[[blocks]]
lower = [0.0, 0.0, 0.0]
upper = [1.0, 0.5, 0.3]

[[probes]]
name = "s"
kind = "sensor"
position = [0.5, 0.49, 0.1]
diameter = 0.05
""", file="case.toml")
    centre, n = sensor_geometry(c, c.probes[0])
    np.testing.assert_allclose(centre, [0.5, 0.5, 0.1])
    np.testing.assert_allclose(n, [0.0, -1.0, 0.0], atol=1e-12)


@pytest.mark.slow
def test_sensor_in_the_settled_hydrostatic_tank(tmp_path):
    """cases/hydrostatic_2d.toml (walls of boundary blocks: the normal is given) run to
    t = 4 s, when its band means are within 1 % of rho0 g (H - y): 9 mm sensors on the
    right wall at depths 0.3 m and 0.6 m read rho0 g d within the validation's 2 %, and
    their moving average over the last second within 1 %."""
    from sphcli.data import cases_dir

    sets = ["time.end=4.0", "output.every=1.0", "output.probe_every=0.05",
            'output.formats=["vtkhdf"]']
    for i, d in enumerate((0.3, 0.6)):
        sets += [f"probes.{i}.name=s{i}", f"probes.{i}.kind=sensor",
                 f"probes.{i}.position=[2.0, {0.9 - d!r}]", f"probes.{i}.normal=[-1.0, 0.0]",
                 f"probes.{i}.diameter=0.009", f"probes.{i}.average=1.0"]
    c = load_case(cases_dir() / "hydrostatic_2d.toml", sets)
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    last = probe_rows(tmp_path / "run")[-1]
    g = abs(c.forces.gravity[1])
    for i, d in enumerate((0.3, 0.6)):
        exact = c.fluid.rho0 * g * d
        assert float(last[f"s{i}.pressure"]) == pytest.approx(exact, rel=0.02)
        assert float(last[f"s{i}.pressure_avg"]) == pytest.approx(exact, rel=0.01)
