"""Divergence-free SPH (sphcli.schemes.dfsph; docs/dfsph.md): the hydrostatic tank at rest,
momentum kept by the pressure solves to round-off, the 2D dam break against Martin & Moyce,
the keys DFSPH refuses, its diagnostics.csv columns, and WCSPH left as it was."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from martin_moyce import check_front, check_height
from runcompare import differences
from sphcli.case.load import CaseError, load_case, load_case_text
from sphcli.io import read_diagnostics, read_vtkhdf
from sphcli.kernels import KERNELS
from sphcli.model import derive
from sphcli.schemes import DFSPH_COLUMNS, SCHEMES
from sphcli.schemes import dfsph_kernels as dk
from sphcli.state import initial_state
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
TANK = REPO / "cases" / "hydrostatic_dfsph_2d.toml"
RHO0, G, DEPTH = 1000.0, 9.81, 0.6  # cases/hydrostatic_dfsph_2d.toml


def _run(case: Path, out: Path, *sets: str, end: float | None = None):
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out), "--threads",
           "1", "-q"]
    for s in sets:
        cmd += ["--set", s]
    if end is not None:
        cmd += ["--end-time", str(end)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(600))


# -- the hydrostatic tank ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def tank(tmp_path_factory):
    """cases/hydrostatic_dfsph_2d.toml at dx = 0.04 (375 fluid particles), to t = 2 s."""
    out = tmp_path_factory.mktemp("dfsph") / "tank"
    proc = _run(TANK, out, "particles.dx=0.04")
    assert proc.returncode == 0, proc.stderr
    return out


def test_tank_pressure_band_means_within_1_percent(tank):
    """At t = 2 s the pressure (the solves' mean over the last frame interval) in depth bands
    below the top layer of particles: mean error within 1 % of rho0 g H (measured: 0.34 %)."""
    r = read_vtkhdf(tank / "particles.vtkhdf")
    pts, f = r.frame(r.n_frames - 1)
    fluid = f["kind"] == 0
    y, p = pts[fluid, 1], f["pressure"][fluid]
    dx = 0.04
    below = y < y.max() - 1.01 * dx
    err = (p - RHO0 * G * (DEPTH - y)) / (RHO0 * G * DEPTH)
    for a, b in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.5)):
        sel = below & (y >= a) & (y < b)
        assert sel.sum() > 40
        assert abs(err[sel].mean()) < 0.01, (a, b, err[sel].mean())
    # the water's top stays where it was (incompressible: within half a particle spacing)
    assert abs(y.max() - (DEPTH - dx / 2)) < dx / 2


def test_tank_at_rest_and_density_error_held_every_step(tank):
    """Max speed of any frame under 10 % of sqrt(g H) (measured: 4.3 %, at the free surface);
    every step's density solve ended at a mean compression <= the tolerance 0.1 % (it never
    stopped at max_iterations); nothing left the tank."""
    d = read_diagnostics(tank / "diagnostics.csv")
    assert np.nanmax(d["max_speed"]) < 0.1 * math.sqrt(G * DEPTH)
    assert np.nanmax(d["density_error_mean_max"]) <= 0.001
    assert np.nanmax(d["density_iterations_max"]) < 100
    assert np.nanmax(d["density_error_max"]) < 0.01  # no particle compressed by 1 %
    assert (d["penetrations"] == 0).all()
    assert np.isnan(d["density_iterations_mean"][0])  # t = 0: no step yet
    assert (d["density_iterations_mean"][1:] >= 2).all()  # min_iterations
    assert (d["divergence_iterations_mean"][2:] >= 1).all()  # divergence_min_iterations


# -- momentum -----------------------------------------------------------------------------------

PERIODIC = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [0.48, 0.48]
periodic = [true, true]
[particles]
dx = 0.02
jitter = 0.2
[solver]
scheme = "dfsph"
[fluid]
v_ref = 0.3
[forces]
gravity = [0.0, 0.0]
[container]
enabled = false
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0]
upper = [0.48, 0.48]
velocity = ["0.3*sin(13*x + 7*y)", "0.3*cos(11*x - 5*y)"]
"""


