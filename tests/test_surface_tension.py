"""Surface tension ([surface_tension], sphcli.physics.capillary), validated on the 2D drop
of cases/drop_surface_tension_2d.toml (R = 0.01 m = 12.5 dx, H = 3 dx, water's sigma =
0.0728 N/m, no gravity, no walls):

- the pressure inside a drop at rest is the 2D Laplace jump sigma / R (within 10 %);
- a square of the same area relaxes into a circle (aspect ratio within 2 % of 1);
- the drop's second mode oscillates with Rayleigh's 2D period, omega^2 = n (n^2 - 1)
  sigma / (rho R^3), n = 2 (within 10 %);

and in 3D the jump 2 sigma / R of a sphere; the total momentum kept; the capillary
time-step limit; the refusals (DFSPH, H < 3 dx, bad values); the drivers' agreement; the
lattice calibration. Each validation fails with the term switched off (checked once by
hand: the pressure stays 0, the square stays at 1.075, the stretched drop never turns).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sphcli.case.load import CaseError, load_case, load_case_text
from sphcli.data import cases_dir
from sphcli.integrate import dt_limits
from sphcli.io.rundir import Run
from sphcli.model import ModelError, derive
from sphcli.physics.capillary import (
    SURFACE_TENSION_MODELS,
    capillary_dt,
    csf_normalisation,
)
from sphcli.schemes import SCHEMES
from sphcli.simulation import run_case
from sphcli.state import initial_state

CASE = cases_dir() / "drop_surface_tension_2d.toml"
SIGMA = 0.0728
RHO = 1000.0
DX = 0.0008
# A square of the drop's area, side sqrt(pi) R (filled with a whole number of dx: 22)
SQUARE = ('blocks=[{shape="box", lower=[-0.0088623, -0.0088623], '
          'upper=[0.0088623, 0.0088623]}]')
# The n = 2 mode started by a velocity field u = 2 x, v = -2 y (1/s): 0.02 m/s at the
# surface, an amplitude of about 8.5 % of R
MODE2 = ('blocks=[{shape="circle", centre=[0.0, 0.0], radius=0.01, '
         'velocity=["2*x", "-2*y"]}]')


def _run(tmp, *sets):
    c = load_case(CASE, sets)
    run_case(c, tmp, threads=1, overwrite=True)
    return Run(tmp)


def _centred(frame):
    x = np.asarray(frame.points[:, :2], dtype=np.float64)
    return x - x.mean(axis=0)


def radius(n: int, dx: float = DX) -> float:
    """The drop's radius from its area: n particles of dx^2 each."""
    return math.sqrt(n * dx * dx / math.pi)


def laplace_ratio(run: Run, k: int, dx: float = DX) -> float:
    """Frame k's mean pressure within R / 2 of the centre over sigma / R."""
    f = run.frame(k)
    x = _centred(f)
    r_drop = radius(x.shape[0], dx)
    inner = np.sqrt((x * x).sum(axis=1)) < 0.5 * r_drop
    return float(np.asarray(f.fields["pressure"])[inner].mean()) / (SIGMA / r_drop)


def period(run: Run) -> tuple[float, np.ndarray]:
    """The n = 2 mode's period from the ellipticity's zero crossings (twice their mean
    spacing), and the crossings."""
    t = np.asarray(run.times)
    e = np.array([ellipticity(_centred(run.frame(k))) for k in range(t.size)])
    i = np.nonzero(np.sign(e[1:]) != np.sign(e[:-1]))[0]
    crossings = t[i] - e[i] * (t[i + 1] - t[i]) / (e[i + 1] - e[i])
    return 2.0 * float(np.mean(np.diff(crossings))) if crossings.size > 1 else math.nan, \
        crossings


def rayleigh_period(n_particles: int, dx: float = DX, mode: int = 2) -> float:
    """2 pi / omega, omega^2 = n (n^2 - 1) sigma / (rho R^3) (Rayleigh, 2D)."""
    r_drop = radius(n_particles, dx)
    return 2 * math.pi / math.sqrt(mode * (mode * mode - 1) * SIGMA / (RHO * r_drop ** 3))


def aspect(x: np.ndarray) -> float:
    """Largest over smallest width of the particle cloud over 8 directions, each width
    from the fourth moment of the positions projected on it, 2 (8 <p^4>)^(1/4) (a disc of
    radius R: 2 R; a square: sqrt(80 / 60)^(1/2) = 1.075 wider along its diagonals than
    along its sides). Not the second moments: those of a square are isotropic already."""
    w = [(np.mean((x @ np.array([math.cos(a), math.sin(a)])) ** 4)) ** 0.25
         for a in np.arange(8) * math.pi / 8]
    return max(w) / min(w)


