"""A run directory that survives what users do to it (issue 11, defects 2-5 and part of 8):
a full disk stops the run cleanly with every counted frame intact, --overwrite removes only
sphcli's files, the lock refuses a second writer, `sphcli info` tells a dead run from a
live one and reads a damaged directory without a traceback."""
from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphcli.io.atomic import OutputWriteError
from sphcli.io.lock import LOCK_FILE, RunLock, RunLocked, lock_state
from sphcli.io.read import read_vtkhdf
from sphcli.io.runfiles import CASE_HEADER, sphcli_files
from sphcli.io.vtkhdf import VTKHDFWriter
from sphcli.io.vtu import write_pvd
from sphcli.simulation import RUN_FILES, OutputExists, prepare_run_dir
from timeouts import scaled
from vtkcheck import vtk_point_counts

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
COARSE = ("--set", "particles.dx=0.1", "--threads", "1")


def sphcli(*args, timeout=300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(timeout), **kw)


def start(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def error_line(proc) -> str:
    """The one error line (warnings before it, such as --force's, allowed)."""
    lines = [ln for ln in proc.stderr.strip().splitlines()
             if not ln.startswith("sphcli: warning: ")]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("sphcli: error: "), lines[0]
    return lines[0][len("sphcli: error: "):]


def wait_for(cond, what: str, limit: float = 120.0) -> None:
    deadline = time.monotonic() + scaled(limit)
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def diag_rows(run_dir: Path) -> int:
    p = run_dir / "diagnostics.csv"
    return max(len(p.read_text().splitlines()) - 1, 0) if p.is_file() else 0


def frames_of(path: Path) -> list[np.ndarray]:
    r = read_vtkhdf(path)
    return [r.frame(k)[0] for k in range(r.n_frames)]


def random_frame(rng, n=300):
    return rng.random((n, 2)), {"density": rng.random(n), "velocity": rng.random((n, 2)),
                                "id": np.arange(n), "kind": np.zeros(n, np.uint8)}


# --- defect 2: a write error stops the run; every counted frame is complete ----------------

def test_vtkhdf_no_room_leaves_the_file_as_before(tmp_path, monkeypatch):
    """The disk is reserved before HDF5 writes a frame: a full disk fails there, and the
    file holds exactly the frames before, byte for byte, readable by h5py, sphcli and VTK."""
    import sphcli.io.vtkhdf as vtkhdf

    rng = np.random.default_rng(1)
    w = VTKHDFWriter(tmp_path, 2, {"case": "t"}, compression=1)
    written = []
    for k in range(3):
        pts, f = random_frame(rng)
        w.write(0.1 * k, k, pts, f)
        written.append(pts)
    size = (tmp_path / "particles.vtkhdf").stat().st_size

    def full(path, nbytes):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(vtkhdf, "_reserve", full)
    with pytest.raises(OutputWriteError) as e:
        w.write(0.3, 3, *random_frame(rng))
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(w.path)
    assert "frame 3 not written" in e.value.strerror
    assert "the 3 frames before it are complete" in e.value.strerror
    assert w.n_frames == 3 and (tmp_path / "particles.vtkhdf").stat().st_size == size
    got = frames_of(w.path)
    assert len(got) == 3 and all(np.array_equal(g[:, :2], r) for g, r in zip(got, written))
    assert vtk_point_counts(w.path) == [300] * 3
    # Room again: the next frame goes on from there.
    monkeypatch.undo()
    pts, f = random_frame(rng)
    w.write(0.3, 3, pts, f)
    assert np.array_equal(frames_of(w.path)[3][:, :2], pts)


def test_vtkhdf_flush_error_is_raised_and_the_frame_not_counted(tmp_path, monkeypatch):
    """An error HDF5 reports only when it writes its cache (h5py used to drop it in a
    destructor: frames of zeros) is raised, and NSteps does not advance."""
    rng = np.random.default_rng(2)
    w = VTKHDFWriter(tmp_path, 2, {}, compression=0)
    w.write(0.0, 0, *random_frame(rng))
    real = h5py.Dataset.flush

    def broken(self):
        raise RuntimeError("Can't flush (file write failed: errno = 5, error message = "
                           "'Input/output error')")

    monkeypatch.setattr(h5py.Dataset, "flush", broken)
    with pytest.raises(OutputWriteError) as e:
        w.write(0.1, 1, *random_frame(rng))
    assert e.value.errno == errno.EIO and "Input/output error" in str(e.value)
    monkeypatch.setattr(h5py.Dataset, "flush", real)
    assert w.n_frames == 1
    with h5py.File(w.path, "r") as f:
        assert int(f["VTKHDF/Steps"].attrs["NSteps"]) == 1
    assert read_vtkhdf(w.path).n_frames == 1


def _limit_file_size(nbytes):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # then write() fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return preexec


def check_failed_run(run_dir: Path, proc, errtext: str) -> None:
    """The contract after a write error: exit 1, one line naming particles.vtkhdf, run.json
    says failed: I/O error, the counted frames are complete and readable, info works."""
    assert proc.returncode == 1, proc.stderr
    line = error_line(proc)
    assert line.startswith(f"{run_dir / 'particles.vtkhdf'}: {errtext}"), line
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"].startswith("failed: I/O error: "), info["status"]
    assert str(run_dir / "particles.vtkhdf") in info["status"]
    n = info["frames"]
    assert n >= 2
    r = read_vtkhdf(run_dir / "particles.vtkhdf")
    assert r.n_frames == n
    diag = np.loadtxt(run_dir / "diagnostics.csv", delimiter=",", skiprows=1, ndmin=2)
    assert diag.shape[0] == n  # a row per counted frame, none for the failed one
    for k in range(n):
        pts, fields = r.frame(k)
        assert np.all(np.isfinite(pts)) and np.abs(pts).max() > 0.5  # not zeros
        assert fields["density"].min() > 500  # not zeros: the summation deficit at walls at most halves it
        assert r.times[k] == pytest.approx(diag[k, 0], abs=1e-12)
    assert vtk_point_counts(run_dir / "particles.vtkhdf") == [r.frame(0)[0].shape[0]] * n
    assert not (run_dir / ".sphcli-reserve").exists() and not (run_dir / LOCK_FILE).exists()
    p = sphcli("info", run_dir)
    assert p.returncode == 0, p.stderr
    assert f"{n} in particles.vtkhdf" in p.stdout and "failed: I/O error" in p.stdout


def test_run_on_a_file_size_limit_stops_cleanly(tmp_path):
    """A real OS-level write failure, unprivileged: RLIMIT_FSIZE makes every write past the
    limit fail with EFBIG, as a full disk does with ENOSPC."""
    args = ("run", CASE_2D, "--set", "particles.dx=0.05", "--set", 'output.formats=["vtkhdf"]',
            "--threads", "1", "-q")
    warm = sphcli(*args, "--end-time", "0.05", "-o", tmp_path / "warm")  # compile unlimited
    assert warm.returncode == 0, warm.stderr
    run_dir = tmp_path / "r"
    proc = sphcli(*args, "--end-time", "3.0", "-o", run_dir,
                  preexec_fn=_limit_file_size(1_500_000))
    check_failed_run(run_dir, proc, "File too large")


def _can_mount_tmpfs() -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare command"
    p = subprocess.run(["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"],
                       capture_output=True, text=True)
    return None if p.returncode == 0 else f"cannot mount a tmpfs here: {p.stderr.strip()}"


def test_run_on_a_full_tmpfs_stops_cleanly(tmp_path):
    """The defect as reported: a 2 MB tmpfs as -o (mounted in a user namespace, so only
    where unprivileged namespaces are allowed; the file-size-limit test covers the rest)."""
    why = _can_mount_tmpfs()
    if why:
        pytest.skip(why)
    warm = sphcli("run", CASE_2D, "--set", "particles.dx=0.05", "--end-time", "0.05",
                  "--threads", "1", "-q", "-o", tmp_path / "warm")
    assert warm.returncode == 0, warm.stderr
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=2m tmpfs {mnt} && "
              f"{sys.executable} -m sphcli.cli run {CASE_2D} --set particles.dx=0.05 "
              f"--end-time 2.0 --threads 1 -q --force -o {mnt}/r 2> {tmp_path}/err; "
              f"echo $? > {tmp_path}/rc; cp -r {mnt}/r {tmp_path}/r")
    subprocess.run(["unshare", "-rm", "sh", "-c", script], check=True,
                   timeout=scaled(300))
    rc = int((tmp_path / "rc").read_text())
    err = (tmp_path / "err").read_text()
    # The copy names the tmpfs path: check it as the user saw it, with the copy's files.
    proc = subprocess.CompletedProcess([], rc, "", err.replace(f"{mnt}/r", str(tmp_path / "r")))
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    info["status"] = info["status"].replace(f"{mnt}/r", str(tmp_path / "r"))
    (tmp_path / "r" / "run.json").write_text(json.dumps(info))
    check_failed_run(tmp_path / "r", proc, "No space left on device")
    # The VTU index lists exactly the frames on disk, each file complete.
    from sphcli.io.read import read_pvd
    vtu = read_pvd(tmp_path / "r" / "particles.pvd")
    assert len(vtu) >= info["frames"] and all(p.is_file() for _, p in vtu)
    assert not list((tmp_path / "r").rglob("*.tmp"))


