"""Every shipped case file validates (`sphcli check`) and runs a few steps."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from timeouts import scaled

CASES = sorted((Path(__file__).resolve().parents[1] / "cases").glob("*.toml"))


@pytest.mark.parametrize("case", CASES, ids=[c.stem for c in CASES])
def test_case_checks_and_runs_a_few_steps(tmp_path, case):
    chk = subprocess.run([sys.executable, "-m", "sphcli.cli", "check", str(case), "--json"],
                         capture_output=True, text=True, timeout=scaled(300))
    assert chk.returncode == 0, chk.stderr
    models = json.loads(chk.stdout)["models"]
    assert models["density kernel"] and models["integrator"]
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out),
                           "--set", "time.max_steps=3", "--threads", "2", "-q"],
                          capture_output=True, text=True, timeout=scaled(600))
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "stopped at time.max_steps" and info["steps"] == 3
    assert info["frames"] == 2  # t = 0 and where it stopped
    # No fluid particle outside a container or inside an obstacle after the collisions.
    rows = (out / "diagnostics.csv").read_text().splitlines()
    col = rows[0].split(",").index("penetrations")
    assert all(int(float(r.split(",")[col])) == 0 for r in rows[1:])


@pytest.mark.parametrize("key,value", [("viscosity.pse.nu_d", "1e5"),
                                       ("viscosity.dissipation.rate", "1e5")])
@pytest.mark.parametrize("command", ["check", "run"])
def test_article_constraints_rejected(tmp_path, key, value, command):
    """nu_d dt <= 1 and kappa dt <= 1 (so that diffusion never reverses a velocity)."""
    case = CASES[0].parent / "dam_break_2d.toml"
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "sphcli.cli", command, str(case), "--set", f"{key}={value}"]
    if command == "run":
        cmd += ["-o", str(out), "-q"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(300))
    assert proc.returncode == 2
    assert f"{key}:" in proc.stderr and "dt <= 1" in proc.stderr and "allowed: <=" in proc.stderr
    assert not out.exists()
