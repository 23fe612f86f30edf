"""`mpiexec -n 2 sphcli run` (sphcli.mpi, docs/mpi.md) against the same case in one process:
a 2D dam break (migration across the cut and rebalancing happen in it), a 3D dam break, a
periodic channel between walls of boundary particles (periodic along the axis that is not
cut); the 2-rank run's files read back like the one-process run's; a blow-up stops every
rank with the one-process message; what is not built is refused, each refusal tested.

The MPI comes from the test extra (mpi4py + MPICH's wheel): its absence is a failure, not a
skip. One thread per rank (results do not depend on the thread count).

The 2-rank runs are bit-identical to the one-process runs in every dataset and CSV value
(tests/runcompare.py; the wall-clock column aside), not only close: every particle carries
the key of its place in the one-process order (its cell and its rank within the cell at the
last sort), so each rank's stable counting sort puts the cells its owned particles use in
that order, and every pair sum, the dt reduction (a max) and rank 0's gathered diagnostics
and probe sums run in the one-process order (sphcli/mpi/solver.py).
"""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from runcompare import differences
from sphcli.case import load_case
from sphcli.io.read import read_csv, read_pvd, read_vtkhdf
from sphcli.model import derive
from sphcli.mpi import decompose, ranks_from_env
from sphcli.mpi.run import REFUSALS, MPIRefused, refuse, refuse_count
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASES = REPO / "cases"
BIN = Path(sys.executable).parent
MPIEXEC = BIN / "mpiexec"
SPHCLI = BIN / "sphcli"
RANKS = 2

# 2D: 200 particles, 300 steps to t ~ 0.12 s: the column's top falls through the cut at
# y = 1 m (migration) and the upper slab empties past the 10 % threshold (rebalancing, at
# step 257).
DAM_2D = (CASES / "dam_break_2d.toml", ("particles.dx=0.1", "time.max_steps=300",
                                         "output.every=0.02"))
# 3D: 2000 particles, 100 steps.
DAM_3D = (CASES / "dam_break_3d.toml", ("particles.dx=0.1", "time.max_steps=100",
                                         "output.every=0.01", 'output.formats=["vtkhdf"]'))
# A channel periodic along x between two plates of boundary particles, cut along y.
CHANNEL = (CASES / "poiseuille_2d.toml", (
    "particles.dx=0.00005", "domain.upper=[0.0005, 0.001075]",
    "blocks.0.upper=[0.0005, 0.001]", "blocks.1.upper=[0.0005, 0.0]",
    "blocks.2.upper=[0.0005, 0.001075]", "time.max_steps=100", "output.every=0.01",
    'output.formats=["vtkhdf"]'))


