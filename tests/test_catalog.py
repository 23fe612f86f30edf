"""The shipped examples (sphcli.case.catalog, `sphcli cases`) and the vendored reference
data (sphcli.data, sphcli.validation.analytic): present, complete, and every refusal
tested. Martin, J. C. & Moyce, W. J. (1952), Phil. Trans. R. Soc. A 244, 312-324,
doi:10.1098/rsta.1952.0006, Tables 2 and 6."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli import data
from sphcli.case import load_case
from sphcli.case.catalog import CatalogError, copy, examples, find, referenced_files
from sphcli.sweep import load_study
from sphcli.validation import analytic

REPO = Path(__file__).resolve().parents[1]


def sphcli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_every_example_loads_and_has_a_description():
    found = examples()
    assert {e.name for e in found} >= {"dam_break_2d", "dam_break_3d", "couette_2d",
                                       "studies/dam_break_resolution"}
    for e in found:
        assert e.description, e.name
        (load_study if e.study else load_case)(e.path)


def test_copy_a_study_brings_its_case_and_still_loads(tmp_path):
    written = copy("studies/dam_break_resolution", tmp_path / "w")
    assert sorted(p.relative_to(tmp_path / "w").as_posix() for p in written) == [
        "dam_break_2d.toml", "studies/dam_break_resolution.toml"]
    study = load_study(tmp_path / "w" / "studies" / "dam_break_resolution.toml")
    assert Path(study.case) == (tmp_path / "w" / "dam_break_2d.toml").resolve()


def test_copy_refuses_to_overwrite_and_writes_nothing(tmp_path):
    (tmp_path / "dam_break_2d.toml").write_text("mine")
    with pytest.raises(CatalogError, match="exists already"):
        copy("studies/dam_break_resolution", tmp_path)
    assert (tmp_path / "dam_break_2d.toml").read_text() == "mine"
    assert not (tmp_path / "studies").exists()


def test_unknown_example_names_the_allowed_ones():
    with pytest.raises(CatalogError) as e:
        find("dam_brake_2d")
    assert str(e.value).startswith("dam_brake_2d: no such example case (allowed: ")
    assert "dam_break_2d" in str(e.value) and "studies/dam_break_resolution" in str(e.value)
    assert find("dam_break_2d.toml").name == "dam_break_2d"


def test_a_schedule_file_is_copied_with_its_case(tmp_path, monkeypatch):
    # No shipped case uses a schedule today: a packaged folder of one, to see it come along.
    cases = tmp_path / "pkg" / "cases"
    (cases / "motions").mkdir(parents=True)
    (cases / "motions" / "rock.csv").write_text("time,angle\n0,0\n1,0.1\n")
    (cases / "rocking.toml").write_text(
        '[meta]\ndescription = "rocked"\n[[bodies]]\nname = "tank"\n'
        '[bodies.motion]\nkind = "schedule"\nfile = "motions/rock.csv"\n')
    monkeypatch.setattr(data, "ROOT", tmp_path / "pkg")
    assert referenced_files(cases / "rocking.toml") == [(cases / "motions" / "rock.csv")]
    written = copy("rocking", tmp_path / "out")
    assert (tmp_path / "out" / "motions" / "rock.csv").read_text().startswith("time,angle")
    assert len(written) == 2


def test_cli_cases_list_copy_and_errors(tmp_path):
    proc = sphcli("cases", "list", cwd=tmp_path)
    assert proc.returncode == 0 and "dam_break_2d  " in proc.stdout
    proc = sphcli("cases", "copy", "dam_break_2d", tmp_path / "c", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(tmp_path / "c" / "dam_break_2d.toml")
    for args, text in ((["copy", "dam_break_2d", tmp_path / "c"], "exists already"),
                       (["copy", "nope", tmp_path / "d"], "nope: no such example case (allowed:")):
        proc = sphcli("cases", *args, cwd=tmp_path)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and text in lines[0], proc.stderr
    assert not (tmp_path / "d").exists()


# --- reference data ----------------------------------------------------------------------

def test_reference_data_is_vendored_with_its_source():
    ref = data.reference_dir()
    assert ref == REPO / "sphcli" / "data" / "reference"
    readme = (ref / "README.md").read_text()
    assert "Martin" in readme and "Moyce" in readme and "10.1098/rsta.1952.0006" in readme
    T, Z = analytic.martin_moyce_front()
    tau, H = analytic.martin_moyce_height()
    # The tables as published: the front starts at the column's width (Z = 1) and runs
    # out; the column sinks from H = 1. Below the Ritter bound Z < 1 + 2T throughout.
    assert T.size > 10 and tau.size > 10
    assert np.all(np.diff(T) > 0) and np.all(np.diff(Z) > 0) and np.all(np.diff(H) < 0)
    assert np.all((Z > 1.0) & (Z < analytic.ritter_front(T)))
    assert np.all((H > 0.0) & (H < 1.0))


def test_a_missing_reference_is_an_error_not_a_skip(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="reference data not found"):
        analytic.martin_moyce_front(tmp_path)
    monkeypatch.setattr(data, "ROOT", tmp_path)
    with pytest.raises(data.MissingDataError, match="missing from the sphcli installation"):
        analytic.martin_moyce_height()
    from sphcli.validation.common import ValidationError
    from sphcli.validation.dam_break import experiment

    with pytest.raises(ValidationError, match="Martin & Moyce"):
        experiment()


def test_copy_a_case_with_a_mesh_brings_the_mesh_and_still_loads(tmp_path):
    # dam_break_obstacle_3d's obstacle is geometry/kleefsman_obstacle.stl, relative to the
    # case file: the copy keeps that layout, so the copied case loads and fills it.
    written = copy("dam_break_obstacle_3d", tmp_path / "w")
    names = sorted(p.relative_to(tmp_path / "w").as_posix() for p in written)
    assert names == ["dam_break_obstacle_3d.toml", "geometry/kleefsman_obstacle.stl"]
    c = load_case(tmp_path / "w" / "dam_break_obstacle_3d.toml")
    assert c.blocks[1].shape == "mesh" and c.blocks[1].kind == "boundary"
