"""The command line as a user meets it: sphcli run/check/info/bench in a subprocess, with
exit codes, the one-line error contract, the run directory's files, progress on a TTY and a
clean stop on SIGINT/SIGTERM."""
from __future__ import annotations

import hashlib
import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphcli import __version__
from sphcli.case import load_case, load_case_text
from sphcli.io import read_diagnostics, read_pvd, read_vtkhdf
from timeouts import scaled
from ttyrun import run_on_tty
from vtkcheck import vtk_point_counts

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
CASE_3D = REPO / "cases" / "dam_break_3d.toml"
# 200 particles, 255 steps to t = 0.1: a run of well under a second once compiled.
TINY = ("--set", "particles.dx=0.1", "--end-time", "0.1", "--threads", "1")
PHASES = ("neighbours", "density", "forces", "integrate")


def sphcli(*args, cwd=None, timeout=300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=scaled(timeout), **kw)


def error_line(proc: subprocess.CompletedProcess) -> str:
    """The single stderr line of a failed command (asserting it is one line, no traceback)."""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("sphcli: error: "), lines[0]
    return lines[0][len("sphcli: error: "):]


def snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    """Every file below folder: (mtime_ns, sha1 of the content)."""
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns,
                                          hashlib.sha1(p.read_bytes()).hexdigest())
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A tiny 2D run with the default output folder: runs/<stem>/ below the working dir."""
    cwd = tmp_path_factory.mktemp("cli")
    proc = sphcli("run", CASE_2D, *TINY, "--set", "output.every=0.025", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return cwd / "runs" / "dam_break_2d", proc


# --- --version, --help ------------------------------------------------------------------

def test_version():
    proc = sphcli("--version")
    assert proc.returncode == 0
    assert __version__ in proc.stdout


@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["info"], ["bench"]])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_on_every_command(command, flag):
    proc = sphcli(*command, flag)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: sphcli")
    if not command:
        for sub in ("run", "check", "info", "bench"):
            assert sub in proc.stdout
    if command == ["run"]:
        for opt in ("--out", "--end-time", "--threads", "--set", "--overwrite", "--quiet"):
            assert opt in proc.stdout


def test_usage_errors_are_one_line():
    for args in (["run"], ["run", CASE_2D, "--threads", "0"], ["frobnicate"],
                 ["bench", CASE_2D, "--threads", "a"], ["run", CASE_2D, "--end-time", "-1"]):
        proc = sphcli(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        error_line(proc)


# --- run: outputs ---------------------------------------------------------------------

def test_run_writes_default_run_dir(tiny_run):
    run_dir, proc = tiny_run
    for name in ("case.toml", "run.json", "diagnostics.csv", "particles.vtkhdf",
                 "particles.pvd"):
        assert (run_dir / name).is_file(), name
    # Not a TTY: log lines but no progress bar.
    assert "ETA" not in proc.stderr and "\r" not in proc.stderr
    assert "completed" in proc.stderr


def test_run_json_provenance(tiny_run):
    run_dir, _ = tiny_run
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"] == "completed"
    assert info["versions"]["sphcli"] == __version__
    for k in ("numba", "numpy"):
        assert re.match(r"\d+\.\d+", info["versions"][k])
    assert info["threads"] == 1
    assert info["particles"] == 200
    assert info["frames"] == 5 and info["steps"] > 0
    assert math.isclose(info["t_end"], 0.1)
    assert info["wall_time_s"] > 0 and info["particle_steps_per_s"] > 0
    ms = info["ms_per_step"]
    for phase in (*PHASES, "output", "total"):
        assert ms[phase] >= 0, phase
    # The output share of the run time is recorded (its size is measured, not asserted).
    assert 0 <= info["output_fraction"] < 1
    assert ms["output"] <= ms["total"]


def test_diagnostics_one_row_per_frame(tiny_run):
    run_dir, _ = tiny_run
    d = read_diagnostics(run_dir / "diagnostics.csv")
    frames = read_vtkhdf(run_dir / "particles.vtkhdf")
    for col in ("time", "step", "dt", "kinetic_energy", "potential_energy", "momentum_x",
                "momentum_y", "max_speed", "max_density_error", "max_compression", "penetrations"):
        assert col in d, col
        assert len(d[col]) == frames.n_frames
    assert frames.n_frames == 5
    assert list(d["time"]) == pytest.approx([0.0, 0.025, 0.05, 0.075, 0.1])
    assert list(frames.times) == pytest.approx(list(d["time"]))
    assert list(frames.steps) == list(d["step"])
    assert d["kinetic_energy"][0] == 0.0 and d["kinetic_energy"][-1] > 0.0
    assert len(read_pvd(run_dir / "particles.pvd")) == 5


def test_resolved_case_loads_back_equal(tiny_run):
    run_dir, _ = tiny_run
    written = load_case(run_dir / "case.toml")
    expected = load_case(CASE_2D, ["particles.dx=0.1", "output.every=0.025", "time.end=0.1"])
    assert written == expected
    assert written.particles.dx == 0.1 and written.time.end == 0.1
    assert load_case_text((run_dir / "case.toml").read_text(), file="x.toml") == expected


def test_existing_results_are_not_overwritten(tmp_path):
    out = tmp_path / "run"
    assert sphcli("run", CASE_2D, *TINY, "-o", out, "-q").returncode == 0
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    time.sleep(0.05)
    proc = sphcli("run", CASE_2D, *TINY, "-o", out, "-q")
    assert proc.returncode == 2
    assert "--overwrite" in error_line(proc)
    assert snapshot(out) == before
    # --overwrite replaces sphcli's files and leaves the others alone.
    proc = sphcli("run", CASE_2D, *TINY, "--set", "output.every=0.05", "-o", out, "-q",
                  "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # -q: nothing at all
    assert (out / "notes.txt").read_text() == "mine"
    assert read_vtkhdf(out / "particles.vtkhdf").n_frames == 3
    assert json.loads((out / "run.json").read_text())["status"] == "completed"


# --- bad input: one line FILE:LINE: key: message (allowed: ...), exit 2, nothing written --

def _bad_case(tmp_path: Path, old: str, new: str) -> tuple[Path, int]:
    text = CASE_2D.read_text()
    assert text.count(old) == 1
    text = text.replace(old, new)
    line = text[:text.index(new)].count("\n") + 1 + new[:new.find("!") + 1].count("\n")
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("!", ""))
    return path, line


BAD_FILES = {
    "syntax": ('dx = 0.02 ', 'dx = 0.02 = 3 ', None, "TOML syntax error"),
    "unknown key": ('h_over_dx = 2.0', 'h_over_dx = 2.0\n!smoothing = 1', "particles.smoothing",
                    "unknown key (allowed: dx, kernel, density_kernel, gradient_kernel, density, gradient, h_over_dx, jitter, seed, search)"),
    "wrong type": ('dx = 0.02 ', 'dx = "fine" ', "particles.dx", "expected a number"),
    "out of range": ('h_over_dx = 2.0', 'h_over_dx = 9.0', "particles.h_over_dx",
                     "(allowed: 1 <= value <= 4)"),
    "unknown method": ('kernel = "wendland_c2"', 'kernel = "foo"', "particles.kernel",
                       "invalid value \"foo\" (allowed: "),
    "negative end": ('end = 1.5', 'end = -1.5', "time.end", "(allowed: > 0)"),
    "bad eos": ('eos = "tait"', 'eos = "ideal"', "fluid.eos", "(allowed: "),
}


@pytest.mark.parametrize("command", ["run", "check"])
@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_bad_case_file(tmp_path, kind, command):
    old, new, key, what = BAD_FILES[kind]
    path, line = _bad_case(tmp_path, old, new)
    out = tmp_path / "out"
    args = ["run", path, "-o", out] if command == "run" else ["check", path]
    proc = sphcli(*args)
    assert proc.returncode == 2
    msg = error_line(proc)
    assert msg.startswith(f"{path}:{line}: "), msg
    if key:
        assert msg.startswith(f"{path}:{line}: {key}: "), msg
    assert what in msg
    assert not out.exists()
    assert proc.stdout == ""


BAD_SETS = {
    "particles.kernel=foo": ("particles.kernel", "(allowed: "),
    "particles.smoothing=2": ("particles.smoothing", "unknown key (allowed: "),
    "particles.dx=-0.1": ("particles.dx", "(allowed: > 0)"),
    "time.end=soon": ("time.end", "expected a number"),
    "output.formats=[\"png\"]": ("output.formats", "(allowed: vtkhdf, vtu)"),
}


@pytest.mark.parametrize("override", sorted(BAD_SETS))
def test_bad_override(tmp_path, override):
    key, what = BAD_SETS[override]
    out = tmp_path / "out"
    proc = sphcli("run", CASE_2D, "--set", override, "-o", out)
    assert proc.returncode == 2
    msg = error_line(proc)
    assert msg.startswith(f"--set: {key}: "), msg
    assert what in msg
    assert not out.exists()


def test_too_many_threads(tmp_path):
    proc = sphcli("run", CASE_2D, "--threads", "4096", "-o", tmp_path / "out")
    assert proc.returncode == 2
    assert "--threads" in error_line(proc)
    assert not (tmp_path / "out").exists()


def test_unwritable_run_dir_exits_1_naming_the_path(tmp_path):
    """An OSError while writing (here: the run directory's parent is a regular file, which
    stops root too) is exit 1 with one line naming the path that failed."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    proc = sphcli("run", CASE_2D, *TINY, "-o", blocker / "run")
    assert proc.returncode == 1, proc.stderr
    line = error_line(proc)
    assert line.startswith(f"{blocker / 'run'}: "), line
    assert blocker.read_text() == "not a directory\n"


