"""The one CSV reader, the one run-directory reader and the one Shepard interpolation that
`sphcli info`, the probes, the validation and postprocess/ share."""
from __future__ import annotations

import json

import numpy as np
import pytest

from sphcli.case.schema import Probe
from sphcli.io.read import read_csv
from sphcli.io.rundir import Run, RunError
from sphcli.probes import PROBE_KINDS, Interpolator, shepard


def test_read_csv_types_comments_and_blanks(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# a comment line\n\n a , b ,c\n1,2.5,x\n# between\n3,,y\n\n")
    got = read_csv(path)
    assert list(got) == ["a", "b", "c"]
    assert got["a"].dtype == np.int64 and list(got["a"]) == [1, 3]
    assert got["b"].dtype == np.float64 and got["b"][0] == 2.5 and np.isnan(got["b"][1])
    assert list(got["c"]) == ["x", "y"]


def test_read_csv_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("# only a comment\n")
    with pytest.raises(ValueError, match="empty.csv: empty CSV file"):
        read_csv(path)


def test_run_reads_what_is_there(tmp_path):
    with pytest.raises(RunError, match="not a sphcli run directory"):
        Run(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"dx": 0.02, "dimension": 2, "case": "c"}))
    run = Run(tmp_path)
    assert run.dx == 0.02 and run.dim == 2 and run.name == "c"
    assert run.case is None  # no case.toml: read lazily, absent
    assert run.bodies() is None and run.probes() is None and run.vtu_frames() is None
    assert list(run.gravity) == [0.0, -9.81]  # sphcli.model.DEFAULT_G
    with pytest.raises(RunError, match="particle mass"):
        _ = run.mass
    (tmp_path / "probes.csv").write_text("time,step,p.pressure\n0.0,0,1.5\n0.1,10,2.5\n")
    pr = run.probes()
    assert list(pr) == ["time", "step", "p.pressure"] and list(pr["step"]) == [0, 10]


def test_shepard_unit_weights_by_hand():
    # Three particles on a line, a target between: sum W A / sum W with the kernel's W.
    interp = Interpolator("wendland_c2", 2, 1.0)
    pts = np.array([[0.0, 0.0], [0.5, 0.0], [2.0, 0.0]])  # the last out of reach
    a = np.array([[1.0], [3.0], [100.0]])
    v, den = shepard(interp, np.array([[0.25, 0.0]]), pts, a)
    w = interp.W(np.array([0.25, 0.25]))
    assert v[0, 0] == pytest.approx((w * [1.0, 3.0]).sum() / w.sum(), rel=1e-14)
    assert v[0, 0] == pytest.approx(2.0)  # equal distances: the mean
    assert den[0] == pytest.approx(w.sum())
    # No particle within reach: NaN (not a division warning).
    v, _ = shepard(interp, np.array([[10.0, 0.0]]), pts, a)
    assert np.isnan(v[0, 0])


def test_probe_kinds_registry_covers_the_schema():
    import dataclasses

    choices = {f.name: f for f in dataclasses.fields(Probe)}["kind"].metadata.get("choices")
    allowed = choices() if callable(choices) else choices
    assert set(allowed) == set(PROBE_KINDS)
    p = Probe(name="w", kind="point", position=(1.0, 0.1), fields=("pressure", "velocity"))
    assert PROBE_KINDS["point"].columns(p, 2) == ["w.pressure", "w.velocity_x", "w.velocity_y"]
    g = Probe(name="g", kind="gauge", position=(1.0, 0.0))
    assert PROBE_KINDS["gauge"].columns(g, 2) == ["g.height"]
