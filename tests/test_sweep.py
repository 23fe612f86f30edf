"""sphcli sweep: a study of tiny dam breaks on a real Dask LocalCluster and on the local pool,
a member that fails alone, resume after an interrupted (and a SIGKILLed) sweep, the dry run,
study-file errors and the SLURM job script. Every member runs one thread."""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphcli.case.tomltext import parse_value
from sphcli.io import read_diagnostics
from sphcli.sweep import load_study
from sphcli.sweep.members import NAME_MAX, expand, member_name, toml_value
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
# 200 / 300 particles to t = 0.1 (about 300 steps): well under a second of stepping.
TINY = f'''case = "{CASE_2D}"
threads = 1
metrics = ["max_speed", "max:max_compression"]

[set]
"time.end" = 0.1
"output.every" = 0.05
"output.formats" = ["vtkhdf"]
'''
GRID = TINY + '''
[parameters]
"particles.dx" = [0.1, 0.08]
"viscosity.monaghan.alpha" = [0.02, 0.05]
'''
NAMES = ["dx=0.1_alpha=0.02_r0", "dx=0.1_alpha=0.05_r0", "dx=0.08_alpha=0.02_r0",
         "dx=0.08_alpha=0.05_r0"]
TIMING = ("wall_time_s", "run_wall_time_s", "setup_time_s", "particle_steps_per_s", "run_dir")


def write(folder: Path, text: str, name: str = "study.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def sweep(*args, cwd, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli", "sweep", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=scaled(timeout))


def rows(out: Path) -> dict[str, dict]:
    with open(out / "sweep.csv", newline="") as f:
        return {r["name"]: r for r in csv.DictReader(f)}


def physics(table: dict[str, dict]) -> dict[str, dict]:
    """The summary without what depends on timing or on where it ran."""
    return {n: {k: v for k, v in r.items() if k not in TIMING} for n, r in table.items()}


@pytest.fixture(scope="module")
def dask_cluster():
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    yield cluster
    cluster.close()


@pytest.fixture(scope="module")
def dask_sweep(tmp_path_factory, dask_cluster):
    folder = tmp_path_factory.mktemp("dask")
    study = write(folder, GRID)
    proc = sweep(study, "-o", folder / "out", "--executor", "dask", "--scheduler",
                 dask_cluster.scheduler_address, cwd=folder)
    return folder / "out", proc


def test_dask_summary_matches_each_members_run(dask_sweep, dask_cluster):
    out, proc = dask_sweep
    assert proc.returncode == 0, proc.stderr
    assert len(dask_cluster.scheduler_info["workers"]) == 2
    table = rows(out)
    assert list(table) == NAMES
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["executor"] == "dask" and doc["workers"] == 2 and doc["finished"]
    assert [m["name"] for m in doc["members"]] == NAMES
    for name, row in table.items():
        run_dir = out / name
        assert Path(row["run_dir"]) == run_dir.resolve()
        rj = json.loads((run_dir / "run.json").read_text())
        diag = read_diagnostics(run_dir / "diagnostics.csv")
        assert row["status"] == "completed" and row["exit_code"] == "0" and not row["error"]
        assert rj["status"] == "completed"
        assert float(row["final_time"]) == rj["t_end"] == pytest.approx(0.1)
        assert int(row["steps"]) == rj["steps"] and int(row["particles"]) == rj["particles"]
        assert float(row["particle_steps_per_s"]) == rj["particle_steps_per_s"]
        assert float(row["run_wall_time_s"]) == rj["wall_time_s"]
        assert float(row["max_density_error"]) == diag["max_density_error"].max()
        assert int(row["max_penetrations"]) == diag["penetrations"].max()
        assert float(row["kinetic_energy_end"]) == diag["kinetic_energy"][-1]
        assert float(row["max_speed_end"]) == diag["max_speed"][-1]
        assert float(row["max_compression_max"]) == diag["max_compression"].max()
        case = (run_dir / "case.toml").read_text()
        assert f"dx = {row['particles.dx']}\n" in case
        assert f"alpha = {row['viscosity.monaghan.alpha']}\n" in case
        assert rj["dx"] == float(row["particles.dx"]) and rj["threads"] == 1
        member = doc["members"][NAMES.index(name)]
        assert member["parameters"] == {"particles.dx": rj["dx"],
                                        "viscosity.monaghan.alpha": float(
                                            row["viscosity.monaghan.alpha"])}
    # the viscosity changes the flow, the spacing the particle count
    assert table[NAMES[0]]["kinetic_energy_end"] != table[NAMES[1]]["kinetic_energy_end"]
    assert table[NAMES[0]]["particles"] != table[NAMES[2]]["particles"]


