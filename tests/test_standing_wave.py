"""The standing-wave benchmark's pieces (sphcli.validation.standing_wave): linear theory's
period, the period and damping read off a signal, the initial velocity field; the benchmark
itself (two runs, ~1 min) is marked slow."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from sphcli.case import load_case
from sphcli.report import check_report
from sphcli.state import initial_particles
from sphcli.validation.standing_wave import (
    GAP_BOUND,
    PERIOD_BOUND,
    TANKS,
    crossing_period,
    damped_sine_fit,
    linear_omega,
    linear_period,
    measure,
    zero_crossings,
)
from sphcli.velocity_fields import VELOCITY_FIELDS
from timeouts import scaled


def test_linear_theory_matches_the_reference_table():
    # sphcli/data/reference/analytic.md: L = 1.73 m, h = 0.6 m gives T1 = 1.66779 s,
    # T2 = 1.06620 s.
    assert linear_period(1.73, 0.6) == pytest.approx(1.66779, abs=5e-5)
    assert linear_period(1.73, 0.6, mode=2) == pytest.approx(1.06620, abs=5e-5)


def test_linear_theory_limits():
    # Deep water: omega^2 = g k; shallow water: omega = k sqrt(g h).
    k = math.pi / 1.0
    assert linear_omega(1.0, 50.0) == pytest.approx(math.sqrt(9.81 * k), rel=1e-12)
    assert linear_omega(1.0, 1e-4) == pytest.approx(k * math.sqrt(9.81e-4), rel=1e-6)


def test_the_tanks_are_deep_and_shallow():
    kh = {t.key: math.pi / t.length * t.depth for t in TANKS}
    assert kh["deep"] >= 2.0 and kh["shallow"] <= 0.6


def _signal(T=0.8, gamma=0.1, a=0.004, offset=0.3, noise=3e-4, dt=0.01, end=2.5, seed=1):
    t = np.arange(0.0, end + dt / 2, dt)
    rng = np.random.default_rng(seed)
    s = a * np.exp(-gamma * t) * np.sin(2 * math.pi * t / T) + offset
    return t, s + noise * rng.standard_normal(t.size)


def test_zero_crossings_interpolate():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    s = np.array([-1.0, 1.0, 3.0, -1.0])
    assert zero_crossings(t, s) == pytest.approx([0.5, 2.75])


def test_period_and_damping_of_a_noisy_damped_sine():
    # 3 periods, noise 7.5 % of the amplitude (what the gauges show), an offset: the fit
    # recovers T to 0.2 % (a tenth of the bound) and gamma to 20 %.
    t, s = _signal()
    fit = damped_sine_fit(t, s, 2 * math.pi / 0.85)  # a guess 6 % off
    assert fit.period == pytest.approx(0.8, rel=2e-3)
    assert fit.gamma == pytest.approx(0.1, rel=0.2)
    assert fit.amplitude == pytest.approx(0.004, rel=0.05)
    assert fit.offset == pytest.approx(0.3, abs=1e-4)
    assert crossing_period(t, s) == pytest.approx(0.8, rel=5e-3)


def test_a_period_5_percent_short_is_measured_so():
    T0 = linear_period(0.5, 0.35)
    t, s = _signal(T=0.95 * T0, offset=0.0)
    m = measure(t, s, 0.5, 0.35)
    assert m.error == pytest.approx(-0.05, abs=2e-3)
    assert abs(m.error) > PERIOD_BOUND
    assert m.damping_ratio == pytest.approx(0.1 / (2 * math.pi / (0.95 * T0)), rel=0.2)


def test_the_fit_refuses_too_few_samples():
    with pytest.raises(ValueError, match="too few"):
        damped_sine_fit(np.arange(5.0), np.zeros(5), 1.0)


def test_no_crossings_no_period():
    assert math.isnan(crossing_period(np.arange(10.0), np.arange(10.0) ** 2))


def test_standing_wave_field_is_linear_theory():
    # Incompressible and irrotational, no flow through the walls and floor, and the surface
    # rising as U cos(k x): finite differences of the field.
    case = load_case(_case("deep"))
    b = case.blocks[0]
    f = VELOCITY_FIELDS["standing_wave"].func
    k = 2 * math.pi / b.wavelength
    x = np.array([[0.1, 0.23, 0.41], [0.05, 0.2, 0.349]])
    e = 1e-6
    d = {}
    for ax in (0, 1):
        xp, xm = x.copy(), x.copy()
        xp[ax] += e
        xm[ax] -= e
        d[ax] = (f(xp, b) - f(xm, b)) / (2 * e)
    assert np.abs(d[0][0] + d[1][1]).max() < 1e-6  # div v = 0
    assert np.abs(d[0][1] - d[1][0]).max() < 1e-6  # curl v = 0
    walls = np.array([[0.0, 0.5, 0.2], [0.1, 0.2, 0.0]])
    v = f(walls, b)
    assert abs(v[0, 0]) < 1e-12 and abs(v[0, 1]) < 1e-12 and abs(v[1, 2]) < 1e-12
    top = np.array([[0.0, 0.1, 0.3], [0.35, 0.35, 0.35]])
    assert f(top, b)[1] == pytest.approx(b.amplitude * np.cos(k * top[0]))


def _case(key):
    from sphcli.data import cases_dir

    return cases_dir() / next(t for t in TANKS if t.key == key).case


@pytest.mark.parametrize("key", ["deep", "shallow"])
def test_tank_case_amplitude_and_mach(key):
    tank = next(t for t in TANKS if t.key == key)
    case = load_case(_case(key))
    b = case.blocks[0]
    assert b.upper[1] - b.lower[1] == pytest.approx(tank.depth)
    assert b.upper[0] - b.lower[0] == pytest.approx(tank.length)
    assert b.wavelength == pytest.approx(2 * tank.length)
    # U = a omega to 0.1 %, a / h = 0.02.
    assert b.amplitude == pytest.approx(tank.amplitude * linear_omega(tank.length, tank.depth),
                                        rel=1e-3)
    assert tank.amplitude / tank.depth == pytest.approx(0.02, rel=0.01)
    # The flow's peak speed (U coth(k h), the check's initial speed) is below c0 / 10 and
    # the speed of the particles does not exceed it.
    r = check_report(case)
    peak = VELOCITY_FIELDS["standing_wave"].peak(b)
    assert peak == pytest.approx(b.amplitude / math.tanh(math.pi / tank.length * tank.depth))
    assert 10 * peak <= r["c0"] and r["blocks_rounded"] == {}
    _, vel, _ = initial_particles(case)
    assert np.linalg.norm(vel, axis=0).max() <= peak * (1 + 1e-12)
    # The shallow tank resolves its depth with at least 10 particles.
    assert tank.depth / case.particles.dx >= 10


@pytest.mark.slow  # the shallow tank at 50 particles per depth: ~10 min on 2 threads
def test_benchmark_holds_its_bounds(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphcli", "validate", "--only",
                           "standing_wave", "--out", str(tmp_path), "--threads", "2"],
                          capture_output=True, text=True, timeout=scaled(3600))
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())["benchmarks"]["standing_wave"]
    for key in ("deep", "shallow"):
        assert abs(m["metrics"][f"{key}_period_error"]) <= PERIOD_BOUND
        # The fit and the zero crossings agree: one clean mode.
        assert m["metrics"][f"{key}_estimator_gap"] <= GAP_BOUND


def test_study_plan_covers_the_grid_shipped_model_first():
    from sphcli.validation.standing_wave_study import SHIPPED, SHIPPED_DX, SPACINGS, plan

    p = plan()
    n_models = 2 * 2 * 2
    assert len(p) == len(set(p)) == n_models * sum(len(v) for v in SPACINGS.values())
    # Each tank's coarsest spacing first, the shipped model first at each spacing.
    assert p[0] == ("deep", max(SPACINGS["deep"]), *SHIPPED)
    assert all(p[k][2:] == SHIPPED for k in range(0, len(p), n_models))
    # Every spacing fills its tank exactly (no block rounding), the shallow tank has at
    # least 10 particles per depth, and the shipped cases are the shipped model.
    from sphcli.state import block_rounding

    for tank in TANKS:
        case = load_case(_case(tank.key))
        for dx in SPACINGS[tank.key]:
            c = load_case(_case(tank.key), (f"particles.dx={dx!r}",))
            assert block_rounding(c) == {}, (tank.key, dx)
            assert tank.depth / dx >= 10 - 1e-9
        assert case.particles.dx == SHIPPED_DX[tank.key]
        assert (case.particles.h_over_dx, case.particles.density) == (SHIPPED[0], SHIPPED[2])
        assert case.container.boundary_layers == 3 and case.container.slip == "free"
        assert case.density_diffusion.enabled


def test_study_overrides_load_for_every_model():
    from sphcli.validation.standing_wave_study import overrides, plan

    for tank, dx, hod, walls, dens in plan():
        c = load_case(_case(tank), overrides(dx, hod, walls, dens))
        assert (c.container.boundary_layers > 0) == (walls == "particles")
        assert c.density_diffusion.enabled == (dens == "continuity")


def test_study_table_keeps_a_runs_last_row():
    from sphcli.validation.standing_wave_study import latest, markdown

    base = {"tank": "deep", "dx": "0.0125", "h_over_dx": "2.0", "walls": "collision",
            "density": "mass", "particles_per_depth": "28.0", "wall_s": "17.0"}
    rows = [{**base, "status": "failed (2): x"},
            {**base, "status": "ok", "error_fit": "-0.0364", "error_crossings": "-0.031",
             "error_gauges": "-0.042", "damping_ratio": "0.0129"}]
    text = markdown(latest(rows))
    assert ("| deep | 0.0125 (28) | 2 | collision | mass | -3.64 % | -3.10 % | -4.20 % | "
            "0.0129 | | | 17 | |") in text and "failed" not in text


def test_study_refuses_other_overrides_in_the_same_folder(tmp_path, capsys):
    from sphcli.validation.standing_wave_study import main

    (tmp_path / "study.json").write_text('{"set": ["viscosity.monaghan.alpha=0.05"]}\n')
    with pytest.raises(SystemExit) as e:
        main(["--out", str(tmp_path), "--limit", "0"])
    assert e.value.code == 2 and "give it another --out" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--limit", "0", "--set",
                 "viscosity.monaghan.alpha=0.05"]) == 0