def ellipticity(x: np.ndarray) -> float:
    """(<x^2> - <y^2>) / (<x^2> + <y^2>): the n = 2 mode's amplitude (signed)."""
    c = np.cov(x.T)
    return float((c[0, 0] - c[1, 1]) / (c[0, 0] + c[1, 1]))


# -- the drop at rest: Laplace ------------------------------------------------------------------
@pytest.fixture(scope="module")
def resting(tmp_path_factory):
    """To t = 0.1 s with the velocity damped (viscosity.dissipation, 200 1/s): the start's
    sound waves (the drop's breathing, period 18 ms) gone, the drop at rest."""
    return _run(tmp_path_factory.mktemp("st") / "rest", "viscosity.dissipation.rate=200",
                "output.every=0.025")


def test_laplace_jump_inside_a_resting_drop(resting):
    """The mean pressure within R / 2 of the centre is sigma / R within 10 % (measured
    +1.1 %; at R = 20 dx and 25 dx 0.0 % and -0.4 %: postprocess/surface_tension_study.py),
    steady over the last frames."""
    for k in (-2, -1):
        ratio = laplace_ratio(resting, k)
        assert ratio == pytest.approx(1.0, rel=0.10), (resting.times[k], ratio)


SPHERE = """
[domain]
dimension = 3
lower = [-0.02, -0.02, -0.02]
upper = [0.02, 0.02, 0.02]
[particles]
dx = 0.00125
h_over_dx = 3.0
density = "continuity"
[fluid]
c0 = 1.5
[viscosity.laminar]
nu = 1e-4
[viscosity.dissipation]
rate = 200.0
[surface_tension]
enabled = true
sigma = 0.0728
[forces]
gravity = [0.0, 0.0, 0.0]
[container]
enabled = false
[time]
end = 0.1
[output]
every = 0.05
[[blocks]]
shape = "sphere"
centre = [0.0, 0.0, 0.0]
radius = 0.01
"""


def test_laplace_jump_inside_a_resting_3d_drop(tmp_path):
    """3D: two curvatures, the jump 2 sigma / R, within 10 % at R = 8 dx (2 146 particles;
    measured +3.7 % at t = 0.1 s, +4.3 % at 0.15 s)."""
    run_case(load_case_text(SPHERE, "sphere.toml"), tmp_path / "run", threads=1,
             overwrite=True)
    f = Run(tmp_path / "run").frame(-1)
    x = f.points - f.points.mean(axis=0)
    r = np.sqrt((x * x).sum(axis=1))
    r_drop = (3 * x.shape[0] * 0.00125 ** 3 / (4 * math.pi)) ** (1 / 3)
    p = float(np.asarray(f.fields["pressure"])[r < 0.5 * r_drop].mean())
    assert p == pytest.approx(2 * SIGMA / r_drop, rel=0.10)


# -- a square relaxes into a circle ---------------------------------------------------------------
def test_square_relaxes_into_a_circle(tmp_path):
    """From the square (aspect 1.075) to within 2 % of a circle by t = 0.3 s (8 capillary
    times sqrt(rho R^3 / sigma)); velocity damped at 50 1/s. Measured 1.0017 (1.0004 and
    1.0013 at R = 20 dx and 25 dx). Without surface tension it stays at 1.075."""
    run = _run(tmp_path / "sq", SQUARE, "viscosity.dissipation.rate=50", "time.end=0.3",
               "output.every=0.1")
    assert aspect(_centred(run.frame(0))) > 1.07
    for k in (-2, -1):
        assert aspect(_centred(run.frame(k))) < 1.02, run.times[k]


# -- the second mode: Rayleigh's period -----------------------------------------------------------
def test_mode_2_oscillates_with_rayleighs_period(tmp_path):
    """The ellipticity's zero crossings after the first give the period within 10 % of
    2 pi / omega, omega^2 = 6 sigma / (rho R^3) (0.301 s; measured +1.8 %, and +3.6 %,
    +3.7 % at R = 20 dx and 25 dx), the mode underdamped (it changes sign three times:
    laminar nu = 1e-4), and the total momentum conserved."""
    run = _run(tmp_path / "osc", MODE2, "time.end=0.5", "output.every=0.005")
    measured, crossings = period(run)
    assert crossings.size >= 3, crossings
    expected = rayleigh_period(run.frame(0).points.shape[0])
    assert measured == pytest.approx(expected, rel=0.10), (measured, expected, crossings)
    # Linear momentum (equal masses: the mean velocity) kept to round-off, the net of the
    # per-particle force removed (without: it drifts to 4e-3 m/s by t = 0.5 s).
    v0 = np.asarray(run.frame(0).fields["velocity"]).mean(axis=0)
    for k in range(1, len(run.times)):
        v = np.asarray(run.frame(k).fields["velocity"]).mean(axis=0)
        assert np.abs(v - v0).max() < 1e-12, (run.times[k], v, v0)