def _env() -> dict:
    env = dict(os.environ)
    for k in ("PMI_SIZE", "PMI_RANK", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"):
        env.pop(k, None)
    return env


def _sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def sphcli(*args, ranks: int = 1, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """sphcli ARGS in one process, or under the extra's mpiexec with `ranks` ranks."""
    cmd = [str(SPHCLI), *args]
    if ranks > 1:
        cmd = [str(MPIEXEC), "-n", str(ranks), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=_env(),
                          timeout=scaled(timeout))


def run_pair(tmp: Path, case: Path, overrides) -> tuple[Path, Path]:
    one, two = tmp / "one", tmp / "two"
    for out, ranks in ((one, 1), (two, RANKS)):
        r = sphcli("run", str(case), "-o", str(out), "--threads", "1", "-q",
                   *_sets(overrides), ranks=ranks)
        assert r.returncode == 0, r.stderr
    return one, two


def assert_bit_identical(one: Path, two: Path) -> None:
    """Every frame dataset, VTU file, .pvd index and CSV value of the two run directories
    bit for bit (the wall-clock column aside), with the same particle count."""
    assert differences(one, two) == []
    a, b = read_vtkhdf(one / "particles.vtkhdf"), read_vtkhdf(two / "particles.vtkhdf")
    assert a.n_frames == b.n_frames > 1
    assert np.array_equal(a.n_points, b.n_points)


@pytest.fixture(scope="module")
def dam2d(tmp_path_factory):
    return run_pair(tmp_path_factory.mktemp("dam2d"), *DAM_2D)


def test_the_mpi_extra_is_installed():
    """make test runs these tests under the test extra's MPI: no skipping without it."""
    import mpi4py  # noqa: F401 - an ImportError fails the test

    assert MPIEXEC.is_file(), f"{MPIEXEC}: missing (pip install -e '.[test]' installs MPICH)"


def test_mpi_2d_dam_break_is_bit_identical_to_one_process(dam2d):
    assert_bit_identical(*dam2d)


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_three_ranks_are_bit_identical_too(dam2d, tmp_path):
    """Three slabs: a middle rank with ghosts from both sides."""
    out = tmp_path / "three"
    r = sphcli("run", str(DAM_2D[0]), "-o", str(out), "--threads", "1", "-q",
               *_sets(DAM_2D[1]), ranks=3)
    assert r.returncode == 0, r.stderr
    assert_bit_identical(dam2d[0], out)
    d = json.loads((out / "run.json").read_text())["decomposition"]
    assert d["ranks"] == 3 and len(d["cuts"]) == 2 and d["migrated"] > 0


def test_mpi_2d_dam_break_migrates_and_rebalances(dam2d):
    one, two = dam2d
    info = json.loads((two / "run.json").read_text())
    d = info["decomposition"]
    assert info["mpi_ranks"] == RANKS and d["ranks"] == RANKS
    assert d["axis"] == "y"  # the column is 1 m wide, 2 m high
    assert d["migrated"] > 0  # particles crossed the cut between steps
    assert d["rebalances"] >= 1 and d["rebalance_steps"]
    assert d["moved_by_rebalance"] > 0
    assert d["cuts"][0] < d["initial_cuts"][0]  # the fluid fell: the cut followed it
    assert sum(d["particles_per_rank"]) == info["particles"] == 200
    assert all(g > 0 for g in d["ghosts_per_rank"])
    assert d["halo_passes"] == ["density", "forces"]


def test_mpi_outputs_read_back_like_one_process(dam2d):
    one, two = dam2d
    ours = {p.relative_to(one).as_posix() for p in one.rglob("*")}
    theirs = {p.relative_to(two).as_posix() for p in two.rglob("*")}
    assert ours == theirs
    assert [t for t, _ in read_pvd(one / "particles.pvd")] == \
        [t for t, _ in read_pvd(two / "particles.pvd")]
    for name in ("diagnostics.csv", "probes.csv"):  # (values: bit-identical above)
        a, b = read_csv(one / name), read_csv(two / name)
        assert list(a) == list(b), name
        assert all(a[c].size == b[c].size > 1 for c in a), name
    ja, jb = (json.loads((d / "run.json").read_text()) for d in (one, two))
    for k in ("status", "steps", "frames", "t_end", "particles", "dimension", "dx", "H",
              "c0"):
        assert ja[k] == jb[k], k
    log = (two / "run.log").read_text()
    assert log.count("sphcli 0.1.0: dam_break_2d:") == 1  # rank 0 alone logs
    with open(two / "diagnostics.csv", newline="") as f:
        assert len(list(csv.reader(f))) == ja["frames"] + 1  # one row per frame, once


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_3d_dam_break_is_bit_identical_to_one_process(tmp_path):
    one, two = run_pair(tmp_path, *DAM_3D)
    assert_bit_identical(one, two)
    d = json.loads((two / "run.json").read_text())["decomposition"]
    assert d["axis"] == "z"


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_periodic_channel_between_walls(tmp_path):
    """Periodic along x (not cut), boundary particles: the wall-state pass deepens the
    halo by one support radius."""
    one, two = run_pair(tmp_path, *CHANNEL)
    assert_bit_identical(one, two)
    d = json.loads((two / "run.json").read_text())["decomposition"]
    assert d["axis"] == "y"
    assert d["halo_passes"] == ["density", "walls", "forces"]


# Every option that adds a chained pass at once: the halo is 7.5 H deep.
OPTIONS = (CASES / "dam_break_2d.toml", (
    "particles.dx=0.1", "time.max_steps=60", "output.every=0.005",
    'output.formats=["vtkhdf"]', 'particles.density="continuity"',
    "density_diffusion.enabled=true", "shifting.enabled=true",
    "viscosity.radial_averaging.gain=0.5", "container.boundary_layers=2",
    'container.slip="free"', "transport.enabled=true"))


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_every_chained_pass_is_bit_identical(tmp_path):
    """Continuity density with diffusion, shifting, radial averaging, the transport
    velocity, the container as 2 layers of free-slip boundary particles."""
    one, two = run_pair(tmp_path, *OPTIONS)
    assert_bit_identical(one, two)
    d = json.loads((two / "run.json").read_text())["decomposition"]
    assert d["halo_passes"] == ["density", "walls", "forces", "transport", "radial",
                                "divergence", "shift"]
    assert d["halo_width"] == pytest.approx(7.5 * 0.2)


def test_mpi_blow_up_stops_every_rank_with_the_one_process_message(tmp_path):
    sets = _sets(("particles.dx=0.1", "time.dt=0.01", "time.end=0.5"))
    r1 = sphcli("run", str(DAM_2D[0]), "-o", str(tmp_path / "one"), "--threads", "1", "-q",
                *sets)
    r2 = sphcli("run", str(DAM_2D[0]), "-o", str(tmp_path / "two"), "--threads", "1", "-q",
                *sets, ranks=RANKS)
    assert r1.returncode == r2.returncode == 1
    assert r2.stderr.count("sphcli: error: simulation failed: blow-up") == 1
    s1, s2 = (json.loads((tmp_path / d / "run.json").read_text()) for d in ("one", "two"))
    assert s1["status"] == s2["status"] and s1["status"].startswith("failed: blow-up")
    assert s1["frames"] == s2["frames"]  # the last good state is the final frame in both
    assert differences(tmp_path / "one", tmp_path / "two") == []


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_ctrl_c_stops_every_rank(tmp_path):
    """SIGINT to mpiexec (it passes it on to the ranks): every rank stops at the same step
    boundary, exit 130, run.json "interrupted", the frames so far intact."""
    out = tmp_path / "run"
    cmd = [str(MPIEXEC), "-n", str(RANKS), str(SPHCLI), "run", str(DAM_2D[0]), "-o",
           str(out), "--threads", "1", "-q", "--set", "particles.dx=0.05", "--set",
           "time.end=10", "--set", "output.every=0.02"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=_env())
    deadline = time.monotonic() + scaled(60)
    try:
        while time.monotonic() < deadline:  # two frames: the stepping is on
            diag = out / "diagnostics.csv"
            if diag.exists() and diag.read_text().count("\n") >= 3:
                break
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=scaled(60))
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert f"sphcli run --resume {out} continues it" in err
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and info["frames"] >= 2
    assert read_vtkhdf(out / "particles.vtkhdf").n_frames == info["frames"]


# Rank 0 alone meets a file size limit (set after MPI started: MPICH's shared memory needs
# large files), so writes past it fail with EFBIG as on a full disk.
_LIMITED = ("import resource, signal, sys\n"
            "from mpi4py import MPI\n"
            "c = MPI.COMM_WORLD; c.alltoall([b'x' * 100000] * c.size); c.Barrier()\n"
            "if c.rank == 0:\n"
            "    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "    resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))\n"
            "sys.argv = ['sphcli'] + sys.argv[1:]\n"
            "from sphcli.cli import main\nmain()\n")


