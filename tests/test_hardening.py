"""Issue 11, defects 7 and 8 at run time: a second Ctrl-C during compilation stops at once;
a frame time just after a probe time costs no extra tiny step; the threading layer is
selectable, recorded in run.json, and leaves the results bit-identical."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphcli.io import read_diagnostics
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
CASE_3D = REPO / "cases" / "dam_break_3d.toml"
TINY = ("--set", "particles.dx=0.1", "--end-time", "0.1", "--threads", "1")


def sphcli(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(timeout), env=env)


# --- a second Ctrl-C during compilation -----------------------------------------------

@pytest.mark.parametrize("case,dx", [(CASE_2D, "0.1"), (CASE_3D, "0.05")], ids=["2d", "3d"])
def test_second_ctrl_c_during_compilation_stops_at_once(tmp_path, case, dx):
    """On a cold cache the passes compile for tens of seconds, for seconds at a time inside
    LLVM, where Python runs no signal handler; a KeyboardInterrupt raised inside numba's
    compiler left it half-done (a RuntimeError traceback, exit 1). The second SIGINT must
    end the run at once with exit 130, and run.json say so."""
    env = dict(os.environ, SPHCLI_CACHE_DIR=str(tmp_path / "cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "sphcli.cli", "run", str(case), "--set",
                          f"particles.dx={dx}", "--end-time", "0.1", "--threads", "1", "-o",
                          str(out)], stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + scaled(120)
        seen = []
        for line in p.stderr:  # the notice comes just before the compilation
            seen.append(line)
            if "compiling the SPH passes" in line:
                break
            assert time.monotonic() < deadline, "".join(seen)
        else:
            pytest.fail("no compilation notice: " + "".join(seen))
        time.sleep(3.0)  # well inside the compilation
        p.send_signal(signal.SIGINT)
        time.sleep(0.5)
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        rest = p.communicate(timeout=scaled(60))[1]
        elapsed = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, "".join(seen) + rest
    assert "Traceback" not in rest
    assert "interrupted during setup" in rest
    # A cold compilation takes 20 s or more (scaled alike on a slow machine); one LLVM
    # call alone took 1.4-3.6 s before: "at once" is well inside that.
    assert elapsed < scaled(1), f"{elapsed:.1f} s after the second SIGINT"
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and info["signal"] == "SIGINT"


# --- a frame time just after a probe time ---------------------------------------------

def test_near_coincident_frame_and_probe_times_cost_no_tiny_step(tmp_path):
    """output.every = 0.05 and probe_every = 0.02 (the shipped 2D case): the frame at
    6 x 0.05 = 0.30000000000000004 s comes 5.6e-17 s after the sample at 15 x 0.02 = 0.3 s.
    Both are served by one step, not the frame by an extra step of dt ~ 1e-16 s (which
    diagnostics.csv showed as that frame's dt)."""
    out = tmp_path / "run"
    proc = sphcli("run", CASE_2D, *TINY[:2], "--end-time", "0.35", "--threads", "1",
                  "-o", out, "-q")
    assert proc.returncode == 0, proc.stderr
    diag = read_diagnostics(out / "diagnostics.csv")
    times = np.asarray(diag["time"])
    assert times == pytest.approx(0.05 * np.arange(len(times)), abs=1e-12)
    assert len(times) == 8  # 0, 0.05, ..., 0.35
    dts = np.asarray(diag["dt"])[1:]  # the step that reached each frame
    assert dts.min() > 1e-6, dts
    # probe rows at every 0.02 s, each once
    import csv

    with open(out / "probes.csv") as f:
        rows = list(csv.DictReader(f))
    t_probe = np.array([float(r["time"]) for r in rows])
    assert t_probe == pytest.approx(0.02 * np.arange(len(t_probe)), abs=1e-12)
    assert len(t_probe) == 18  # 0 .. 0.34


# --- the threading layer (defect 7) -----------------------------------------------------

def _datasets(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


FLOATING = REPO / "cases" / "floating_box_2d.toml"


@pytest.fixture(scope="module")
def layer_runs(tmp_path_factory):
    """The tiny 2D dam break with each layer that always loads, on 1 and 2 threads; the
    floating box (a free body: collision impulses move it) on workqueue and omp."""
    root = tmp_path_factory.mktemp("layers")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "SPHCLI_THREADING_LAYER")}
    runs = {}
    jobs = [(CASE_2D, TINY[:4], layer, threads)
            for layer in ("workqueue", "omp", "default") for threads in (1, 2)]
    jobs += [(FLOATING, ("--set", "particles.dx=0.03", "--end-time", "0.1"), layer, threads)
             for layer in ("workqueue", "omp") for threads in (1, 2)]
    for case, sets, layer, threads in jobs:
        out = root / f"{case.stem}-{layer}-{threads}"
        proc = sphcli("run", case, *sets, "--threads", threads, "-o", out, "-q",
                      "--threading-layer", layer, env=env)
        assert proc.returncode == 0, proc.stderr
        runs[case.stem, layer, threads] = out
    return runs


