"""The dam-break wall-pressure benchmark (sphcli/validation/dam_break_pressure.py, Buchner
2002): its measurements on signals whose answer is known, its case at a coarse resolution
(the sensor sees the surge arrive), and (slow) the full benchmark."""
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


def test_the_experiment_measured_as_a_run_matches_itself(tmp_path):
    """The experiment's own curves written as a run's sensors (sampled every 1 ms, averaged
    as the case does): every ratio to the experiment is 1, to the sampling (arrival: half a
    sample, 0.002 in t* of 2.48; peak: the averaged curve on two time grids, 1 %)."""
    t = np.arange(0.0, 1.85, 0.001)
    sensors = {}
    for s in dbp.SENSORS:
        te, pe = dbp.experiment(s)
        sensors[s] = np.interp(t * T_SCALE, te, pe, left=0.0) * P_SCALE
    write_probes(tmp_path / "probes.csv", t, sensors)
    m, series = dbp.measure(tmp_path)
    assert m["P1_arrival_exp"] == pytest.approx(2.478, abs=0.002)  # the data's own
    assert m["P1_peak_exp"] == pytest.approx(0.68, abs=0.01)  # 0.687 raw, averaged over 0.1
    for s in dbp.SENSORS:
        assert m[f"{s}_arrival_ratio"] == pytest.approx(1.0, abs=0.002), s
        assert m[f"{s}_peak_ratio"] == pytest.approx(1.0, abs=0.01), s
    # a run that arrives 0.1 later is measured so, and one that reads 20 % high
    late = {s: np.interp(t - 0.1 / T_SCALE, t, p, left=0.0) for s, p in sensors.items()}
    write_probes(tmp_path / "probes.csv", t, late)
    assert dbp.measure(tmp_path)[0]["P1_arrival"] == pytest.approx(m["P1_arrival"] + 0.1,
                                                                   abs=0.004)
    write_probes(tmp_path / "probes.csv", t, {s: 1.2 * p for s, p in sensors.items()})
    assert dbp.measure(tmp_path)[0]["P1_peak_ratio"] == pytest.approx(1.2, abs=0.01)


def test_measure_refuses_a_run_without_the_averaged_sensor(tmp_path):
    (tmp_path / "probes.csv").write_text("time,step,P1.pressure\n0.0,0,0.0\n")
    with pytest.raises(ValidationError, match="no P1.pressure_avg column"):
        dbp.measure(tmp_path)


def test_study_variants_load_and_place_the_sensors_on_the_tank():
    # Each variant of the study is a valid case; with walls of boundary particles the tank
    # is a body, and the sensors find its right face (normal -x) at the same place.
    for label, sets in dbp.VARIANTS.items():
        c = load_case(cases_dir() / dbp.CASE,
                      dbp.overrides(0.02, 0.1, dbp.variant_overrides(sets, 0.02)))
        for p in c.probes:
            centre, n = sensor_geometry(c, p)
            np.testing.assert_allclose(n, [-1.0, 0.0], atol=1e-12, err_msg=label)
            np.testing.assert_allclose(centre, [dbp.TANK, dbp.SENSORS[p.name]], atol=1e-12)
    walls = load_case(cases_dir() / dbp.CASE,
                      dbp.overrides(0.02, 0.1, dbp.variant_overrides(("@walls=particles",),
                                                                     0.02)))
    assert not walls.container.enabled and walls.bodies[0].boundary_layers == 2
    with pytest.raises(ValidationError, match="allowed: collision, particles"):
        dbp.wall_overrides("slip", 0.02)


def test_coarse_run_sensor_sees_the_surge_arrive(tmp_path):
    """dx = 0.02 m (H / 30, 1 800 particles) to t* = 3.2: P1 reads 0 (dry, not NaN) while
    the surge travels (the front needs t* > 2 to cross the 3.4 H to the wall: it is slower
    than Ritter's 2 sqrt(g H), which would take 1.7), then the wall is loaded; its average
    column is the trailing mean of its raw one."""
    c = load_case(cases_dir() / dbp.CASE, dbp.overrides(0.02, 0.8))
    run_case(c, tmp_path / "run", threads=1, overwrite=True)
    s = dbp.sensor_series(tmp_path / "run", "P1")
    assert np.all(np.isfinite(s.raw))
    assert np.all(s.raw[s.t < 2.0] == 0.0)
    ta = dbp.arrival(s.t, s.raw)
    assert 2.0 < ta < 3.2
    assert s.raw.max() > 0.5  # an impact, not a trickle: p* of order 1
    np.testing.assert_allclose(s.smooth, trailing_mean(s.t, s.raw, float(dbp.t_star(
        dbp.AVERAGE))), atol=1e-9 * s.raw.max())


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The full benchmark (dx = 0.005 m, H / 120, to t* = 7.1; about 15 minutes at one
    thread)."""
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
    assert [b.metric for b in r.bounds] == ["P1_arrival_ratio", "P1_peak_ratio"]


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
    # write the experiment's own curves (as in the test above).
    t = np.arange(0.0, 1.2, 0.001)
    curves = {s: np.interp(t * T_SCALE, *dbp.experiment(s), left=0.0) * P_SCALE
              for s in dbp.SENSORS}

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
