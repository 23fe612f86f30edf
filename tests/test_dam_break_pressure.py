"""The dam-break wall-pressure benchmark (sphcli/validation/dam_break_pressure.py, Buchner
2002 and De Courcy et al. 2024): its measurements on signals whose answer is known, its
reference data, its case at a coarse resolution (the sensor sees the surge arrive), and
(slow) the full benchmark."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from sphcli.case import load_case
from sphcli.data import cases_dir
from sphcli.probes import sensor_geometry, trailing_mean
from sphcli.simulation import run_case
from sphcli.validation import dam_break_pressure as dbp
from sphcli.validation.common import Context, ValidationError

P_SCALE = dbp.RHO0 * dbp.G * dbp.H
T_SCALE = math.sqrt(dbp.G / dbp.H)


def test_arrival_and_first_peak_of_a_known_signal():
    # 0 until t* = 2.5, a ramp to 1 at 2.7, then 0.5; one spike to 3 at 3.5 (later than the
    # peak window of 1.0); a signal that never reaches 0.1 has no arrival.
    t = np.round(np.arange(0.0, 5.0, 0.01), 10)
    p = np.interp(t, [0.0, 2.5, 2.7, 2.8, 5.0], [0.0, 0.0, 1.0, 0.5, 0.5])
    p[t == 3.6] = 3.0
    assert dbp.arrival(t, p) == pytest.approx(2.52, abs=1e-9)  # 2.5 + 0.1 x 0.2
    assert dbp.first_peak(t, p, 2.52) == pytest.approx((2.7, 1.0))
    assert dbp.first_peak(t, p, 2.52, window=1.2)[1] == 3.0
    assert math.isnan(dbp.arrival(t, 0.03 * p))  # its spike 0.09 too
    assert all(math.isnan(v) for v in dbp.first_peak(t, p, float("nan")))


def write_probes(path, t, sensors: dict[str, np.ndarray]):
    """A probes.csv as the case's sensors write it: raw and moving-averaged pressure (Pa)."""
    cols = ["time", "step"]
    for s in sensors:
        cols += [f"{s}.pressure", f"{s}.pressure_avg"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        avg = {s: trailing_mean(t, p, dbp.AVERAGE) for s, p in sensors.items()}
        for k in range(t.size):
            row = [t[k], k]
            for s, p in sensors.items():
                row += [p[k], avg[s][k]]
            w.writerow(row)


def reference_run(t):
    """Every sensor's reference curve as a run's raw reading (Pa) at the times t (s)."""
    return {s: np.interp(t * T_SCALE, *dbp.reference(s), left=0.0) * P_SCALE
            for s in dbp.SENSORS}


def test_the_references_measured_as_a_run_match_themselves(tmp_path):
    """The references' own curves written as a run's sensors (sampled every 1 ms, averaged
    as the case does): every ratio to the reference is 1, to the sampling (arrival: half a
    sample where the rise is steep; peak: the averaged curve on two time grids, 1 %), and
    the curve error is small against p* of order 1."""
    t = np.arange(0.0, 1.85, 0.001)
    sensors = reference_run(t)
    write_probes(tmp_path / "probes.csv", t, sensors)
    m, series = dbp.measure(tmp_path)
    assert m["P1_arrival_ref"] == pytest.approx(2.478, abs=0.002)  # the data's own
    assert m["P1_peak_ref"] == pytest.approx(0.68, abs=0.01)  # 0.687 raw, averaged over 0.1
    # the converged 2D solution: its first averaged peaks fall with height, and at P1's
    # height it reads less than half the experiment (why P1's peak is not bounded)
    peaks = [m[f"{s}_peak_ref"] for s in ("S6", "S30", "S60", "S160")]
    assert peaks == sorted(peaks, reverse=True) and peaks[0] > 2.0
    assert m["S160_peak_ref"] < 0.5 * m["P1_peak_ref"]
    for s in dbp.SENSORS:
        # half a sample (0.002 in t*) where the curve is steep; at S160 it rises slowly and
        # its digitised points wiggle about 0.1 between the 1 ms samples (0.02 in t*)
        assert m[f"{s}_arrival_ratio"] == pytest.approx(1.0, abs=0.01 if s == "S160"
                                                        else 0.002), s
        assert m[f"{s}_peak_ratio"] == pytest.approx(1.0, abs=0.01), s
        assert m[f"{s}_curve_error"] < 0.01, s
    # a run that arrives 0.1 later is measured so, and one that reads 20 % high
    late = {s: np.interp(t - 0.1 / T_SCALE, t, p, left=0.0) for s, p in sensors.items()}
    write_probes(tmp_path / "probes.csv", t, late)
    lm = dbp.measure(tmp_path)[0]
    for s in dbp.SENSORS:
        assert lm[f"{s}_arrival"] == pytest.approx(m[f"{s}_arrival"] + 0.1, abs=0.004), s
    write_probes(tmp_path / "probes.csv", t, {s: 1.2 * p for s, p in sensors.items()})
    hm = dbp.measure(tmp_path)[0]
    for s in dbp.SENSORS:
        # S160's load rises through the whole window (its "first peak" is the reading t* 1
        # after the arrival), and the scaled curve arrives earlier: 0.175 there
        assert hm[f"{s}_peak_ratio"] == pytest.approx(1.2, abs=0.03 if s == "S160"
                                                      else 0.01), s
        assert hm[f"{s}_curve_error"] > max(0.01, 5 * m[f"{s}_curve_error"]), s


def test_noise_is_the_scatter_about_the_average_and_its_ratio_is_bounded(tmp_path):
    """A smooth reading's noise is the metric's take of its own rise (none where the load
    builds gently); the same with +-a alternating from one 1 ms sample to the next after
    its arrival has noise close to hypot(a, that) (the moving average cancels it); the ratio to the
    earlier defaults' noise is what the bound takes (at most 0.5)."""
    t = np.arange(0.0, 1.85, 0.001)
    smooth = reference_run(t)
    write_probes(tmp_path / "probes.csv", t, smooth)
    quiet = dbp.measure(tmp_path)[0]
    a = 0.3
    sign = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    noisy = {s: p + np.where(t * T_SCALE >= quiet[f"{s}_arrival"], a * P_SCALE * sign, 0.0)
             for s, p in smooth.items()}
    write_probes(tmp_path / "probes.csv", t, noisy)
    loud = dbp.measure(tmp_path)[0]
    for s in dbp.SENSORS:
        # the smooth reading's noise is the reference's own (its impact's rise)
        assert quiet[f"{s}_noise"] == pytest.approx(quiet[f"{s}_noise_ref"], abs=0.01), s
        assert loud[f"{s}_noise"] == pytest.approx(math.hypot(a, quiet[f"{s}_noise"]),
                                                   rel=0.1), s
    for s in ("S160", "P1", "P2"):  # no impact spike: the metric is noise there
        assert quiet[f"{s}_noise"] < 0.06, s
    assert quiet["S6_noise"] > 0.3  # the impact's rise at 6 mm
    r = dbp.noise_ratios(quiet, loud)
    checks = {b.metric: b for b in dbp.bounds()}
    for s in ("S160", "P1"):
        assert checks[f"{s}_noise_ratio"].check(r[f"{s}_noise_ratio"]), s
        assert not checks[f"{s}_noise_ratio"].check(dbp.noise_ratios(loud, quiet)[
            f"{s}_noise_ratio"]), s


def test_bounds_are_the_issues_on_the_converged_solution_and_the_noise():
    got = {b.metric: (b.lo, b.hi) for b in dbp.bounds()}
    for s in ("S6", "S30", "S60", "S160"):
        assert got.pop(f"{s}_arrival_ratio") == (0.95, 1.05)
        assert got.pop(f"{s}_peak_ratio") == (0.80, 1.20)
    assert got == {"S160_noise_ratio": (None, 0.5), "P1_noise_ratio": (None, 0.5),
                   "P2_arrival_ratio": (0.95, 1.05)}


def test_missing_reference_data_is_an_error(monkeypatch, tmp_path):
    from sphcli import data

    monkeypatch.setattr(data, "reference_file", lambda name: tmp_path / name)
    with pytest.raises(ValidationError, match="De Courcy et al. \\(2024\\) reference data"):
        dbp.reference("S60")
    with pytest.raises(ValidationError, match="Buchner \\(2002\\) reference data"):
        dbp.reference("P1")


def test_measure_refuses_a_run_without_the_averaged_sensor(tmp_path):
    (tmp_path / "probes.csv").write_text("time,step,P1.pressure\n0.0,0,0.0\n")
    with pytest.raises(ValidationError, match="no S6.pressure_avg column"):
        dbp.measure(tmp_path)


def test_study_variants_load_and_place_the_sensors_on_the_tank():
    # Each variant of the study is a valid case, and the sensors find the tank's right wall
    # (normal -x) at their heights whatever the walls are made of; the earlier defaults
    # are collision walls, mass summation and H = 2 dx.
    for label, sets in dbp.VARIANTS.items():
        c = load_case(cases_dir() / dbp.CASE, dbp.overrides(0.02, 0.1, sets))
        assert sorted(p.name for p in c.probes) == sorted(dbp.SENSORS), label
        for p in c.probes:
            centre, n = sensor_geometry(c, p)
            np.testing.assert_allclose(n, [-1.0, 0.0], atol=1e-12, err_msg=label)
            np.testing.assert_allclose(centre, [dbp.TANK, dbp.SENSORS[p.name].y], atol=1e-12)
    old = load_case(cases_dir() / dbp.CASE, dbp.overrides(0.02, 0.1, dbp.OLD_MODEL))
    assert (old.container.boundary_layers, old.particles.density, old.particles.h_over_dx,
            old.density_diffusion.enabled) == (0, "mass", 2.0, False)
    shipped = load_case(cases_dir() / dbp.CASE, dbp.overrides(0.02, 0.1))
    assert (shipped.container.boundary_layers, shipped.container.slip,
            shipped.particles.density, shipped.density_diffusion.enabled) == (
                3, "free", "continuity", True)


def test_coarse_run_sensor_sees_the_surge_arrive(tmp_path):
    """dx = 0.02 m (H / 30, 1 800 particles) to t* = 3.2: every sensor reads 0 (dry, not
    NaN) while the surge travels (the front needs t* > 2 to cross the 3.4 H to the wall: it
    is slower than Ritter's 2 sqrt(g H), which would take 1.7), then the wall is loaded:
    S30, 3 cm above the floor, takes an impact of order rho g H (the converged solution's
    first averaged peak there is 1.78); P2, at 0.584 m, stays unloaded. An average column is the
    trailing mean of its raw one."""
    c = load_case(cases_dir() / dbp.CASE, dbp.overrides(0.02, 0.8))
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    w = float(dbp.t_star(dbp.AVERAGE))
    for name in dbp.SENSORS:
        s = dbp.sensor_series(tmp_path / "run", name)
        assert np.all(np.isfinite(s.raw)) and np.all(s.raw[s.t < 2.0] == 0.0), name
        np.testing.assert_allclose(s.smooth, trailing_mean(s.t, s.raw, w),
                                   atol=1e-9 * max(s.raw.max(), 1.0), err_msg=name)
    s = dbp.sensor_series(tmp_path / "run", "S30")
    assert 2.0 < dbp.arrival(s.t, s.raw) < 3.2
    assert s.raw.max() > 1.0  # an impact, not a trickle
    # the sheet that climbs the wall wets P2 but does not load it (the experiment's P2
    # is loaded at t* = 4.85)
    assert dbp.sensor_series(tmp_path / "run", "P2").raw.max() < dbp.ARRIVAL


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The full benchmark (dx = 0.01 m, H / 60, to t* = 7.1, and the earlier defaults the
    same; about 3 minutes at one thread)."""
    out = tmp_path_factory.mktemp("pressure")
    return out, dbp.run(Context(out, quick=False, threads=1))


@pytest.mark.slow
def test_full_benchmark_runs_and_reports(full):
    """Its metrics are finite, its plot and bounds there; whether the bounds hold is the
    next test's."""
    out, r = full
    for k in ("P1_arrival", "P1_arrival_ratio", "P1_peak", "P1_peak_ratio", "P1_noise"):
        assert math.isfinite(r.metrics[k]), k
    assert (out / r.plots[0]).stat().st_size > 10_000
    assert [b.metric for b in r.bounds] == [b.metric for b in dbp.bounds()]
    for s in dbp.SENSORS:
        assert math.isfinite(r.metrics[f"{s}_noise_ratio"]), s


@pytest.mark.slow
def test_full_benchmark_holds_its_bounds(full):
    _, r = full
    assert r.passed, {b.metric: (v, ok) for b, v, ok in r.checks()}


def test_registered_in_the_full_suite_only():
    from sphcli.validation.runner import BENCHMARKS, quick_benchmarks

    assert BENCHMARKS[dbp.NAME] is dbp and dbp.NAME not in quick_benchmarks()
    assert list(quick_benchmarks()) == [n for n in BENCHMARKS if n != dbp.NAME]


def test_study_reports_a_variant_that_blows_up(tmp_path, monkeypatch):
    # A variant whose run fails after writing samples (a blow-up): its row says so, measured
    # on those samples, and the other variant still counts. The runs are stand-ins that
    # write the references' own curves (as in the test above).
    t = np.arange(0.0, 1.2, 0.001)
    curves = reference_run(t)

    def fake_run(self, name, case, *sets):
        run_dir = self.work / name
        run_dir.mkdir(parents=True)
        write_probes(run_dir / "probes.csv", t, curves)
        if "time.dt=1.0" in sets:
            raise ValidationError(f"run {name} (cases/{case}): blow-up at step 7, t = 0.5 s")
        from sphcli.validation.common import RunRecord
        self.runs[name] = RunRecord(name, case, sets, run_dir, 1.0, 100, 10)
        return run_dir

    monkeypatch.setattr(Context, "run", fake_run)
    ctx = Context(tmp_path, threads=1)
    rows, out = dbp.study(ctx, 0.04, 0.3, {"defaults": (), "too long a step": ("time.dt=1.0",)})
    assert rows[0][0] == "defaults" and rows[0][2] == 100
    assert rows[1][0].startswith("too long a step (failed: blow-up at step 7") and rows[1][2] == "-"
    assert out["too long a step"]["P1_arrival_ratio"] == pytest.approx(1.0, abs=0.002)
    assert (tmp_path / "dam_break_pressure_study_dx0.04.png").is_file()