def _solver(case, threads=1):
    model = derive(case)
    init = initial_state(case, model.bodies, model.hydrostatics)
    return model, SCHEMES[case.solver.scheme].build(case, model, init, threads)


@pytest.mark.parametrize("text,sets", [(PERIODIC, ()), (None, ("particles.dx=0.04",))],
                         ids=["periodic", "tank"])
def test_pressure_solves_keep_momentum_to_round_off(text, sets):
    """The solves' velocity changes (fluid) and the reactions the boundary particles gather
    sum to zero: sum m dv over all particles ~ 1e-13 of sum m |dv|."""
    case = load_case_text(text) if text else load_case(TANK, sets)
    model, s = _solver(case)
    for _ in range(3):
        s.step()
        total = s._dvp.sum(axis=1) * model.mass
        scale = np.abs(s._dvp).sum() * model.mass
        assert scale > 0.0
        assert np.all(np.abs(total) <= 1e-12 * scale), (total, scale)
    if text:  # no boundary: the fluid's momentum itself is kept (no gravity, no walls)
        p0 = None
        for _ in range(3):
            p = s.vel.sum(axis=1) * model.mass
            p0 = p if p0 is None else p0
            s.step()
        assert np.allclose(p, p0, atol=1e-12 * np.abs(s.vel).sum() * model.mass)


def test_results_do_not_depend_on_threads():
    case = load_case_text(PERIODIC)
    runs = []
    for threads in (1, 2):
        _, s = _solver(case, threads)
        for _ in range(3):
            s.step()
        runs.append((s.by_id(s.pos), s.by_id(s.vel), s.by_id(s.p)))
    for a, b in zip(*runs):
        assert np.array_equal(a, b)


def test_kernel_table_covers_every_kernel():
    assert set(dk.KERNEL_IDS) == set(KERNELS)
    for name, kid in dk.KERNEL_IDS.items():
        k = KERNELS[name]
        for q in (0.1, 0.45, 0.8):
            f, dfq = dk.kernel_values(kid, q)
            assert f == k.f(q) and dfq == k.dfq(q)


def test_gradient_calibration_reads_a_linear_pressure_exactly():
    """The calibrated gradient (sphcli.schemes.dfsph.gradient_calibration) turns the
    hydrostatic kappa of the tank into exactly g on its inner lattice."""
    model, s = _solver(load_case(TANK, ["particles.dx=0.04"]))
    s.compute()
    fluid = s.kind == 0
    y = s.pos[1]
    kappa = np.where(fluid, RHO0 * G * (1.0 - y), 0.0) / RHO0**2
    dvp = np.zeros_like(s.vel)
    dk.apply_kappa(s.vel.copy(), s.kind, s._nl, s._cnt, s._gw, kappa, 1.0, dvp, s._order_pieces)
    inner = fluid & (y > 0.1) & (y < 0.45) & (s.pos[0] > 0.1) & (s.pos[0] < 0.9)
    assert np.allclose(dvp[1, inner], G, rtol=1e-6)  # float32 gradients
    assert np.allclose(dvp[0, inner], 0.0, atol=1e-5)


# -- the keys ---------------------------------------------------------------------------------

@pytest.mark.parametrize("key,value,words", [
    ("particles.density", '"continuity"', "continuity density"),
    ("density_diffusion.enabled", "true", "density diffusion"),
    ("near_pressure.enabled", "true", "near pressure"),
    ("transport.enabled", "true", "transport velocity"),
    ("shifting.enabled", "true", "not supported"),
    ("viscosity.pse.nu_d", "1.0", "laminar"),
    ("viscosity.radial_averaging.gain", "0.5", "monaghan"),
    ("viscosity.dissipation.rate", "1.0", "not supported"),
    ("forces.ambient_density", "1.0", "buoyancy"),
    ("time.integrator", '"velocity_verlet"', "its own step"),
    ("time.cfl", "0.1", "solver.dfsph.cfl"),
    ("particles.gradient", '"difference"', "symmetric"),
])
def test_options_without_meaning_refused_naming_the_key(tmp_path, key, value, words):
    text = TANK.read_text() + ""
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(CaseError) as e:
        load_case(f, [f"{key}={value}"])
    msg = str(e.value)
    assert msg.startswith(f"--set: {key}: ") and 'solver.scheme = "dfsph"' in msg, msg
    assert words in msg and "allowed:" in msg, msg