def test_run_json_on_a_full_disk(tmp_path, monkeypatch, capsys):
    """run.json's end: from the reserve; if even that fails, compact; failing that, stderr
    says it is stale (and a run that failed already is not made to fail twice)."""
    import sphcli.simulation as sim_mod

    class Sim:
        status, steps, frames, t, signum = "failed: I/O error: x: full", 10, 2, 0.1, None

        def stats(self):
            return {"wall_time_s": 1.0}

    rj = sim_mod.RunJSON(tmp_path / "run.json", {"case": "c", "status": "running"})
    assert (tmp_path / ".sphcli-reserve").stat().st_size == rj.RESERVE_BYTES
    fail = {"writes": 1}  # how many of the next writes fail

    def failing(path, data):
        if fail["writes"]:
            fail["writes"] -= 1
            raise OutputWriteError(errno.ENOSPC, "No space left on device", str(path))
        (tmp_path / "run.json").write_text(data)

    monkeypatch.setattr(sim_mod, "write_atomic", failing)
    rj.on_end(Sim())
    assert not (tmp_path / ".sphcli-reserve").exists()
    brief = json.loads((tmp_path / "run.json").read_text())
    assert brief["status"] == Sim.status and brief["frames"] == 2
    assert "\n" not in (tmp_path / "run.json").read_text().strip()  # compact
    # Neither write works: one line on stderr, no exception for a run that failed already.
    fail["writes"] = 2
    rj.on_end(Sim())
    err = capsys.readouterr().err
    assert "run.json: the run's end is not recorded" in err and Sim.status in err
    # A run that had completed: the failure to record it is an error of its own.
    Sim.status = "completed"
    fail["writes"] = 2
    with pytest.raises(OutputWriteError):
        rj.on_end(Sim())