# -- the time step ----------------------------------------------------------------------------------
def test_capillary_limit_sets_the_step_when_smallest():
    """sigma = 20 N/m: sqrt(rho h^3 / (2 pi sigma)) = 1.17e-4 s, below the CFL limit
    (2e-4 s) and, with time.force = 1, the force limit (3.5e-4 s at the first step; with
    the default 0.25 the force limit, 8.8e-5 s, is the smaller: both scale as sigma^-1/2):
    the run's first step is the capillary one; without surface tension the limit is
    absent."""
    case = load_case(CASE, ["surface_tension.sigma=20.0", "time.force=1.0"])
    model = derive(case)
    cap = capillary_dt(RHO, model.h, 20.0)
    assert cap == pytest.approx(math.sqrt(RHO * model.h ** 3 / (2 * math.pi * 20.0)))
    assert cap < 0.25 * model.h / model.c0
    assert model.dt_max == pytest.approx(cap)
    init = initial_state(case, model.bodies, model.hydrostatics)
    solver = SCHEMES["wcsph"].build(case, model, init, 1)
    solver.step()
    assert solver.dt == pytest.approx(cap, rel=1e-12)
    lim = dt_limits(model.h, model.c0, 0.0, 0.0, model.nu_eff, 0.25, 0.25, 0.125,
                    sigma=20.0, rho0=RHO)
    assert lim["capillary"] == pytest.approx(cap)
    off = derive(load_case(CASE, ["surface_tension.enabled=false"]))
    assert "capillary" not in dt_limits(off.h, off.c0, 0.0, 0.0, off.nu_eff, 0.25, 0.25,
                                        0.125, sigma=off.surface_tension, rho0=RHO)
    assert off.dt_max == pytest.approx(0.25 * off.h / off.c0)


def test_check_reports_the_capillary_limit_and_the_model():
    """`sphcli check` estimates dt with the capillary limit and lists the model."""
    import json
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "sphcli", "check", str(CASE), "--json",
                           "--set", "surface_tension.sigma=20.0"], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    h = r["h"]
    assert r["dt_limits"]["capillary"] == pytest.approx(capillary_dt(RHO, h, 20.0))
    assert r["dt"] == pytest.approx(r["dt_limits"]["capillary"])
    assert r["models"]["surface tension"] == "csf(sigma=20 N/m)"
    assert not any("surface_tension" in w for w in r["warnings"]), r["warnings"]


@pytest.mark.parametrize("sets,what", [
    (["density_diffusion.enabled=true"], "density_diffusion.enabled = true"),
    (['particles.density="mass"'], 'particles.density = "mass"')])
def test_check_warns_of_an_unvalidated_density(sets, what):
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "sphcli", "check", str(CASE), "--json"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    warnings = json.loads(proc.stdout)["warnings"]
    assert any(w.startswith(f"surface_tension with {what}:") for w in warnings), warnings


# -- keys --------------------------------------------------------------------------------------------
def test_laplace_jump_with_dfsph():
    """The same drop with the incompressible scheme (solver.scheme = "dfsph": the csf force
    on DFSPH's lists, a non-pressure acceleration the density solve balances), summation
    density, its capillary oscillation damped by a laminar nu = 1e-3 (DFSPH has no
    dissipation term): the mean pressure within R / 2 is sigma / R within 10 % at t = 0.175
    and 0.2 s (measured 1.001 and 1.006; undamped, nu = 1e-4, it still swings between 1.1
    and 1.7 at t = 0.1 s). The capillary limit is among DFSPH's time-step limits."""
    import tempfile

    from sphcli.report import check_report

    sets = ('solver.scheme="dfsph"', 'particles.density="mass"', "viscosity.laminar.nu=1e-3",
            "time.end=0.2", "output.every=0.025")
    run = _run(Path(tempfile.mkdtemp(prefix="st-dfsph-")) / "d", *sets)
    for k in (-2, -1):
        ratio = laplace_ratio(run, k)
        assert ratio == pytest.approx(1.0, rel=0.10), (run.times[k], ratio)
    lim = check_report(load_case(CASE, sets))["dt_limits"]
    assert lim["capillary"] == pytest.approx(math.sqrt(1000.0 * (3 * DX / 2) ** 3
                                                       / (2 * math.pi * SIGMA)), rel=1e-12)


@pytest.mark.parametrize("key,value", [("surface_tension.sigma", "0.0"),
                                       ("surface_tension.sigma", "-1.0"),
                                       ("surface_tension.model", '"akinci"')])
def test_bad_values_refused_naming_the_key(key, value):
    with pytest.raises(CaseError) as e:
        load_case(CASE, [f"{key}={value}"])
    assert key in str(e.value), str(e.value)