def test_refusal_names_file_and_line_and_exits_2(tmp_path):
    text = TANK.read_text().replace('scheme = "dfsph"', 'scheme = "dfsph"\n\n[transport]\n'
                                    'enabled = true')
    f = tmp_path / "c.toml"
    f.write_text(text)
    line = text.splitlines().index("enabled = true") + 1
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(f), "-o",
                           str(tmp_path / "out"), "-q"], capture_output=True, text=True,
                          timeout=scaled(120))
    assert proc.returncode == 2
    assert f"{f}:{line}: transport.enabled: true with solver.scheme" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key,value,words", [
    ("solver.scheme", '"isph"', "allowed: dfsph, wcsph"),
    ("solver.dfsph.density_tolerance", "0", "out of range (allowed: 0 < value <= 0.1)"),
    ("solver.dfsph.max_iterations", "0", "out of range"),
    ("solver.dfsph.cfl", "1.5", "out of range"),
    ("solver.dfsph.boundary", '"mirror"', "allowed: akinci, extrapolated"),
    ("solver.dfsph.min_iterations", "200", "more than solver.dfsph.max_iterations"),
    ("solver.dfsph.divergence_min_iterations", "200", "more than solver.dfsph.max_iter"),
    ("solver.dfsph.tolerance", "0.1", "unknown key"),
    ("blocks.0.pressure", '"hydrostatic"', "rest density"),
])
def test_bad_dfsph_values_refused(tmp_path, key, value, words):
    with pytest.raises(CaseError) as e:
        load_case(TANK, [f"{key}={value}"])
    msg = str(e.value)
    assert msg.startswith(f"--set: {key}: ") and words in msg, msg


def test_wcsph_is_the_default_and_keeps_its_columns(tmp_path):
    case = load_case(REPO / "cases" / "dam_break_2d.toml")
    assert case.solver.scheme == "wcsph"
    out = tmp_path / "w"
    proc = _run(REPO / "cases" / "dam_break_2d.toml", out, "particles.dx=0.1",
                "output.every=0.05", end=0.05)
    assert proc.returncode == 0, proc.stderr
    header = (out / "diagnostics.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", "step", "dt", "kinetic_energy", "potential_energy",
                      "momentum_x", "momentum_y", "max_speed", "max_density_error",
                      "max_compression", "penetrations", "wall_time"]


def test_dfsph_diagnostics_columns(tank):
    header = (tank / "diagnostics.csv").read_text().splitlines()[0].split(",")
    assert header[-len(DFSPH_COLUMNS):] == list(DFSPH_COLUMNS)
    assert header[:-len(DFSPH_COLUMNS)][-1] == "wall_time"


# -- the 2D dam break ---------------------------------------------------------------------------

DAM = REPO / "cases" / "dam_break_2d.toml"


@pytest.fixture(scope="module", params=[pytest.param(0.04, id="dx0.04"),
                                        pytest.param(0.02, id="dx0.02", marks=pytest.mark.slow)])
def dam(tmp_path_factory, request):
    """cases/dam_break_2d.toml with DFSPH, the container's walls two layers of boundary
    particles (DFSPH needs them: collision planes alone give the fluid at a wall no
    pressure), to t = 0.66 s as tests/test_dam_break.py runs WCSPH. Measured: dx = 0.04 in
    266 steps (2 s on one thread), dx = 0.02 in 521 steps (6 s)."""
    out = tmp_path_factory.mktemp("dfsph_dam") / "dam"
    proc = _run(DAM, out, f"particles.dx={request.param}", "output.every=0.02",
                "solver.scheme=dfsph", "container.boundary_layers=2", end=0.66)
    assert proc.returncode == 0, proc.stderr
    return out


def test_dam_break_front_and_height_against_martin_moyce(dam):
    """The bands of tests/test_dam_break.py: the front within 20 % of the experiment and
    never more than 5 % behind it, under Ritter's bound; the column height within 10 %
    (measured: front 6-14 % ahead at dx = 0.04, 7-17 % at dx = 0.02; height within 2 and
    4 %)."""
    from sphcli.analysis import dam_break_series, run_dx

    series = dam_break_series(dam, run_dx(dam))
    check_front(series)
    check_height(series)