# slow (make test-slow): make test keeps the 2D runs; CI's 20 minutes on 2 cores
@pytest.mark.slow
def test_mpi_write_error_on_rank_0_aborts_the_job(tmp_path):
    """An error on one rank alone (here rank 0's writer): one message naming the file,
    run.json "failed: I/O error", the frames so far complete, and MPI_Abort ends the other
    rank (no hang)."""
    out = tmp_path / "run"
    cmd = [str(MPIEXEC), "-n", str(RANKS), sys.executable, "-c", _LIMITED, "run",
           str(DAM_2D[0]), "-o", str(out), "--threads", "1", "-q",
           *_sets(("particles.dx=0.05", 'output.formats=["vtkhdf"]', "output.every=0.01",
                   "time.end=3.0"))]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=scaled(90))
    assert r.returncode == 1, r.stderr
    assert r.stderr.count("sphcli: error:") == 1, r.stderr
    assert f"sphcli: error: {out / 'particles.vtkhdf'}: File too large" in r.stderr
    assert "(rank 0; the MPI job is aborted)" in r.stderr
    info = json.loads((out / "run.json").read_text())
    assert info["status"].startswith("failed: I/O error: ")
    assert read_vtkhdf(out / "particles.vtkhdf").n_frames == info["frames"] >= 2


