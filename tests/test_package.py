"""What a pip install gets: a real wheel built from the checkout holds the example cases,
the studies and the reference data, and the installed package, run isolated from the
checkout (python -I, the unpacked wheel first on sys.path, asserted to be the sphcli that
is imported) from a folder outside the repository, lists and copies the examples, runs
`bench` without a case and `validate` into a folder of the user's choosing.

The wheel is built once per module (about 15 s: pip sets up a build environment). The bench
and validate runs compile the numba kernels of the unpacked copy (a minute or two on a
loaded machine): marked slow."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "sphcli" / "data"


def shipped_files() -> list[str]:
    """Every case, study, case-referenced file and reference file in the checkout, as paths
    inside the wheel."""
    files = [p for p in DATA.rglob("*")
             if p.is_file() and p.suffix in (".toml", ".csv", ".md", ".stl")]
    return sorted(p.relative_to(REPO).as_posix() for p in files)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, str]:
    # Built from a copy: setuptools writes build/ and *.egg-info into the source folder.
    src = tmp_path_factory.mktemp("src") / "sphcli"
    shutil.copytree(REPO, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "*.egg-info", "_work", "__pycache__", ".*cache"))
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w",
                           str(out), str(src)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (whl,) = out.glob("sphcli-*.whl")
    return whl, proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked into a folder (what pip installs of a pure-Python wheel)."""
    site = tmp_path_factory.mktemp("site")
    with zipfile.ZipFile(wheel[0]) as z:
        z.extractall(site)
    return site


def installed_sphcli(site: Path, *args, cwd: Path, timeout=900) -> subprocess.CompletedProcess:
    """`sphcli ARGS` from the unpacked wheel: -I drops the working directory and PYTHON*
    variables from sys.path; the unpacked copy goes first, ahead of the checkout's editable
    install, and the snippet fails unless that copy is the one imported."""
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import sphcli; "
            "assert sphcli.__file__.startswith(sys.argv[1]), sphcli.__file__; "
            "from sphcli.cli import main; sys.argv = ['sphcli'] + sys.argv[2:]; main()")
    return subprocess.run([sys.executable, "-I", "-c", code, str(site), *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_checkout_ships_what_the_brief_names():
    names = shipped_files()
    for must in ("sphcli/data/cases/dam_break_2d.toml", "sphcli/data/cases/dam_break_3d.toml",
                 "sphcli/data/cases/studies/dam_break_resolution.toml",
                 "sphcli/data/reference/martin_moyce_1952_n2_2_front.csv",
                 "sphcli/data/reference/martin_moyce_1952_n2_2_height.csv",
                 "sphcli/data/reference/README.md"):
        assert must in names
    # The repository's top-level cases/ is the packaged folder, not a copy that could drift.
    assert (REPO / "cases").is_symlink()
    assert (REPO / "cases").resolve() == (DATA / "cases").resolve()


def test_wheel_holds_cases_studies_reference_and_licence(wheel):
    whl, log = wheel
    with zipfile.ZipFile(whl) as z:
        names = set(z.namelist())
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    missing = [f for f in shipped_files() if f not in names]
    assert not missing, missing
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "License-Expression: MIT" in meta.splitlines()
    # setuptools warned about the TOML-table licence on every build before.
    assert "project.license" not in log and "BuildBackendWarning" not in log, log[-3000:]


def test_installed_lists_and_copies_cases(installed, tmp_path):
    proc = installed_sphcli(installed, "cases", "list", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = dict(line.split(None, 1) for line in proc.stdout.splitlines())
    assert rows["dam_break_2d"].startswith("Martin & Moyce (1952) dam break")
    assert "studies/dam_break_resolution" in rows
    assert set(rows) == {p.relative_to(DATA / "cases").with_suffix("").as_posix()
                         for p in (DATA / "cases").rglob("*.toml")}

    proc = installed_sphcli(installed, "cases", "copy", "dam_break_2d", "mine", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    copied = tmp_path / "mine" / "dam_break_2d.toml"
    assert copied.read_bytes() == (DATA / "cases" / "dam_break_2d.toml").read_bytes()
    before = copied.stat().st_mtime_ns
    proc = installed_sphcli(installed, "cases", "copy", "dam_break_2d", "mine", cwd=tmp_path)
    assert proc.returncode == 2 and "exists already" in proc.stderr, proc.stderr
    assert copied.stat().st_mtime_ns == before


@pytest.mark.slow
def test_installed_bench_without_a_case_and_validate(installed, tmp_path):
    proc = installed_sphcli(installed, "bench", "--steps", "2", "--threads", "1", "--set",
                            "particles.dx=0.1", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["case"] == "dam_break_3d" and res["particles"] > 0

    out = tmp_path / "val"
    proc = installed_sphcli(installed, "validate", "--quick", "--only", "couette", "-o", out,
                            cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["benchmarks"]) == ["couette"] and metrics["passed"]
    assert (out / "report.md").is_file()
    assert not (tmp_path / "validation").exists()  # only where the user said