def test_dam_break_diagnostics(dam):
    """Far fewer steps than WCSPH (dt from the flow speed: WCSPH's c0 = 63 m/s here), no
    particle through a wall, and every step's density solve within its tolerance from
    t = 0.1 s. Before, the column's pressure builds (the hydrostatic start is wrong at its
    free face) and the Jacobi sweeps need up to max_iterations = 100 (smooth errors converge
    slowest): the mean compression of those steps stays within the tolerance too (measured),
    bounded here at 0.3 % (and no particle over 3 %)."""
    d = read_diagnostics(dam / "diagnostics.csv")
    assert d["step"][-1] < 1000
    assert (d["penetrations"] == 0).all()
    late = d["time"] >= 0.1
    assert np.nanmax(d["density_error_mean_max"][late]) <= 0.001
    assert np.nanmax(d["density_iterations_max"][late]) < 100
    assert np.nanmax(d["density_error_mean_max"]) <= 0.003
    assert np.nanmax(d["density_error_max"]) <= 0.03


def test_bench_times_the_dfsph_step():
    """`sphcli bench` runs the case's scheme and gives DFSPH's iterations per step and ms
    per iteration."""
    import json

    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "bench", str(TANK), "--threads",
                           "1", "--steps", "3", "--set", "particles.dx=0.04", "--json"],
                          capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["scheme"] == "dfsph"
    r = res["results"][0]
    assert r["iterations_per_step"] >= 3  # two solves: at least 2 + 1 (min_iterations)
    assert r["ms_per_iteration"] > 0.0
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "bench", str(TANK), "--threads",
                           "1", "--steps", "3", "--set", "particles.dx=0.04"],
                          capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    assert "dfsph, wendland_c2" in proc.stdout and "ms per iteration" in proc.stdout


def test_akinci_volumes():
    """boundary = "akinci": psi_b = rho0 / sum_k W_bk over the boundary; inside a wall of
    lattice layers (the floor's middle layer, its support all wall) that is the fluid's
    particle mass; at the wall's face, where half the support is fluid, more. The tank runs
    a few steps with it."""
    case = load_case(TANK, ["particles.dx=0.04", "solver.dfsph.boundary=\"akinci\""])
    model, s = _solver(case)
    s.compute()
    x, y = s.pos
    middle = (s.kind != 0) & (np.abs(y + 0.06) < 1e-9) & (np.abs(x - 0.5) < 0.3)
    face = (s.kind != 0) & (np.abs(y + 0.02) < 1e-9) & (np.abs(x - 0.5) < 0.3)
    assert middle.sum() > 10 and face.sum() > 10
    assert np.allclose(s._psi[middle], model.mass, rtol=1e-12)
    assert (s._psi[face] > 1.1 * model.mass).all()  # 1.15 m at H = 2 dx
    assert (s.cnt[middle] == 0).all()  # no fluid within H: an empty row
    for _ in range(3):
        s.step()
    assert np.isfinite(s.vel).all()


BOX3D = """
[domain]
dimension = 3
lower = [-0.08, 0.0, -0.08]
upper = [0.5, 0.36, 0.4]
periodic = [{px}, {py}, false]
[particles]
dx = 0.04
jitter = 0.3
[solver]
scheme = "dfsph"
[forces]
gravity = [0.0, 0.0, -9.81]
[container]
enabled = false
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0, 0.0]
upper = [0.3, 0.36, 0.2]
[[blocks]]
kind = "boundary"
lower = [-0.08, 0.0, -0.08]
upper = [0.5, 0.36, 0.0]
[[blocks]]
kind = "boundary"
lower = [-0.08, 0.0, 0.0]
upper = [0.0, 0.36, 0.3]
"""


@pytest.mark.parametrize("text,sets", [
    (PERIODIC, ()), (None, ("particles.dx=0.04",)),
    (BOX3D.format(px="false", py="true"), ()),
    (BOX3D.format(px="true", py="false"), ())],
    ids=["periodic", "tank", "3d-walls-periodic-y", "3d-periodic-x"])
