"""make test's counterpart of the (slow) validation-suite tests in test_validate.py: the suite
run with `--quick --only couette`, its cheapest benchmark (start-up Couette flow against the
series solution), checked the same way: exit code, report section and plot, metrics.json,
and each metric against the physical bound test_validate.py states for it."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sphcli.validation.runner import BENCHMARKS
from test_validate import BOUNDS, PNG
from timeouts import scaled

NAME = "couette"


@pytest.fixture(scope="module")
def subset(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate_subset") / "validation"
    proc = subprocess.run([sys.executable, "-m", "sphcli", "validate", "--quick", "--only", NAME,
                           "--out", str(out), "--threads", "1"], capture_output=True, text=True,
                          timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_one_benchmark_runs_and_holds_its_bounds(subset):
    out, proc = subset
    assert "1 / 1 benchmarks within their bounds" in proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["quick"] is True and metrics["passed"] is True
    assert list(metrics["benchmarks"]) == [NAME]
    entry = metrics["benchmarks"][NAME]
    assert entry["error"] is None and entry["passed"] is True
    for metric, b in entry["bounds"].items():
        assert b["value"] == entry["metrics"][metric] and b["passed"] is True, metric
    keys = [k for k in BOUNDS if k[0] == NAME]
    assert keys
    for _, metric in keys:
        lo, hi = BOUNDS[(NAME, metric)]
        value = entry["metrics"][metric]
        assert lo is None or value >= lo, (metric, value)
        assert hi is None or value <= hi, (metric, value)
        own = entry["bounds"][metric]  # the suite's own bound, at least as strict
        assert lo is None or own["min"] >= lo
        assert hi is None or own["max"] <= hi


def test_report_has_the_benchmark_section_and_plot(subset):
    out, _ = subset
    text = (out / "report.md").read_text()
    assert f"\n## {BENCHMARKS[NAME].TITLE}\n" in text
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == PNG
    assert f"]({pngs[0].name})" in text