# --- defect 3: --overwrite removes only sphcli's files --------------------------------------

def _fake_run(d: Path) -> tuple[list[Path], list[Path]]:
    """A run directory with sphcli's files and a user's files among them."""
    ours = [d / "run.json", d / "case.toml", d / "diagnostics.csv", d / "particles.vtkhdf",
            d / "particles.pvd", d / "run.log", d / "bodies.csv", d / "bodies.h5",
            d / "probes.csv", d / "vtu/particles_000000.vtu", d / "vtu/particles_000001.vtu",
            d / "vtu/particles_000002.vtu.tmp", d / "bodies/tank_000000.vtu",
            d / "export/particles.pvd", d / "export/vtu/particles_000000.vtu",
            d / "export/particles.xdmf", d / "export/particles.h5", d / ".sphcli-reserve",
            d / "run.json.tmp"]
    mine = [d / "notes.txt", d / "vtu/my_render.png", d / "vtu/particles_final.vtu",
            d / "bodies/mesh.pvd", d / "bodies/drawing.svg", d / "export/report.md",
            d / "export/vtu/keep.vtu", d / "mydata/particles_000000.vtu", d / "sweep.log"]
    for p in ours + mine:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")
    write_pvd(d / "bodies/tank.pvd", [(0.0, "tank_000000.vtu")], {"case": "c"})
    ours.append(d / "bodies/tank.pvd")
    return ours, mine