def test_lists_match_the_grid_full_stencil(text, sets):
    """DFSPH's own lists (with its copy of the grid's full stencil) hold every pair
    sphcli.grid.pairs_full finds: a fluid row all of them, a boundary row its fluid ones."""
    from sphcli.grid import pairs_full

    case = load_case_text(text) if text else load_case(TANK, sets)
    model, s = _solver(case)
    s.compute()
    nb = s.neighbours
    ref: dict[int, set] = {}
    for i, j in pairs_full(s.pos, nb.cell_start, nb.dims, nb.per, nb.box, model.H):
        if s.kind[i] == 0 or s.kind[j] == 0:
            ref.setdefault(i, set()).add(j)
    for i in range(s.n):
        got = set(s.nl[i, :s.cnt[i]].tolist())
        assert got == ref.get(i, set()), i
    # the rows' kernel values and gradients are those of their pairs
    for i in range(0, s.n, 7):
        for k in range(s.cnt[i]):
            j = s.nl[i, k]
            d = s.pos[:, i] - s.pos[:, j]
            L = nb.box[:model.dim]
            d = np.where(np.asarray(nb.per[:model.dim]) != 0, d - L * np.round(d / L), d)
            q = np.sqrt(d @ d) / model.H
            f, dfq = dk.kernel_values(dk.KERNEL_IDS[case.particles.kernel], q)
            assert np.allclose(s._gw[i, k], s._g_norm * dfq * d * model.mass, rtol=1e-6,
                               atol=1e-7 * np.abs(s._gw[i, :s.cnt[i]]).max())


def test_sparse_particles_start_their_solves_cold():
    """A particle with fewer than half a lattice's neighbours (spray) starts its solves
    from kappa = 0, the others from half their last kappa (the warm start): a spray
    particle's last pressure, solved with neighbours near the kernel's edge, would kick it
    as they come closer (the 3D dam break's spray blew up at t = 0.95 s)."""
    case = load_case(TANK, ["particles.dx=0.04", "time.force=0.02"])
    model, s = _solver(case)
    for _ in range(3):
        s.step()
    fluid = np.flatnonzero(s.kind == 0)
    s.pos[:, fluid[:2]] = [[0.5, 0.53], [0.9, 0.9]]  # two drops of spray above the water
    s.compute()
    fluid = s.kind == 0
    sparse = s._sparse & fluid
    full = ~s._sparse & fluid
    assert sparse.sum() == 2 and full.sum() > 300
    s._kappa[fluid] = 1.0
    seen = {}
    real = dk.apply_kappa

    def spy(vel, kind, nl, cnt, mgw, dkk, dt, dvp, order):
        seen.setdefault("dk", dkk.copy())
        return real(vel, kind, nl, cnt, mgw, dkk, dt, dvp, order)

    dk.apply_kappa = spy
    try:
        s._solve(s._kappa, 1e-3, True, 1e-3, 0.5)
    finally:
        dk.apply_kappa = real
    assert np.all(seen["dk"][sparse] == 0.0)
    assert np.all(seen["dk"][full] == 0.5)


# -- Poiseuille start-up ------------------------------------------------------------------------

def test_poiseuille_start_up_within_5_percent(tmp_path):
    """cases/poiseuille_2d.toml (Morris, Fox & Zhu 1997: 40 particles across, laminar
    viscosity, walls of boundary particles) with DFSPH, to nu t / L^2 = 0.5: the centre-line
    speed within the issue's 5 % of the series solution at nu t / L^2 = 0.1125, 0.25 and 0.5.
    Measured +2.7 %, +4.9 %, +4.1 % (L2 error of the profile 2.7-4.8 % of the steady
    centre-line speed); WCSPH's run reads +0.1 % (tests/test_validation_viscous.py). DFSPH's
    viscous term sees the walls' particles at the wall's own velocity, without WCSPH's
    ghost velocity 2 v_w - <v_f>: the likely reason it runs fast near the walls."""
    from sphcli.validation.analytic import poiseuille
    from sphcli.validation.viscous import L, mid_gap, profile

    out = tmp_path / "pois"
    proc = _run(REPO / "cases" / "poiseuille_2d.toml", out, "solver.scheme=dfsph",
                "output.every=0.0125")
    assert proc.returncode == 0, proc.stderr
    for t_star in (0.1125, 0.25, 0.5):
        y, u, t = profile(out, t_star)
        assert mid_gap(y, u) / poiseuille(L / 2, t) == pytest.approx(1.0, abs=0.05)