# checkpoints every 1/64 s (and at the end), frames every 1/64 s, probes every 1/128 s
CHECKPOINTED = ("particles.dx=0.1", "output.every=0.015625", "output.probe_every=0.0078125",
                "output.checkpoint_every=0.015625")


def _one_and_checkpointed(tmp_path: Path, ranks: int) -> tuple[Path, Path]:
    """The 2D dam break in one process to t = 1/8 s (one), and on `ranks` ranks to 1/16 s
    (two, with its checkpoints)."""
    one, two = tmp_path / "one", tmp_path / "two"
    r = sphcli("run", str(DAM_2D[0]), "-o", str(one), "--threads", "1", "-q",
               *_sets((*CHECKPOINTED, "time.end=0.125")))
    assert r.returncode == 0, r.stderr
    r = sphcli("run", str(DAM_2D[0]), "-o", str(two), "--threads", "1", "-q",
               *_sets((*CHECKPOINTED, "time.end=0.0625")), ranks=ranks)
    assert r.returncode == 0, r.stderr
    return one, two


def test_mpi_checkpoint_resumes_in_one_process_bit_identically(tmp_path):
    """An MPI run's checkpoints are the one-process run's: rank 0 gathers the particles
    in the one-process slot order. A 2-rank run to t = 1/16 s (checkpoints every 1/64 s
    and at the end), resumed in one process to 1/8 s, is the one-process run to 1/8 s."""
    one, two = _one_and_checkpointed(tmp_path, RANKS)
    assert (two / "checkpoint.h5").is_file() and (two / "checkpoint.prev.h5").is_file()
    assert json.loads((two / "run.json").read_text())["checkpoints"] >= 4
    r = sphcli("run", "--resume", str(two), "--end-time", "0.125", "-q")
    assert r.returncode == 0, r.stderr
    assert differences(one, two) == []


# (1 -> 2 ranks in make test; 2 -> 2 and 2 -> 3 in make test-slow)
@pytest.mark.parametrize("first, then", [
    (1, RANKS),
    pytest.param(RANKS, RANKS, marks=pytest.mark.slow),
    pytest.param(RANKS, 3, marks=pytest.mark.slow)])
def test_resume_over_ranks_is_bit_identical(tmp_path, first, then):
    """A checkpoint of a run on `first` ranks resumed on `then` ranks to 1/8 s: the
    one-process run to 1/8 s (checkpoints hold the one-process slot order)."""
    one, two = _one_and_checkpointed(tmp_path, first)
    r = sphcli("run", "--resume", str(two), "--end-time", "0.125", "-q", ranks=then)
    assert r.returncode == 0, r.stderr
    assert differences(one, two) == []
    info = json.loads((two / "run.json").read_text())
    assert info["resumes"][-1]["mpi_ranks"] == then
    assert info["decomposition"]["ranks"] == then


