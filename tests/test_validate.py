"""The validation suite (`sphcli validate --quick`): runs once for this module (about 40 s
on 2 cores) into a temporary folder; its report, plots and metrics.json are checked, and
every metric against a bound the physics sets (stated here, independently of the bounds
the suite itself carries, so that loosening those does not pass unnoticed)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sphcli.validation.dam_break_gate import arrival_times
from sphcli.validation.runner import BENCHMARKS, quick_benchmarks
from timeouts import scaled

PNG = b"\x89PNG\r\n\x1a\n"

# (benchmark, metric): (lowest, highest) allowed. Quick suite: 2D dam break at dx = 0.04 and
# 0.02 m, 3D at dx = 1/15 m, the gate at dx = 0.04 m.
RITTER = (None, 1.0)  # shallow water: no front outruns 2 sqrt(g h0), i.e. Z < 1 + 2T
BOUNDS = {
    # Instantaneous release vs Martin & Moyce (1952): it cannot trail the gate-released
    # experiment (5 % = the estimator's dx/2 and the table's reading); leading by more than
    # 20 % (SPH codes lead by 10-20 % at early T) is a front running too fast.
    **{("dam_break_2d", f"dx{dx}_front_ratio_min"): (0.95, None) for dx in ("0.04", "0.02")},
    **{("dam_break_2d", f"dx{dx}_front_ratio_max"): (None, 1.20) for dx in ("0.04", "0.02")},
    **{("dam_break_2d", f"dx{dx}_ritter_fraction"): RITTER for dx in ("0.04", "0.02")},
    # The residual column drains under gravity alone: within 10 % of the experiment, tau <= 2.
    **{("dam_break_2d", f"dx{dx}_height_ratio_min"): (0.90, None) for dx in ("0.04", "0.02")},
    **{("dam_break_2d", f"dx{dx}_height_ratio_max"): (None, 1.10) for dx in ("0.04", "0.02")},
    # 3D = the 2D case extruded between free-slip walls: the same flow, so the fronts agree to
    # the estimator's resolution (half a bin of 1/15 m on a front >= 1.2 m) and lattice noise.
    ("dam_break_3d", "dx0.06667_gap_3d_2d_max"): (None, 0.06),
    ("dam_break_3d", "dx0.06667_3d_front_ratio_min"): (0.90, None),  # 2D's, less one dx of 5 %
    ("dam_break_3d", "dx0.06667_3d_front_ratio_max"): (None, 1.20),
    ("dam_break_3d", "dx0.06667_3d_ritter_fraction"): RITTER,
    # The gate is a wall (nothing inside it); a gate faster than the column's free fall releases
    # it at once (the same front as the instantaneous release); the slower the gate, the more
    # the flow departs from the instantaneous one.
    **{("dam_break_gate", f"V{v}_penetrations_max"): (None, 0) for v in ("2", "4", "16")},
    **{("dam_break_gate", f"V{v}_ritter_fraction"): RITTER for v in ("2", "4", "16")},
    ("dam_break_gate", "V16_front_change"): (None, 0.02),
    ("dam_break_gate", "change_decreases_with_speed"): (1, None),  # 1: true, 0: false
    # Hydrostatic tank with walls of boundary particles: linear to 1-2 % of rho0 g H away from
    # the surface (Adami et al. 2012), at rest (< 1 % of sqrt(g H)), nothing through the walls.
    ("hydrostatic", "band_mean_error_max"): (None, 0.02),
    ("hydrostatic", "gauge_error_max"): (None, 0.02),
    ("hydrostatic", "max_speed_over_sqrt_gH"): (None, 0.01),
    ("hydrostatic", "penetrations_max"): (None, 0),
    # Start-up channel flows, 40 particles across: a wall half a spacing off moves the
    # Poiseuille centre line by ~2.5 % (bound 5 %, profile 2 % of u_max); Couette's linear
    # profile is exact for the SPH Laplacian (1 % of V0).
    ("poiseuille", "centre_error_max"): (None, 0.05),
    ("poiseuille", "l2_error_max"): (None, 0.02),
    ("couette", "centre_error_max"): (None, 0.01),
    ("couette", "l2_error_max"): (None, 0.01),
    # Standing wave, deep tank at 21 per depth (quick): linear theory's period to 2 % (the
    # nonlinear and compressibility corrections are well below 1 %), one clean mode (fit and
    # zero crossings within 1 %).
    ("standing_wave", "deep_abs_period_error"): (None, 0.02),
    ("standing_wave", "deep_estimator_gap"): (None, 0.01),
    # Taylor-Green at Re = 100, 50^2: decay rate within 10 % of 16 pi^2 nu (plain WCSPH is
    # +13 % to +48 % off); peak-speed and field errors (noise of a disordered particle set,
    # 3-5 % measured) under 10 %.
    ("taylor_green", "n50_decay_rate_error"): (-0.10, 0.10),
    ("taylor_green", "n50_linf_max"): (None, 0.10),
    ("taylor_green", "n50_l1_end"): (None, 0.10),
}


# Benchmarks whose bounds do not hold yet at the shipped defaults, each with its issue: the
# suite reports them (exit 1, **NO** in the report); these tests check all the rest holds.
# None at present (the standing wave holds since the shipped model changed, issue 12).
KNOWN_OPEN: set[str] = set()


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate") / "validation"
    proc = subprocess.run([sys.executable, "-m", "sphcli", "validate", "--quick", "--out",
                           str(out), "--threads", "2"], capture_output=True, text=True,
                          timeout=scaled(1800))  # a cold numba cache compiles for minutes
    return out, proc


@pytest.fixture(scope="module")
def metrics(suite):
    out, _ = suite
    return json.loads((out / "metrics.json").read_text())


def test_suite_runs_and_holds_its_bounds(suite):
    out, proc = suite
    n = len(quick_benchmarks())
    held = n - len(KNOWN_OPEN)
    assert proc.returncode == (1 if KNOWN_OPEN else 0), proc.stderr[-3000:]
    assert f"{held} / {n} benchmarks within their bounds" in proc.stderr


def test_metrics_json_structure(suite, metrics):
    out, _ = suite
    assert metrics["version"] == 1 and metrics["quick"] is True and metrics["threads"] == 2
    assert metrics["passed"] is (not KNOWN_OPEN) and metrics["wall_time_s"] > 0
    assert list(metrics["benchmarks"]) == list(quick_benchmarks())
    assert "dam_break_pressure" in BENCHMARKS and "dam_break_pressure" not in quick_benchmarks()
    for name, entry in metrics["benchmarks"].items():
        assert entry["error"] is None and entry["passed"] is (name not in KNOWN_OPEN), name
        assert entry["title"] and entry["wall_time_s"] >= 0
        assert entry["metrics"] and all(isinstance(v, (int, float))
                                        for v in entry["metrics"].values()), name
        assert entry["bounds"], name
        for metric, b in entry["bounds"].items():
            assert set(b) == {"min", "max", "value", "passed", "why"}, (name, metric)
            assert b["value"] == entry["metrics"][metric]
            assert b["min"] is not None or b["max"] is not None
            assert len(b["why"]) > 20, (name, metric)
            assert b["passed"] is True or name in KNOWN_OPEN, (name, metric)
        for png in entry["plots"]:
            assert (out / png).read_bytes()[:8] == PNG


@pytest.mark.parametrize("key", sorted(BOUNDS), ids=lambda k: f"{k[0]}:{k[1]}")
def test_metric_within_physical_bound(metrics, key):
    name, metric = key
    lo, hi = BOUNDS[key]
    value = metrics["benchmarks"][name]["metrics"][metric]
    assert value is not None, key
    assert lo is None or value >= lo, f"{name}: {metric} = {value:.4g} < {lo}"
    assert hi is None or value <= hi, f"{name}: {metric} = {value:.4g} > {hi}"
    # The suite states a bound for each metric bounded here, at least as strict.
    own = metrics["benchmarks"][name]["bounds"].get(metric)
    assert own is not None, f"the suite states no bound for {name}: {metric}"
    assert lo is None or (own["min"] is not None and own["min"] >= lo)
    assert hi is None or (own["max"] is not None and own["max"] <= hi)


def test_report_has_a_section_per_benchmark(suite):
    out, _ = suite
    text = (out / "report.md").read_text()
    for bench in quick_benchmarks().values():
        assert f"\n## {bench.TITLE}\n" in text
    assert "Wall time" in text
    for section in text.split("\n## ")[1:]:  # a failed bound only where it is known
        title = section.splitlines()[0]
        open_ = any(BENCHMARKS[n].TITLE == title for n in KNOWN_OPEN)
        assert open_ or "**NO**" not in section, title
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == len(quick_benchmarks())
    for png in pngs:
        assert f"]({png.name})" in text
    assert sum(p.stat().st_size for p in pngs) < 2_000_000


def test_arrival_times():
    T = np.array([0.0, 1.0, 2.0, 3.0])
    Z = np.array([1.0, 1.4, 1.3, 2.2])  # a dip is not a retreat: the running maximum counts
    got = arrival_times(T, Z, levels=[1.2, 1.5, 2.2, 5.0])
    assert got[:3] == pytest.approx([0.5, 2.0 + 0.1 / 0.8, 3.0])
    assert np.isnan(got[3])  # never reached


def test_unknown_benchmark_is_bad_input(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphcli", "validate", "--only", "nope",
                           "--out", str(tmp_path / "v")], capture_output=True, text=True,
                          timeout=scaled(120))
    assert proc.returncode == 2
    assert "unknown benchmark 'nope'" in proc.stderr and "dam_break_2d" in proc.stderr


def test_an_earlier_report_is_refused_without_overwrite(tmp_path):
    """A second validation into the same folder must not replace the first one's report
    silently: exit 2 before anything runs, the report untouched; --overwrite replaces it."""
    out = tmp_path / "v"
    out.mkdir()
    (out / "report.md").write_text("earlier report\n")
    cmd = [sys.executable, "-m", "sphcli", "validate", "--quick", "--only", "couette", "-q",
           "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    assert "report.md: an earlier validation's report is there" in proc.stderr
    assert "--overwrite" in proc.stderr
    assert (out / "report.md").read_text() == "earlier report\n"
    assert not (out / "_work").exists() and not (out / "metrics.json").exists()
    proc = subprocess.run(cmd + ["--overwrite"], capture_output=True, text=True,
                          timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    assert "Couette" in (out / "report.md").read_text()
    assert json.loads((out / "metrics.json").read_text())