def test_overwrite_removes_only_sphcli_files(tmp_path):
    d = tmp_path / "run"
    ours, mine = _fake_run(d)
    assert sorted(sphcli_files(d, RUN_FILES)) == sorted(ours)
    with pytest.raises(OutputExists, match="holds results of an earlier run"):
        prepare_run_dir(d, overwrite=False)
    assert all(p.exists() for p in ours + mine)
    prepare_run_dir(d, overwrite=True)
    assert not any(p.exists() for p in ours)
    assert all(p.read_text() == "x" for p in mine)
    # Folders that only held sphcli's files are gone; the others stay.
    for p in mine:
        assert p.parent.is_dir()


def test_overwrite_removes_emptied_folders(tmp_path):
    d = tmp_path / "run"
    for rel in ("run.json", "vtu/particles_000000.vtu", "export/vtu/particles_000000.vtu",
                "export/particles.pvd"):
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text("x")
    prepare_run_dir(d, overwrite=True)
    assert sorted(p.name for p in d.iterdir()) == []


def test_a_users_case_toml_is_not_ours(tmp_path):
    """case.toml counts as sphcli's only next to a run.json or with the header a run
    writes; a user's case.toml in the folder is never removed."""
    d = tmp_path / "d"
    d.mkdir()
    (d / "case.toml").write_text("[meta]\nname = 'mine'\n")
    assert sphcli_files(d, RUN_FILES) == []
    prepare_run_dir(d, overwrite=True)
    assert (d / "case.toml").read_text() == "[meta]\nname = 'mine'\n"
    (d / "case.toml").write_text(CASE_HEADER + "[meta]\n")
    assert sphcli_files(d, RUN_FILES) == [d / "case.toml"]


def test_run_overwrite_keeps_user_files(tmp_path):
    d = tmp_path / "run"
    first = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, "-q")
    assert first.returncode == 0, first.stderr
    assert (d / "case.toml").read_text().startswith(CASE_HEADER)
    (d / "vtu" / "notes.txt").write_text("mine")
    (d / "export").mkdir()
    (d / "export" / "particles.pvd").write_text("old export")
    (d / "export" / "report.md").write_text("mine")
    (d / "analysis.py").write_text("mine")
    again = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, "-q")
    assert again.returncode == 2 and "--overwrite" in error_line(again)
    again = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, "-q",
                   "--overwrite")
    assert again.returncode == 0, again.stderr
    for rel in ("vtu/notes.txt", "export/report.md", "analysis.py"):
        assert (d / rel).read_text() == "mine", rel
    assert not (d / "export" / "particles.pvd").exists()
    assert sorted(p.name for p in (d / "vtu").glob("particles_*.vtu")) == [
        "particles_000000.vtu", "particles_000001.vtu"]
    assert json.loads((d / "run.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("overwrite", [False, True])
def test_run_refuses_to_overwrite_its_case_file(tmp_path, overwrite):
    d = tmp_path / "study"
    d.mkdir()
    case = d / "case.toml"
    shutil.copy(CASE_2D, case)
    before = case.read_bytes()
    proc = sphcli("run", case, *COARSE, "--end-time", "0.05", "-o", d,
                  *(["--overwrite"] if overwrite else []))
    assert proc.returncode == 2
    line = error_line(proc)
    assert "over the case file being run" in line and str(case) in line
    assert case.read_bytes() == before
    assert sorted(p.name for p in d.iterdir()) == ["case.toml"]  # nothing written
    # The same file by another path (a relative one, through a symlink) is the same file.
    (tmp_path / "link").symlink_to(d)
    proc = sphcli("run", "link/case.toml", *COARSE, "-o", "link", cwd=tmp_path)
    assert proc.returncode == 2 and "over the case file being run" in error_line(proc)


# --- defect 4: the lock ---------------------------------------------------------------------

def test_lock_refuses_a_second_holder_and_releases(tmp_path):
    code = ("import sys; from sphcli.io.lock import RunLock, RunLocked\n"
            "try:\n    RunLock(sys.argv[1]).acquire()\n"
            "except RunLocked as e:\n    print(e.holder['pid'], e); sys.exit(3)\n")
    with RunLock(tmp_path, command=["sphcli", "run", "x.toml"]) as lock:
        assert lock.held and lock_state(tmp_path).alive
        holder = json.loads((tmp_path / LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid() and holder["command"] == ["sphcli", "run", "x.toml"]
        p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                           text=True, timeout=scaled(60))
        assert p.returncode == 3, p.stderr
        assert p.stdout.startswith(str(os.getpid()))
        assert f"process {os.getpid()} on " in p.stdout and "sphcli run x.toml" in p.stdout
    assert not (tmp_path / LOCK_FILE).exists() and lock_state(tmp_path).state == "none"
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                       text=True, timeout=scaled(60))
    assert p.returncode == 0, p.stdout + p.stderr


def test_lock_left_by_a_dead_process(tmp_path):
    """A lock file nobody holds (its writer was killed) is "dead"; the next run takes it."""
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 999999, "host": "h"}))
    st = lock_state(tmp_path)
    assert st.state == "dead" and st.holder["pid"] == 999999
    with RunLock(tmp_path):
        assert lock_state(tmp_path).alive
    with pytest.raises(RunLocked), RunLock(tmp_path), RunLock(tmp_path):
        pass