def test_too_few_neighbours_refused_naming_the_keys(tmp_path):
    """H < 3 dx: refused when the model is derived (as `sphcli check` and `run` do), the
    message naming both keys; the CLI exits 2."""
    import subprocess
    import sys

    with pytest.raises(ModelError) as e:
        derive(load_case(CASE, ["particles.h_over_dx=2.6"]))
    msg = str(e.value)
    assert msg.startswith("surface_tension.enabled:") and "particles.h_over_dx >= 3" in msg
    proc = subprocess.run([sys.executable, "-m", "sphcli", "check", str(CASE), "--set",
                           "particles.h_over_dx=2.0"], capture_output=True, text=True)
    assert proc.returncode == 2 and "surface_tension.enabled" in proc.stderr, proc.stderr
    derive(load_case(CASE, ["particles.h_over_dx=2.0", "surface_tension.enabled=false"]))


def test_disabled_is_off_in_the_model_and_the_passes():
    """Off (the default): no sigma, no capillary pass in what a run compiles and calls."""
    from sphcli.passes import Passes

    m = derive(load_case(CASE, ["surface_tension.enabled=false"]))
    assert m.surface_tension == 0.0 and m.surface_tension_coeff == 0.0
    used = Passes(m, 4, walls=False).used()
    assert not any(u.startswith(("curvature", "surface_tension", "shift")) for u in used)
    on = Passes(derive(load_case(CASE)), 4, walls=False).used()
    assert "curvature_half" in on and "shift_half" in on


# -- the calibration ------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kappa", [2.0, 3.0])
@pytest.mark.parametrize("kernel", ["wendland_c2", "cubic_spline", "lucy"])
def test_csf_calibration_is_the_missing_half(kernel, dim, kappa):
    """The colour gradient of a liquid alone integrates across its surface to 1/2 (the
    colour falls from 1 to 1/2 within it): the normalisation is 2 in the continuum, within
    a few % on a lattice (measured 1.92-2.05 for these kernels; kernels whose outer
    layers fall under the filter, e.g. Wendland C4 at H = 2 dx, read 2.3)."""
    assert csf_normalisation(kernel, dim, kappa, 1.0, 1.0) == pytest.approx(2.0,
                                                                                    rel=0.05)
    assert set(SURFACE_TENSION_MODELS) == {"csf"}


def _accelerations(*sets, threads=1):
    case = load_case(CASE, sets)
    model = derive(case)
    init = initial_state(case, model.bodies, model.hydrostatics)
    solver = SCHEMES["wcsph"].build(case, model, init, threads)
    solver.compute()
    return solver.by_id(solver.acc).copy(), solver.by_id(solver.pos)


def test_half_and_full_search_give_the_same_force():
    """The curvature pass's two drivers (half lists with scatter, full lists gathering)
    agree to round-off, and so do 1 and 2 threads; the force points inwards at the surface (at most of its particles:
    the lattice's staircase has concave steps) and is nil deep inside."""
    a_half, pos = _accelerations()
    a_full, _ = _accelerations('particles.search="full"')
    a_two, _ = _accelerations(threads=2)
    scale = float(np.abs(a_half).max())
    assert scale > 0.0
    assert np.abs(a_half - a_full).max() < 1e-9 * scale
    assert np.abs(a_half - a_two).max() < 1e-9 * scale  # the slab phases: no races
    x = pos - pos.mean(axis=1, keepdims=True)
    r = np.sqrt((x * x).sum(axis=0))
    outer = r > r.max() - 0.0008
    radial = (a_half * x).sum(axis=0)[outer]
    assert radial.sum() < 0.0 and (radial < 0.0).mean() > 0.8, radial  # inwards
    deep = r < r.max() - 3 * 0.0024
    assert np.abs(a_half[:, deep]).max() == 0.0  # no reliable normals there


@pytest.mark.slow
def test_finer_drop_keeps_the_three_bounds(tmp_path):
    """R = 25 dx (make test-slow; about 15 s warm): the same three bounds (measured: Laplace
    -0.4 %, aspect 1.0013, period +3.7 %)."""
    dx = 0.0004
    rest = _run(tmp_path / "rest", f"particles.dx={dx}", "viscosity.dissipation.rate=200",
                "output.every=0.025")
    assert laplace_ratio(rest, -1, dx) == pytest.approx(1.0, rel=0.10)
    sq = _run(tmp_path / "sq", f"particles.dx={dx}", SQUARE,
              "viscosity.dissipation.rate=50", "time.end=0.3", "output.every=0.1")
    assert aspect(_centred(sq.frame(-1))) < 1.02
    osc = _run(tmp_path / "osc", f"particles.dx={dx}", MODE2, "time.end=0.5",
               "output.every=0.005")
    measured, crossings = period(osc)
    assert crossings.size >= 3, crossings
    expected = rayleigh_period(osc.frame(0).points.shape[0], dx)
    assert measured == pytest.approx(expected, rel=0.10)