def test_local_executor_gives_the_same_summary(dask_sweep, tmp_path):
    study = write(tmp_path, GRID)
    proc = sweep(study, "-o", tmp_path / "out", "--workers", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "4/4 done" in proc.stderr and "4 completed" in proc.stderr
    local = rows(tmp_path / "out")
    assert physics(local) == physics(rows(dask_sweep[0]))
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["executor"] == "local"


def test_invalid_member_fails_alone_on_a_local_cluster(tmp_path):
    """Through the executor's own LocalCluster (--executor dask --workers 2)."""
    study = write(tmp_path, TINY + '''
[parameters]
"particles.dx" = [0.1]
"viscosity.monaghan.alpha" = [0.02, 5.0]
''')
    proc = sweep(study, "-o", tmp_path / "out", "--executor", "dask", "--workers", "2",
                 cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    table = rows(tmp_path / "out")
    good, bad = table["dx=0.1_alpha=0.02_r0"], table["dx=0.1_alpha=5.0_r0"]
    assert good["status"] == "completed" and float(good["final_time"]) == pytest.approx(0.1)
    assert bad["status"] == "failed" and bad["exit_code"] == "2"
    assert "viscosity.monaghan.alpha: 5.0 is out of range" in bad["error"]
    assert "0 <= value <= 2" in bad["error"]
    assert not (tmp_path / "out" / "dx=0.1_alpha=5.0_r0" / "run.json").exists()
    doc = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert doc["counts"]["completed"] == 1 and doc["counts"]["failed"] == 1
    assert doc["scheduler"] == "LocalCluster" and doc["workers"] == 2
    assert "1 completed, 1 failed" in proc.stderr


def test_resume_reruns_only_unfinished_members(tmp_path):
    study = write(tmp_path, GRID)
    out = tmp_path / "out"
    assert sweep(study, "-o", out, "--workers", "2", cwd=tmp_path).returncode == 0
    # As after an interruption: one member lost its run.json, one was stopped mid-run.
    (out / NAMES[1] / "run.json").unlink()
    rj = json.loads((out / NAMES[2] / "run.json").read_text())
    (out / NAMES[2] / "run.json").write_text(json.dumps({**rj, "status": "interrupted"}))
    # and one finished with other parameters than the study now gives it
    case = out / NAMES[3] / "case.toml"
    case.write_text(case.read_text().replace("alpha = 0.05", "alpha = 0.06"))
    kept = (out / NAMES[0] / "run.json").stat().st_mtime_ns

    again = sweep(study, "-o", out, "--workers", "2", cwd=tmp_path)
    assert again.returncode == 2 and "--resume" in again.stderr  # no silent rerun

    dry = sweep(study, "-o", out, "--resume", "--dry-run", cwd=tmp_path)
    assert dry.returncode == 0 and dry.stdout.count("finished: reused") == 1

    proc = sweep(study, "-o", out, "--workers", "2", "--resume", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "1 finished member(s) reused, 3 to run" in proc.stderr
    table = rows(out)
    assert (out / NAMES[0] / "run.json").stat().st_mtime_ns == kept
    assert [table[n]["reused"] for n in NAMES] == ["true", "false", "false", "false"]
    assert all(table[n]["status"] == "completed" for n in NAMES)
    assert "alpha = 0.05" in case.read_text()
    for n in NAMES[1:]:
        assert json.loads((out / n / "run.json").read_text())["status"] == "completed"


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and prctl")
def test_resume_after_sigkill_of_the_sweep(tmp_path):
    """kill -9 of the sweep stops its running member (no orphan), and --resume does not redo
    the member that had finished."""
    study = write(tmp_path, TINY.replace('"time.end" = 0.1', '"time.end" = 1.0') + '''
[parameters]
"particles.dx" = [0.1, 0.09, 0.08]
''')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sphcli", "sweep", str(study), "-o", str(out),
                             "--workers", "1", "-q"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = out / "dx=0.1_r0" / "run.json"
    deadline = time.monotonic() + scaled(120)
    try:
        while time.monotonic() < deadline:
            if first.exists() and json.loads(first.read_text() or "{}").get("status") == "completed":
                break
            time.sleep(0.05)
        else:
            pytest.fail("the first member did not complete")
        deadline = time.monotonic() + scaled(30)
        while not _children(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.02)  # the second member starting
        running = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    kept = first.stat().st_mtime_ns
    deadline = time.monotonic() + scaled(30)
    while any(_alive(p) for p in running) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert running and not any(_alive(p) for p in running), "orphaned member runs"
    assert rows(out)["dx=0.09_r0"]["status"] in ("running", "pending")

    done = sweep(study, "-o", out, "--workers", "1", "--resume", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    table = rows(out)
    assert first.stat().st_mtime_ns == kept and table["dx=0.1_r0"]["reused"] == "true"
    assert all(r["status"] == "completed" and float(r["final_time"]) == pytest.approx(1.0)
               for r in table.values())


def test_dry_run_lists_members_and_runs_nothing(tmp_path):
    study = write(tmp_path, GRID)
    proc = sweep(study, "--dry-run", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for name in NAMES:
        assert name in proc.stdout
    assert "particles.dx" in proc.stdout and "viscosity.monaghan.alpha" in proc.stdout
    assert "runs/study/<member>/" in proc.stdout and "particle-steps (sphcli check)" in proc.stdout
    line = next(x for x in proc.stdout.splitlines() if NAMES[2] in x)
    assert " 300 " in line  # particles, as sphcli check counts them
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("body, where, message", [
    ("threds = 2\n", ":2: threds", "unknown key (allowed: case, name"),
    ('[parameters]\n"particles.dxx" = [0.1]\n', ":3: parameters.particles.dxx", "unknown key"),
    ('[parameters]\nparticles.dx = 0.1\n', ":3: parameters.particles.dx",
     "expected a non-empty array"),
    ('metrics = ["max_sped"]\n', ":2: metrics", "unknown diagnostics column 'max_sped'"),
    ('[set]\n"time.end" = -1\n', ":3: set.time.end", "must be > 0"),
    ('repeats = 0\n', ":2: repeats", "expected an integer >= 1"),
    ('[parameters]\n"time.end" = [0.1]\n[set]\n"time.end" = 0.2\n', ":5: set.time.end",
     "is also varied"),
])
def test_bad_study_file_exits_2_with_file_and_key(tmp_path, body, where, message):
    study = write(tmp_path, f'case = "{CASE_2D}"\n' + body, "bad.toml")
    proc = sweep(study, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"sphcli: error: {study}{where}: "), lines[0]
    assert message in lines[0]
    assert not (tmp_path / "runs").exists()


def test_missing_case_and_bad_options_exit_2(tmp_path):
    study = write(tmp_path, 'case = "nowhere.toml"\n')
    proc = sweep(study, cwd=tmp_path)
    assert proc.returncode == 2 and "case: no such case file" in proc.stderr
    study = write(tmp_path, GRID)
    for args, text in ((["--executor", "spark"],
                        "'--executor': 'spark' is not one of 'local', 'dask'"),
                       (["--scheduler", "tcp://127.0.0.1:1", "--executor", "local"],
                        "needs --executor dask"),
                       (["--resume", "--overwrite"], "give one"),
                       (["--slurm"], "sbatch not found") if not shutil.which("sbatch")
                       else (["--resume", "--overwrite"], "give one")):
        proc = sweep(study, *args, cwd=tmp_path)
        assert proc.returncode == 2 and text in proc.stderr, proc.stderr


def test_slurm_job_script_from_the_cluster_table(tmp_path):
    study = write(tmp_path, GRID.replace("threads = 1", "threads = 2") + '''
[cluster]
queue = "compute"
cores = 8
memory = "16GB"
walltime = "01:30:00"
account = "proj42"
jobs = 3
''')
    proc = sweep(study, "--executor", "dask", "--slurm-script", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    script = proc.stdout
    for line in ("#SBATCH -p compute", "#SBATCH --cpus-per-task=8", "#SBATCH --mem=15G",
                 "#SBATCH -t 01:30:00", "#SBATCH -A proj42", "#SBATCH -J sphcli-study"):
        assert line in script.splitlines(), script
    worker = next(x for x in script.splitlines() if "distributed.cli.dask_worker" in x)
    # 8 cores, 2 threads per member: 4 single-threaded worker processes
    assert "--nworkers 4" in worker and worker.endswith("--nthreads 1")
    assert not (tmp_path / "runs").exists()
    bad = write(tmp_path, GRID + '[cluster]\nqueue = "a"\ncores = 4\nmemory = "1GB"\nqeue = "x"\n',
                "bad.toml")
    proc = sweep(bad, "--slurm-script", cwd=tmp_path)
    assert proc.returncode == 2 and "cluster.qeue: unknown SLURMCluster option" in proc.stderr


def test_members_names_and_values(tmp_path):
    study = load_study(write(tmp_path, TINY.replace("threads = 1", "threads = 1\nrepeats = 2")
                             + '''
[parameters]
"particles.kernel" = ["wendland_c2", "cubic_spline"]
"blocks.0.lower" = [[0.0, 0.0], [0.5, 0.0]]
[[points]]
"particles.dx" = 0.1
"container.lower" = [0.0, 0.0]
'''))
    members = expand(study)
    assert len(members) == 8 and len({m.name for m in members}) == 8
    # last key components, whole keys where two would clash; repeats last
    assert members[0].name == ("kernel=wendland_c2_blocks.0.lower=0.0,0.0_dx=0.1_"
                               "container.lower=0.0,0.0_r0")
    assert members[1].name.endswith("_r1")
    assert members[0].overrides[-4:] == ('particles.kernel="wendland_c2"',
                                         "blocks.0.lower=[0.0, 0.0]", "particles.dx=0.1",
                                         "container.lower=[0.0, 0.0]")
    for value in (0.02, 1e-05, 3, True, "a b/c", [0.0, 1.5], float("inf")):
        assert parse_value(toml_value(value)) == value
    long = member_name((("a.b", "x" * 300),), 0, {"a.b": "b"})
    assert len(long) == NAME_MAX and long == member_name((("a.b", "x" * 300),), 0, {"a.b": "b"})
    assert member_name((("k", "a/b c*"),), 1, {"k": "k"}) == "k=a-b-c-_r1"


def test_plot_sweep_script(dask_sweep, tmp_path):
    script = REPO / "postprocess" / "plot_sweep.py"
    help_ = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True)
    assert help_.returncode == 0 and "--group" in help_.stdout
    png = tmp_path / "sweep.png"
    proc = subprocess.run([sys.executable, script, dask_sweep[0] / "sweep.csv", "--x", "dx",
                           "--y", "kinetic_energy_end", "--y", "max_compression_max",
                           "--group", "alpha", "--logx", "-o", png],
                          capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 0, proc.stderr
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    proc = subprocess.run([sys.executable, script, dask_sweep[0], "--x", "nope", "--y", "steps"],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "no column 'nope'" in proc.stderr


def test_shipped_study_is_valid(tmp_path):
    proc = sweep(REPO / "cases" / "studies" / "dam_break_resolution.toml", "--dry-run",
                 cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("_r0 ") == 6 and "invalid" not in proc.stdout
    assert "dx=0.01_kernel=cubic_spline_r0" in proc.stdout


def test_workers_times_threads_capped_at_the_cores(monkeypatch):
    from sphcli.sweep import driver

    monkeypatch.setattr(driver, "available_cores", lambda: 8)
    warnings = []
    assert driver.budget(None, 2, False, warnings.append) == 4
    assert driver.budget(3, 2, False, warnings.append) == 3 and not warnings
    assert driver.budget(5, 2, False, warnings.append) == 4
    assert "5 workers x 2 threads" in warnings[-1] and "using 4 workers" in warnings[-1]
    assert driver.budget(1, 16, False, warnings.append) == 1 and "more than" in warnings[-1]
    assert driver.budget(64, 2, True, warnings.append) is None  # a remote cluster decides
