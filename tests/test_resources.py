"""Size guards (sphcli.resources): the particle count and peak memory known before anything
is allocated, a run too big for the machine refused, the output size warned of and refused
above the free disk; `sphcli check`'s warnings of a run likely to blow up.

Before these, `--set particles.dx=1e-6` gave a MemoryError traceback from check, run and the
sweep's --dry-run (one bad member aborting the whole sweep), and check's memory figure was 4x
below the measured peak RSS.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli import resources
from sphcli.case import load_case
from sphcli.geometry import block_sites, is_plain_box, site_count
from sphcli.model import derive
from sphcli.state import block_lattice, initial_state
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASES = sorted((REPO / "cases").glob("*.toml"))
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
CASE_3D = REPO / "cases" / "dam_break_3d.toml"
HUGE = ("--set", "particles.dx=1e-6")  # 2e12 particles: 1 PB


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *args], capture_output=True,
                          text=True, timeout=scaled(timeout))


def _one_error(proc) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("sphcli: error: ")]
    assert len(errors) == 1, proc.stderr
    return errors[0]


# -- memory -----------------------------------------------------------------------------------

def test_check_refuses_a_case_too_big_for_this_machine():
    line = _one_error(_cli("check", str(CASE_2D), *HUGE))
    assert "particles.dx: 2000000000000 particles need about" in line
    assert "available on this machine" in line and "allowed: a larger particles.dx" in line


def test_run_refuses_it_before_writing_anything(tmp_path):
    out = tmp_path / "run"
    line = _one_error(_cli("run", str(CASE_2D), "-o", str(out), *HUGE, "-q"))
    assert "particles need about" in line
    assert not out.exists()


def test_sweep_dry_run_lists_a_too_big_member_as_invalid_and_the_rest(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(f'case = "{CASE_2D}"\n[set]\n"time.end" = 0.02\n'
                     f'[parameters]\n"particles.dx" = [0.1, 1e-6]\n')
    proc = _cli("sweep", str(study), "-o", str(tmp_path / "sw"), "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    rows = {ln.split()[0]: ln for ln in proc.stdout.splitlines() if ln.startswith("  dx=")}
    assert len(rows) == 2, proc.stdout
    big = next(v for k, v in rows.items() if "1e-06" in k)
    small = next(v for k, v in rows.items() if "0.1" in k)
    assert "invalid: particles.dx:" in big and "particles need about" in big
    assert "invalid" not in small and " 200 " in small
    assert "1 invalid member(s) would fail" in proc.stdout


def test_sweep_runs_the_other_members(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(f'case = "{CASE_2D}"\n[set]\n"time.end" = 0.02\n"output.every" = 0.01\n'
                     f'[parameters]\n"particles.dx" = [0.1, 1e-6]\n')
    proc = _cli("sweep", str(study), "-o", str(tmp_path / "sw"), "-q", timeout=600)
    assert proc.returncode == 1, proc.stderr  # one member failed
    assert "Traceback" not in proc.stderr
    rows = json.loads((tmp_path / "sw" / "sweep.json").read_text())["members"]
    status = {m["parameters"]["particles.dx"]: m["status"] for m in rows}
    assert status == {0.1: "completed", 1e-6: "failed"}


def test_counts_without_building_bound_the_built_count():
    """The bounds from the numbers alone hold the exact count on every shipped case, and
    a block's count is block_lattice's (a shaped block's: the sites it fills)."""
    for path in CASES:
        case = load_case(path, ())
        m = derive(case)
        exact = initial_state(case, m.bodies).kind.size
        c = resources.count_particles(case, m)
        assert c.exact and c.n == exact, path.name
        dx, dim = case.particles.dx, case.domain.dimension
        # a box's count is block_lattice's; a shaped block's is the sites it fills
        blocks = sum(site_count(b, dim, dx) for b in case.blocks)
        assert blocks == sum(block_lattice(b.lower, b.upper, dx).shape[1] if is_plain_box(b)
                             else block_sites(b, dim, dx).shape[1]
                             for b in case.blocks), path.name
        low = blocks - sum(resources._layer_box_count(b, case.domain.lower, case.particles.dx)
                           for b in m.bodies if not b.container and b.polytope is not None)
        assert low <= exact, path.name


def test_available_memory_is_known_here():
    avail = resources.available_memory()
    assert avail is not None and 0 < avail < 2**50


def _peak_rss(args: list[str]) -> int:
    """ru_maxrss (bytes) of `sphcli run` in a child of a fresh process (so that only that
    child counts)."""
    code = ("import resource, subprocess, sys; "
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "sys.stderr.write(p.stderr); "
            "print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    proc = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "sphcli.cli",
                           "run", *args], capture_output=True, text=True, timeout=scaled(600))
    rc, kb = proc.stdout.split()
    assert rc == "0", proc.stderr
    return int(kb) * 1024  # kilobytes on Linux


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss is in kilobytes on Linux only")
@pytest.mark.parametrize("case,dx", [(CASE_2D, "0.04"), (CASE_3D, "0.027")],
                         ids=["2d-1250", "3d-101306"])