def test_check_estimates_the_steps_of_the_scheme():
    """`sphcli check` estimates DFSPH's steps with its own limits: CFL on the flow speed
    (no c0), the force and viscous limits; WCSPH's with c0. The 3D dam break: 774 steps
    estimated for DFSPH to t = 1 s (measured: 883), about 13 times fewer than WCSPH's."""
    from sphcli.report import check_report

    sets = ["container.boundary_layers=2"]
    w = check_report(load_case(REPO / "cases" / "dam_break_3d.toml", sets))
    d = check_report(load_case(REPO / "cases" / "dam_break_3d.toml",
                               sets + ['solver.scheme="dfsph"']))
    assert d["scheme"] == "dfsph" and w["scheme"] == "wcsph"
    speed = d["mach_speed"]  # sqrt(2 g h_fluid)
    assert d["dt_limits"]["cfl"] == pytest.approx(0.3 * d["h"] / speed, rel=1e-12)
    assert w["dt_limits"]["cfl"] == pytest.approx(0.25 * w["h"] / (w["c0"] + speed),
                                                  rel=1e-12)
    assert d["estimated_steps"] == math.ceil(1.0 / d["dt"])
    assert w["estimated_steps"] > 10 * d["estimated_steps"]
    # DFSPH's pair table counts in the memory estimate
    assert d["memory"]["per_particle_bytes"] > w["memory"]["per_particle_bytes"] + 1000


def test_resume_is_bit_identical(tmp_path, monkeypatch):
    """A DFSPH run crashed after two thirds of its steps and resumed from its last
    checkpoint (sphcli run --resume) is bit-identical to the run never stopped: the
    checkpoint holds the warm starts, the pressure impulses and the statistics since the
    last frame (DFSPHSolver.scheme_state). Without them the resumed solves start cold and
    the pressures, then the positions, differ (checked: not identical)."""
    from sphcli import checkpoint as ckpt
    from sphcli import simulation
    from sphcli.simulation import run_case

    sets = ("particles.dx=0.04", "time.end=0.25", "output.every=0.0625",
            "output.checkpoint_every=0.1")
    ref = tmp_path / "ref"
    run_case(load_case(TANK, sets), ref, threads=1)
    steps = json.loads((ref / "run.json").read_text())["steps"]

    class Crash(BaseException):
        pass

    orig = simulation.ProgressOutput.on_step

    def on_step(self, sim):
        orig(self, sim)
        if sim.steps == steps * 2 // 3:
            raise Crash

    out = tmp_path / "crashed"
    monkeypatch.setattr(simulation.ProgressOutput, "on_step", on_step)
    with pytest.raises(Crash):
        run_case(load_case(TANK, sets), out, threads=1)
    monkeypatch.undo()
    ck = ckpt.load(out)
    assert 0.0 < ck.t < 0.25 and "scheme/kappa" in ck.arrays
    assert np.abs(ck.arrays["scheme/kappa"]).max() > 0.0
    res = simulation.resume_run(out)
    assert res.status == "completed"
    assert differences(ref, out) == []


def test_profile_script_times_every_pass():
    """postprocess/profile_dfsph.py (docs/dfsph.md's per-pass figures) runs and names the
    passes with their shares."""
    proc = subprocess.run([sys.executable, str(REPO / "postprocess" / "profile_dfsph.py"),
                           str(TANK), "--end", "0.05", "--threads", "1", "--set",
                           "particles.dx=0.04"], capture_output=True, text=True,
                          timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "618 particles (375 fluid)" in lines[0] and "iterations a step" in lines[0]
    names = {ln.split()[0] for ln in lines[1:]}
    assert {"build_pairs", "rate_update", "apply_kappa", "viscous_forces"} <= names