def test_threading_layer_and_wait_policy_in_run_json(layer_runs):
    for (_, layer, threads), out in layer_runs.items():
        info = json.loads((out / "run.json").read_text())
        assert info["threads"] == threads
        if layer == "default":  # numba's choice: whichever loads first
            assert info["threading_layer"] in ("tbb", "omp", "workqueue")
        else:
            assert info["threading_layer"] == layer
        omp = info["threading_layer"] == "omp"
        assert info["omp_wait_policy"] == ("passive" if omp else None), layer
        assert info["omp_spin_count"] == ("1000" if omp else None), layer


@pytest.mark.parametrize("stem", ["dam_break_2d", "floating_box_2d"])
def test_results_bit_identical_across_layers_and_threads(layer_runs, stem):
    """Every dataset of the particles (and of the bodies), every diagnostic and probe:
    the same bits on 1 and 2 threads of every layer. (The diagnostics' and the collision
    impulses' sums were prange reductions, which differed in the last digit.)"""
    runs = {k: v for k, v in layer_runs.items() if k[0] == stem}
    ref_dir = runs[stem, "workqueue", 1]
    files = ["particles.vtkhdf"] + (["bodies.h5"] if (ref_dir / "bodies.h5").exists() else [])
    ref = {f: _datasets(ref_dir / f) for f in files}
    ref_diag = read_diagnostics(ref_dir / "diagnostics.csv")
    assert len(ref_diag["time"]) >= 3
    for key, out in runs.items():
        for f in files:
            got = _datasets(out / f)
            assert got.keys() == ref[f].keys()
            for name in ref[f]:
                np.testing.assert_array_equal(got[name], ref[f][name],
                                              err_msg=f"{key}: {f}: {name}")
        diag = read_diagnostics(out / "diagnostics.csv")
        for col in ref_diag:
            if col != "wall_time":
                np.testing.assert_array_equal(diag[col], ref_diag[col], err_msg=f"{key}: {col}")
        for csv_file in ("probes.csv", "bodies.csv"):
            if (ref_dir / csv_file).exists():
                assert (out / csv_file).read_text() == (ref_dir / csv_file).read_text(), key


@pytest.mark.parametrize("user, want", [
    ({"OMP_WAIT_POLICY": "active"}, ("active", "libgomp default")),  # no spin count of ours
    ({"GOMP_SPINCOUNT": "20"}, ("passive", "20")),
])
def test_a_user_wait_policy_wins_and_is_recorded(tmp_path, user, want):
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(user)
    out = tmp_path / "run"
    proc = sphcli("run", CASE_2D, *TINY, "-o", out, "-q", "--threading-layer", "omp",
                  env=env)
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "run.json").read_text())
    assert info["threading_layer"] == "omp"
    assert (info["omp_wait_policy"], info["omp_spin_count"]) == want


def test_threading_layer_from_the_environment(tmp_path):
    env = dict(os.environ, SPHCLI_THREADING_LAYER="omp")
    out = tmp_path / "run"
    proc = sphcli("run", CASE_2D, *TINY, "-o", out, "-q", env=env)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "run.json").read_text())["threading_layer"] == "omp"
    env["SPHCLI_THREADING_LAYER"] = "openmp"
    proc = sphcli("run", CASE_2D, *TINY, "-o", tmp_path / "bad", env=env)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "'openmp' is not one of 'omp', 'workqueue', 'tbb', 'default'" in proc.stderr
    assert not (tmp_path / "bad").exists()