def test_check_memory_within_25_percent_of_peak_rss(tmp_path, case, dx):
    """check's estimate against the measured peak RSS of the same run: a small 2D run (the
    baseline dominates) and 3D at 1e5 particles (the per-particle part is 30 % of it).
    check runs first: it sees whether numba's cache holds the passes, as the run does."""
    sets = ["--set", f"particles.dx={dx}", "--set", "time.max_steps=3"]
    chk = _cli("check", str(case), *sets, "--json")
    assert chk.returncode == 0, chk.stderr
    est = json.loads(chk.stdout)["memory_bytes"]
    peak = _peak_rss([str(case), "-o", str(tmp_path / "run"), *sets, "--threads", "1", "-q"])
    assert est == pytest.approx(peak, rel=0.25), (est / 2**20, peak / 2**20)


def test_memory_model_scales_with_the_particles():
    """The per-particle part is what the code allocates: 3D lists are longer than 2D's."""
    m2 = derive(load_case(CASE_2D, ()))
    m3 = derive(load_case(CASE_3D, ()))
    e2 = resources.memory_estimate(m2, 10**6, walls=False, formats=("vtkhdf",), cold=False)
    e3 = resources.memory_estimate(m3, 10**6, walls=False, formats=("vtkhdf",), cold=False)
    assert 400 < e2.per_particle < e3.per_particle < 900
    assert e2.total == resources.BASE_BYTES + 10**6 * e2.per_particle + e2.grid
    cold = resources.memory_estimate(m2, 10, walls=False, formats=("vtkhdf",), cold=True)
    assert cold.total == resources.FLOOR_BYTES + resources.COMPILE_BYTES


# -- output size ------------------------------------------------------------------------------

TINY = ("--set", "particles.dx=0.1", "--set", "output.every=1e-12")  # 1.5e12 frames


def test_check_warns_of_the_output_size():
    proc = _cli("check", str(CASE_2D), *TINY)
    assert proc.returncode == 0, proc.stderr
    warns = [ln for ln in proc.stdout.splitlines() if ln.startswith("warning: output.every")]
    assert len(warns) == 1, proc.stdout
    assert "writes 1500000000001 frames of 200 particles" in warns[0]
    assert "uncompressed" in warns[0] and "free" in warns[0]


def test_run_refuses_an_output_above_the_free_disk(tmp_path):
    out = tmp_path / "run"
    line = _one_error(_cli("run", str(CASE_2D), "-o", str(out), *TINY, "-q"))
    assert "writes 1500000000001 frames" in line and "more than the" in line
    assert "--force" in line
    assert not out.exists()