def test_concurrent_runs_and_kill_9(tmp_path):
    """Defects 4 and 5: a second run into a live run's directory is refused (exit 2, naming
    the first), --overwrite included; info says the first is alive, then, after kill -9,
    that it died and what it left; the next run takes over."""
    d = tmp_path / "run"
    first = start("run", CASE_2D, *COARSE, "--end-time", "50", "-o", d, "-q")
    try:
        wait_for(lambda: (d / "run.json").is_file() and diag_rows(d) >= 2, "the first run")
        before = {p: p.stat().st_mtime_ns for p in d.rglob("*") if p.is_file()}
        for extra in ([], ["--overwrite"]):
            second = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, *extra)
            assert second.returncode == 2, second.stderr
            line = error_line(second)
            assert "another sphcli is writing this run directory" in line
            assert f"process {first.pid} on " in line and "--end-time 50" in line
        assert (d / "particles.vtkhdf").stat().st_mtime_ns >= before[d / "particles.vtkhdf"]
        assert all(p.exists() for p in before)  # --overwrite removed nothing
        live = sphcli("info", d)
        assert live.returncode == 0, live.stderr
        assert f"running (process {first.pid} on " in live.stdout and "alive" in live.stdout
        exp = sphcli("export", d, "-q", "-o", tmp_path / "exp")
        assert exp.returncode == 0, exp.stderr
        assert "is still being written" in exp.stderr
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=scaled(60))
    assert first.returncode == -signal.SIGKILL
    assert json.loads((d / "run.json").read_text())["status"] == "running"
    dead = sphcli("info", d)
    assert dead.returncode == 0, dead.stderr
    n = read_vtkhdf(d / "particles.vtkhdf").n_frames
    t = read_vtkhdf(d / "particles.vtkhdf").times[-1]
    assert "killed or crashed (run.json says running but no process holds the lock" in dead.stdout
    assert f"on disk: {n} frames to t = {t:g} s" in dead.stdout
    assert "steps       None" not in dead.stdout and "(not finished)" in dead.stdout
    r = json.loads(sphcli("info", d, "--json").stdout)
    assert r["writer"]["state"] == "dead" and r["writer"]["holder"]["pid"] == first.pid
    assert r["on_disk"]["frames"] == n
    again = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, "-q", "--overwrite")
    assert again.returncode == 0, again.stderr
    assert "completed" in sphcli("info", d).stdout
    assert not (d / LOCK_FILE).exists()


# --- defect 8 (part): info on a damaged run directory ----------------------------------------

@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("fin") / "run"
    p = sphcli("run", CASE_2D, *COARSE, "--end-time", "0.05", "-o", d, "-q")
    assert p.returncode == 0, p.stderr
    return d