def test_missing_case_file(tmp_path):
    proc = sphcli("run", tmp_path / "nope.toml", "-o", tmp_path / "out")
    assert proc.returncode == 2
    assert "nope.toml" in error_line(proc)
    assert not (tmp_path / "out").exists()


# --- check ------------------------------------------------------------------------------

def test_check_text():
    proc = sphcli("check", CASE_2D)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for needle in ("5000 (2D)", "0.02 m", "0.04 m", "8 with r < H, 12 with r <= H",
                   "62.64 m/s", "Mach", "cfl", "force", "viscous", "steps (estimated)",
                   "memory", "output"):
        assert needle in out, needle


def test_check_json():
    proc = sphcli("check", CASE_3D, "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["particles"] == 101306 and r["dimension"] == 3
    assert r["neighbours_r_lt_H"] == 26 and r["neighbours_r_le_H"] == 32
    assert r["dx"] == 0.027 and r["H"] == pytest.approx(0.054)
    assert r["mach"] == pytest.approx(0.1)
    assert set(r["dt_limits"]) == {"cfl", "force", "viscous"}
    for k in ("c0", "estimated_steps", "memory_bytes", "output_bytes_uncompressed"):
        assert r[k] > 0, k
    assert r["dt"] == pytest.approx(min(r["dt_limits"].values()))


def test_check_json_is_strict_json():
    # No artificial viscosity: no viscous limit, which must be null, not Infinity.
    proc = sphcli("check", CASE_2D, "--json", "--set", "viscosity.monaghan.alpha=0")
    assert proc.returncode == 0, proc.stderr

    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")

    r = json.loads(proc.stdout, parse_constant=reject)
    assert r["dt_limits"]["viscous"] is None


# --- info -------------------------------------------------------------------------------

def test_info(tiny_run):
    run_dir, _ = tiny_run
    proc = sphcli("info", run_dir)
    assert proc.returncode == 0, proc.stderr
    for needle in ("dam_break_2d", "completed", "200", "5 in particles.vtkhdf", "t = 0 .. 0.1",
                   "density", "velocity", "pressure", f"sphcli {__version__}", "numba"):
        assert needle in proc.stdout, needle
    proc = sphcli("info", run_dir, "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["vtkhdf"]["frames"] == 5
    assert r["vtkhdf"]["times"] == pytest.approx([0.0, 0.025, 0.05, 0.075, 0.1])
    assert set(r["vtkhdf"]["fields"]) == {"density", "id", "kind", "pressure", "velocity"}
    assert r["vtkhdf"]["particles_last_frame"] == 200
    assert r["provenance"]["versions"]["sphcli"] == __version__


def test_info_not_a_run_dir(tmp_path):
    proc = sphcli("info", tmp_path)
    assert proc.returncode == 2
    assert "not a sphcli run directory" in error_line(proc)


# --- bench ------------------------------------------------------------------------------

def test_bench_json():
    proc = sphcli("bench", CASE_2D, "--threads", "1,2", "--steps", "3",
                  "--set", "particles.dx=0.1", "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["case"] == "dam_break_2d" and r["particles"] == 200
    assert [x["threads"] for x in r["results"]] == [1, 2]
    for x in r["results"]:
        assert x["particle_steps_per_s"] > 0
        for phase in (*PHASES, "output", "total"):
            assert x["ms_per_step"][phase] >= 0, phase
        assert x["ms_per_step"]["total"] >= sum(x["ms_per_step"][p] for p in PHASES)


def test_bench_default_case_is_the_packaged_one(tmp_path, monkeypatch):
    from sphcli import cli, data

    packaged = REPO / "sphcli" / "data" / "cases" / "dam_break_3d.toml"
    for where in (REPO, tmp_path):
        monkeypatch.chdir(where)
        assert Path(cli._default_bench_case()) == packaged
    # A cases/ folder in the working directory is not the default (it may hold anything).
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "dam_break_3d.toml").write_text("not a case")
    assert Path(cli._default_bench_case()) == packaged
    monkeypatch.setattr(data, "ROOT", tmp_path / "site" / "sphcli" / "data")  # broken install
    with pytest.raises(SystemExit) as e:
        cli._default_bench_case()
    assert e.value.code == 2


def test_bench_default_case_subprocess(tmp_path):
    # Relative to the repo root, as `make bench` runs it; the 3D case made coarse.
    proc = sphcli("bench", "--steps", "1", "--threads", "1", "--set", "particles.dx=0.2",
                  "--json", cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["case"] == "dam_break_3d"


# --- progress bar -----------------------------------------------------------------------

def test_progress_bar_only_on_a_tty(tmp_path):
    err = run_on_tty(["run", CASE_2D, *TINY, "-o", tmp_path / "a"])
    assert "\r" in err and "steps/s" in err and "ETA" in err and "0.1000/0.1 s" in err
    err = run_on_tty(["run", CASE_2D, *TINY, "-o", tmp_path / "b", "-q"])
    assert err.strip() == ""


# --- SIGINT / SIGTERM -------------------------------------------------------------------

def _frames_on_disk(path: Path) -> int:
    # The run is writing the file meanwhile: a read can catch it mid-flush, which h5py
    # reports as OSError, KeyError, ValueError or RuntimeError ("addr overflow"); poll again.
    try:
        return read_vtkhdf(path).n_frames
    except (OSError, KeyError, ValueError, RuntimeError):
        return 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_keeps_frames(tmp_path, sig):

    out = tmp_path / "run"
    # The shipped case to t = 1.5 takes ~45 s: it is stopped long before the end.
    p = subprocess.Popen([sys.executable, "-m", "sphcli.cli", "run", str(CASE_2D), "-o",
                          str(out), "--threads", "2", "--set", "output.every=0.01"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + scaled(120)
        while _frames_on_disk(out / "particles.vtkhdf") < 3:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no frames appeared"
            time.sleep(0.1)
        p.send_signal(sig)
        _, stderr = p.communicate(timeout=scaled(60))
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted" in stderr
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted"
    assert info["signal"] == sig.name
    frames = info["frames"]
    assert frames >= 3
    assert info["t_end"] < 1.5

    run = read_vtkhdf(out / "particles.vtkhdf")
    assert run.n_frames == frames
    assert list(run.times) == pytest.approx([0.01 * k for k in range(frames)])
    for k in range(frames):
        pts, fields = run.frame(k)
        assert pts.shape == (5000, 3) and fields["density"].shape == (5000,)
    diag = read_diagnostics(out / "diagnostics.csv")
    assert len(diag["time"]) == frames
    assert len(read_pvd(out / "particles.pvd")) == frames

    assert vtk_point_counts(out / "particles.vtkhdf") == [5000] * frames