def test_mpiexec_resume_refuses_what_mpi_runs_refuse(tmp_path):
    """A one-process run with a body, resumed under mpiexec: refused before anything."""
    run_dir = tmp_path / "box"
    r = sphcli("run", str(CASES / "floating_box_2d.toml"), "-o", str(run_dir), "--threads",
               "1", "-q", *_sets(("particles.dx=0.04", "time.max_steps=5")))
    assert r.returncode == 0, r.stderr
    before = (run_dir / "run.json").read_text()
    r = sphcli("run", "--resume", str(run_dir), "--end-time", "1.0", ranks=RANKS)
    assert r.returncode == 2
    assert r.stderr.count("sphcli: error:") == 1, r.stderr
    assert "bodies: 1 [[bodies]] with 2 MPI ranks" in r.stderr
    assert (run_dir / "run.json").read_text() == before  # untouched


# -- what is refused ----------------------------------------------------------------------

REFUSED = {  # REFUSALS' key -> a case file and overrides that set it
    "solver.scheme": ("hydrostatic_dfsph_2d.toml", ()),
    "bodies": ("floating_box_2d.toml", ()),
    "time.integrator": ("dam_break_2d.toml", ('time.integrator="velocity_verlet"',)),
    "surface_tension.enabled": ("drop_surface_tension_2d.toml", ()),
    "output.surface": ("dam_break_2d.toml", ("output.surface=true",)),
    "domain.periodic": ("taylor_green_2d.toml", ('time.integrator="symplectic_euler"',)),
}


def test_every_refusal_has_a_case():
    assert set(REFUSED) == {r.key for r in REFUSALS}


@pytest.mark.parametrize("key", sorted(REFUSED))
def test_mpi_refuses(key):
    name, overrides = REFUSED[key]
    case = load_case(CASES / name, overrides)
    with pytest.raises(MPIRefused) as e:
        refuse(case, derive(case), RANKS)
    msg = str(e.value)
    assert msg.startswith(f"{key}: ") and f"with {RANKS} MPI ranks" in msg
    assert "(allowed: " in msg


def test_mpi_accepts_the_dam_break():
    case = load_case(DAM_2D[0], DAM_2D[1])
    refuse(case, derive(case), RANKS)  # no error
    case = load_case(DAM_2D[0], ("output.checkpoint_every=0.01", "output.checkpoint_wall=5"))
    refuse(case, derive(case), RANKS)


def test_mpi_refuses_fewer_particles_than_ranks():
    refuse_count(2, 2)  # one each: accepted
    with pytest.raises(MPIRefused, match=r"^3 particles over 4 MPI ranks: fewer than one a "
                       r"rank \(allowed: at most 3 ranks"):
        refuse_count(3, 4)


def test_mpiexec_run_refusal_exits_2_once_before_writing(tmp_path):
    out = tmp_path / "run"
    r = sphcli("run", str(CASES / "floating_box_2d.toml"), "-o", str(out), ranks=RANKS)
    assert r.returncode == 2
    assert r.stderr.count("sphcli: error:") == 1, r.stderr  # rank 0 alone says it
    assert "floating_box_2d.toml: bodies: 1 [[bodies]] with 2 MPI ranks" in r.stderr
    assert "(allowed: no [[bodies]]" in r.stderr
    assert not out.exists()


def test_mpiexec_resume_of_no_run_directory_exits_2_once(tmp_path):
    r = sphcli("run", "--resume", str(tmp_path / "none"), ranks=RANKS)
    assert r.returncode == 2
    assert r.stderr.count("sphcli: error:") == 1, r.stderr
    assert f"--resume: {tmp_path / 'none'}: no such run directory" in r.stderr


def test_mpiexec_refuses_every_command_but_run(tmp_path):
    r = sphcli("check", str(DAM_2D[0]), ranks=RANKS)
    assert r.returncode == 2
    assert r.stderr.count("sphcli: error:") == 1, r.stderr
    assert "check: under mpiexec with 2 MPI ranks (allowed: run; start `sphcli check` " \
        "without mpiexec)" in r.stderr
    assert r.stdout == ""


def test_mpiexec_refuses_an_existing_run_directory(tmp_path, dam2d):
    """Rank 0 fails before the run (OutputExists): every rank exits 2, one message."""
    r = sphcli("run", str(DAM_2D[0]), "-o", str(dam2d[1]), *_sets(DAM_2D[1]), ranks=RANKS)
    assert r.returncode == 2
    assert r.stderr.count("sphcli: error:") == 1, r.stderr
    assert "holds results of an earlier run" in r.stderr