def test_tbb_runs_or_is_one_clear_error(tmp_path):
    """TBB needs the tbb package and its library on the loader path: where it loads, the
    run records it; where not, one error line and nothing written (exit 2)."""
    from numba.np.ufunc import parallel

    try:
        parallel._check_tbb_version_compatible()
        from numba.np.ufunc import tbbpool  # noqa: F401
        loads = True
    except ImportError:
        loads = False
    out = tmp_path / "run"
    proc = sphcli("run", CASE_2D, *TINY, "-o", out, "-q", "--threading-layer", "tbb")
    if loads:
        assert proc.returncode == 0, proc.stderr
        assert json.loads((out / "run.json").read_text())["threading_layer"] == "tbb"
    else:
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(
            "sphcli: error: --threading-layer: threading layer 'tbb' cannot be loaded"), lines
        assert not out.exists()


def test_a_layer_chosen_after_the_pool_started_is_an_error():
    code = """
import numba
from sphcli import parallel
parallel.configure("workqueue")
parallel.start_pool()
assert parallel.configure() == "workqueue"  # nothing asked for: the running one
assert parallel.configure("workqueue") == "workqueue"
try:
    parallel.configure("omp")
except parallel.ThreadingError as e:
    print(e)
"""
    env = {k: v for k, v in os.environ.items() if k != "SPHCLI_THREADING_LAYER"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=scaled(60))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ("threading layer 'omp' chosen after numba started its "
                                   "'workqueue' pool")


def test_default_layer_falls_back_to_workqueue_where_openmp_cannot_load():
    code = """
import sys
sys.modules["numba.np.ufunc.omppool"] = None  # as where libgomp is missing
from sphcli import parallel
assert parallel.configure() == "omp"
parallel.start_pool()
print(parallel.in_use()["threading_layer"])
"""
    env = {k: v for k, v in os.environ.items() if k != "SPHCLI_THREADING_LAYER"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=scaled(60))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "workqueue"
    # asked for by name, omp that cannot load is an error, not a silent fallback
    code = code.replace("parallel.configure()", "parallel.configure('omp')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=scaled(60))
    assert proc.returncode == 1 and "threading layer 'omp' cannot be loaded" in proc.stderr


def test_bench_records_the_layer_and_sweep_members_get_it(tmp_path):
    proc = sphcli("bench", CASE_2D, "--threads", "1", "--steps", "2", "--set",
                  "particles.dx=0.1", "--json", "--threading-layer", "workqueue")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["threading_layer"] == "workqueue" and res["omp_wait_policy"] is None
    from sphcli.sweep.runner import Task

    task = Task("m", "case.toml", str(tmp_path), (), 1, False, threading_layer="omp")
    cmd = task.command()
    assert cmd[cmd.index("--threading-layer") + 1] == "omp"
    assert "--threading-layer" not in Task("m", "case.toml", str(tmp_path), (), 1,
                                           False).command()


# --- files that are not case files, at the command line (defect 8) ---------------------

@pytest.mark.parametrize("content,what", [
    (b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)), "a binary file, not a text case file"),
    ("[meta]\ndescription = \"caf\xe9\"\n".encode("latin-1"), "not UTF-8 text: byte 0xe9"),
    (None, "not a regular file (a device)"),
])
def test_check_and_run_refuse_a_file_that_is_not_a_case_file(tmp_path, content, what):
    path = Path("/dev/zero")
    if content is not None:
        path = tmp_path / "case.toml"
        path.write_bytes(content)
    for args in (("check", path), ("run", path, "-o", tmp_path / "out")):
        proc = sphcli(*args, timeout=60)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert lines[0].startswith(f"sphcli: error: {path}") and what in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_study_file_that_is_not_text_is_refused(tmp_path):
    from sphcli.sweep import load_study
    from sphcli.sweep.study import StudyError

    path = tmp_path / "study.toml"
    path.write_bytes(b'case = "x.toml"\n\x00\x00')
    with pytest.raises(StudyError) as e:
        load_study(path)
    assert str(e.value).startswith(f"{path}:2: a binary file, not a text study file")