def test_force_runs_it_and_says_the_size(tmp_path):
    out = tmp_path / "run"
    proc = _cli("run", str(CASE_2D), "-o", str(out), *TINY, "--set", "time.max_steps=2",
                "--threads", "1", "--force", "-q")
    assert proc.returncode == 0, proc.stderr
    assert "warning: output.every = 1e-12 s writes 1500000000001 frames" in proc.stderr
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "stopped at time.max_steps" and info["frames"] == 3
    assert "output.every = 1e-12 s writes" in (out / "run.log").read_text()


def test_output_estimate_matches_a_written_frame(tmp_path):
    """Uncompressed bytes per frame against the files a short run writes (vtu: one file per
    frame; vtkhdf: chunked, so within a chunk's slack)."""
    out = tmp_path / "run"
    proc = _cli("run", str(CASE_2D), "-o", str(out), "--set", "particles.dx=0.02", "--set",
                "time.max_steps=1", "--threads", "1", "-q")
    assert proc.returncode == 0, proc.stderr
    n = json.loads((out / "run.json").read_text())["particles"]
    vtu = sorted((out / "vtu").glob("*.vtu"))[0].stat().st_size
    per, fixed = resources.FRAME_BYTES["vtu"]
    assert per * n + fixed == pytest.approx(vtu, rel=0.05)


def test_disk_guard_in_process(monkeypatch, tmp_path):
    case = load_case(CASE_2D, ("particles.dx=0.1",))
    m = derive(case)
    frames, size = resources.output_estimate(case, 200)
    monkeypatch.setattr(resources, "free_disk", lambda p: size - 1)
    with pytest.raises(resources.ResourceError, match="more than the"):
        resources.check_resources(case, m, tmp_path / "run")
    seen = []
    resources.check_resources(case, m, tmp_path / "run", force=True, warn=seen.append)
    assert len(seen) == 1 and f"{frames} frames" in seen[0]
    monkeypatch.setattr(resources, "free_disk", lambda p: size * 10)
    seen.clear()
    resources.check_resources(case, m, tmp_path / "run", warn=seen.append)
    assert seen == []  # 31 frames: nothing to say


def test_free_disk_of_a_path_that_does_not_exist_yet(tmp_path):
    assert resources.free_disk(tmp_path / "a" / "b" / "c") == resources.free_disk(tmp_path)


# -- check's warnings ---------------------------------------------------------------------------

def _warnings(*sets: str) -> list[str]:
    proc = _cli("check", str(CASE_2D), *sets)
    assert proc.returncode == 0, proc.stderr
    return [ln for ln in proc.stdout.splitlines() if ln.startswith("warning: ")]


def test_no_warning_for_the_shipped_case():
    assert _warnings() == []


def test_warns_of_a_fixed_dt_above_the_cfl_limit():
    w = _warnings("--set", "time.dt=1e-3")
    assert len(w) == 1 and w[0].startswith("warning: time.dt = 0.001 s is")
    assert "x the cfl limit 7.256e-05 s" in w[0] and "remove time.dt" in w[0]
    assert _warnings("--set", "time.dt=5e-5") == []  # below it: fine


def test_warns_of_mach_above_0_3():
    w = _warnings("--set", "fluid.c0=15.0")  # v_ref 6.26 m/s: Mach 0.42
    assert len(w) == 1 and w[0].startswith("warning: Mach 0.418") and "above 0.3" in w[0]


def test_warns_when_mach_cannot_be_derived():
    w = _warnings("--set", "forces.gravity=[0.0, 0.0]", "--set", "fluid.c0=50.0")
    assert len(w) == 1 and "the Mach number cannot be derived" in w[0]
    assert "fluid.v_ref" in w[0]


def test_json_carries_the_warnings_and_stderr_says_them():
    proc = _cli("check", str(CASE_2D), "--set", "time.dt=1e-3", "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert len(rep["warnings"]) == 1 and rep["warnings"][0].startswith("time.dt = 0.001 s")
    assert proc.stderr.startswith("sphcli: warning: time.dt = 0.001 s")
    assert np.isfinite(rep["memory_bytes"]) and rep["particles_exact"] is True