# -- sphcli check --ranks -------------------------------------------------------------------

def test_check_ranks_reports_the_decomposition():
    r = sphcli("check", str(DAM_2D[0]), *_sets(DAM_2D[1]), "--ranks", "2", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)["mpi"]
    assert d["ranks"] == 2 and d["axis"] == "y" and d["cuts"] == [1.0]
    assert d["particles_per_rank"] == [100, 100]
    # ghosts: the rows within 2.5 H = 0.5 m of the cut, 5 rows of 10 on each side
    assert d["ghosts_per_rank"] == [50, 50]
    assert all(m > 0 for m in d["memory_per_rank_bytes"])
    text = sphcli("check", str(DAM_2D[0]), *_sets(DAM_2D[1]), "--ranks", "2").stdout
    assert "MPI decomposition over 2 ranks (slabs along y" in text
    assert "rank 1: 1 .. inf m: 100 particles + 50 ghosts" in text


def test_check_ranks_refuses_what_mpi_runs_refuse():
    r = sphcli("check", str(CASES / "floating_box_2d.toml"), "--ranks", "2")
    assert r.returncode == 2
    assert "bodies: 1 [[bodies]] with 2 MPI ranks" in r.stderr


# -- one process is untouched ---------------------------------------------------------------

def test_one_process_run_does_not_import_mpi4py(tmp_path):
    code = ("import sys\nfrom sphcli.cli import main\n"
            f"sys.argv = ['sphcli', 'run', {str(DAM_2D[0])!r}, '-o', {str(tmp_path)!r}, "
            "'--threads', '1', '-q', '--set', 'particles.dx=0.1', '--set', "
            "'time.max_steps=2']\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "assert 'mpi4py' not in sys.modules\nprint('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=_env(), timeout=scaled(60))
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr


def test_ranks_from_env(monkeypatch):
    for k in ("PMI_SIZE", "PMI_RANK", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK",
              "MV2_COMM_WORLD_SIZE", "PMIX_SIZE"):
        monkeypatch.delenv(k, raising=False)
    assert ranks_from_env() == (1, 0)
    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "4")
    monkeypatch.setenv("OMPI_COMM_WORLD_RANK", "3")
    assert ranks_from_env() == (4, 3)


# -- the decomposition's pieces -------------------------------------------------------------

def test_quantile_cuts_and_owners():
    x = np.repeat(np.arange(10.0), 3)  # rows of 3 at 0, 1, ..., 9
    cuts = decompose.quantile_cuts(x, 2)
    assert cuts.tolist() == [4.5]
    assert np.bincount(decompose.owner(x, cuts)).tolist() == [15, 15]
    cuts = decompose.quantile_cuts(x, 5)
    assert np.bincount(decompose.owner(x, cuts)).tolist() == [6, 6, 6, 6, 6]


def test_ghost_mask_and_imbalance():
    x = np.arange(10.0)
    cuts = np.array([4.5])
    assert np.flatnonzero(decompose.ghost_mask(x, 0, cuts, 1.0) & (x >= 4.5)).tolist() == [5]
    assert np.flatnonzero(decompose.ghost_mask(x, 1, cuts, 2.0) & (x < 4.5)).tolist() == [3, 4]
    assert decompose.imbalance([100, 100]) == 0.0
    assert decompose.imbalance([120, 80]) == pytest.approx(0.2)


def test_cut_axis_skips_periodic_axes():
    pos = np.array([[0.0, 1.0, 2.0, 3.0], [0.0, 0.5, 0.2, 0.1]])
    kind = np.zeros(4, dtype=np.int8)
    assert decompose.cut_axis(pos, kind, [False, False]) == 0
    assert decompose.cut_axis(pos, kind, [True, False]) == 1
    assert decompose.cut_axis(pos, kind, [True, True]) is None