@pytest.mark.parametrize("damage,problem", [
    ({"run.json": '{"case": "x", '}, "run.json: unreadable (Expecting"),
    ({"run.json": "[1, 2]"}, "run.json: unreadable (a JSON list, not an object)"),
    ({"run.json": b"\xff\xfe\x00"}, "run.json: unreadable ("),
    ({"particles.pvd": "cut"}, "particles.pvd: unreadable (truncated or not valid XML"),
    ({"particles.vtkhdf": "cut"}, "particles.vtkhdf: unreadable ("),
    ({"diagnostics.csv": b"\xff\xfe"}, "diagnostics.csv: unreadable ("),
])
def test_info_on_a_damaged_run(finished_run, tmp_path, damage, problem):
    d = tmp_path / "run"
    shutil.copytree(finished_run, d)
    for name, content in damage.items():
        if content == "cut":
            data = (d / name).read_bytes()
            (d / name).write_bytes(data[: len(data) // 2])
        elif isinstance(content, bytes):
            (d / name).write_bytes(content)
        else:
            (d / name).write_text(content)
    for args in ((), ("--json",)):
        p = sphcli("info", d, *args)
        assert p.returncode == 2, p.stdout + p.stderr
        assert "Traceback" not in p.stderr
        errs = p.stderr.strip().splitlines()
        assert len(errs) == 1 and errs[0].startswith("sphcli: error: ") and problem in errs[0]
    # What is readable is still described.
    p = sphcli("info", d)
    assert "run " + str(d) in p.stdout and "problem" in p.stdout
    if "particles.vtkhdf" not in damage:
        assert "2 in particles.vtkhdf" in p.stdout


def test_info_truncated_pvd_counts_its_entries(finished_run, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(finished_run, d)
    text = (d / "particles.pvd").read_text()
    (d / "particles.pvd").write_text(text[: text.index("</Collection>")])
    p = sphcli("info", d)
    assert p.returncode == 2 and "2 complete entries in it" in p.stderr


# --- the other writers' failure paths --------------------------------------------------------

def test_vtu_write_failure_leaves_no_temporary_file(tmp_path, monkeypatch):
    import sphcli.io.vtu as vtu

    w = vtu.VTUWriter(tmp_path, 2, {"case": "c"})
    rng = np.random.default_rng(3)
    w.write(0.0, 0, *random_frame(rng, 10))

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(vtu.os, "replace", full)
    with pytest.raises(OutputWriteError) as e:
        w.write(0.1, 1, *random_frame(rng, 10))
    assert e.value.filename == str(tmp_path / "vtu" / "particles_000001.vtu")
    assert e.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert w.n_frames == 1 and not list(tmp_path.rglob("*.tmp"))
    from sphcli.io.read import read_pvd
    assert len(read_pvd(tmp_path / "particles.pvd")) == 1


def test_diagnostics_write_failure_names_the_file(tmp_path):
    from sphcli.io.diagnostics import DiagnosticsCSV

    csv = DiagnosticsCSV(tmp_path / "diagnostics.csv", ["time", "step"])

    class Full:
        def write(self, s):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    csv._csv = __import__("csv").writer(Full())
    with pytest.raises(OutputWriteError) as e:
        csv.write({"time": 0.0, "step": 0})
    assert e.value.filename == str(tmp_path / "diagnostics.csv")
    csv.close()


def test_run_log_on_a_full_disk_says_so_once(tmp_path, capsys):
    import logging

    from sphcli.runlog import run_logging

    log = logging.getLogger("sphcli.test")
    with run_logging(tmp_path) as h:
        log.info("first")

        class Full:
            def write(self, s):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

            def flush(self):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

            def close(self):
                pass

        h.stream.flush()
        h.stream = Full()
        for k in range(3):
            log.info("more %d", k)
    err = capsys.readouterr().err
    assert err.count("sphcli: warning: ") == 1 and "No space left on device" in err
    assert "Traceback" not in err and "Logging error" not in err
    assert "first" in (tmp_path / "run.log").read_text()


def test_info_on_a_run_that_has_just_started(tmp_path):
    """Only the lock is there yet: info says who is running, not "not a run directory"."""
    with RunLock(tmp_path, command=["sphcli", "run", "c.toml"]):
        p = sphcli("info", tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"running (process {os.getpid()} on " in p.stdout and "sphcli run c.toml" in p.stdout
    p = sphcli("info", tmp_path)
    assert p.returncode == 2 and "not a sphcli run directory" in error_line(p)
