"""The checkpoint file (sphcli.checkpoint): atomic two-slot writes, the checksum, refusal of a
corrupt or foreign checkpoint and the fall-back to the previous one; the case keys; the
writers' cut back to a checkpoint (VTKHDF, VTU/.pvd, CSV)."""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphcli import checkpoint as ckpt
from sphcli.case import CaseError, load_case, load_case_text
from sphcli.io.diagnostics import DiagnosticsCSV, cut_lines
from sphcli.io.vtkhdf import VTKHDFWriter
from sphcli.io.vtu import VTUWriter
from sphcli.simulation import RUN_FILES

CASE_2D = Path(__file__).resolve().parents[1] / "cases" / "dam_break_2d.toml"


def _arrays(seed=0):
    rng = np.random.default_rng(seed)
    return {"state/pos": rng.normal(size=(2, 50)), "state/kind": np.zeros(50, np.int8),
            "state/ids": np.arange(50, dtype=np.int64)}


META = {"t": 0.25, "steps": 100, "frames": 3, "last_frame_t": float("nan"), "x": 1e-300}


def test_write_read_round_trip_exact_and_two_slots(tmp_path):
    ckpt.write(tmp_path, META, _arrays(0))
    ckpt.write(tmp_path, {**META, "t": 0.5}, _arrays(1))
    assert sorted(p.name for p in tmp_path.iterdir()) == [ckpt.CHECKPOINT, ckpt.PREVIOUS]
    ck = ckpt.read(tmp_path / ckpt.CHECKPOINT)
    assert ck.t == 0.5 and ck.meta["x"] == 1e-300 and np.isnan(ck.meta["last_frame_t"])
    for k, a in _arrays(1).items():
        assert ck.arrays[k].dtype == a.dtype and ck.arrays[k].tobytes() == a.tobytes()
    assert ckpt.read(tmp_path / ckpt.PREVIOUS).t == 0.25
    assert all(f in RUN_FILES for f in ckpt.FILES)  # --overwrite removes them


def _flip_byte(path, where):
    data = bytearray(path.read_bytes())
    data[where] ^= 0xFF
    path.write_bytes(bytes(data))


def test_corrupt_checkpoint_is_refused_and_the_previous_one_used(tmp_path, caplog):
    ckpt.write(tmp_path, META, _arrays(0))
    ckpt.write(tmp_path, {**META, "t": 0.5}, _arrays(1))
    # Change one value of pos inside the file: HDF5 still reads it, the checksum does not.
    with h5py.File(tmp_path / ckpt.CHECKPOINT, "r+") as f:
        f["state/pos"][0, 3] += 1e-12
    with pytest.raises(ckpt.CheckpointError, match="corrupt.*SHA-256"):
        ckpt.read(tmp_path / ckpt.CHECKPOINT)
    with caplog.at_level(logging.WARNING, logger="sphcli"):
        ck = ckpt.load(tmp_path)
    assert ck.path.name == ckpt.PREVIOUS and ck.t == 0.25
    assert "checkpoint.h5: corrupt" in caplog.text and "using the previous" in caplog.text


def test_truncated_checkpoint_and_both_bad(tmp_path):
    ckpt.write(tmp_path, META, _arrays(0))
    ckpt.write(tmp_path, {**META, "t": 0.5}, _arrays(1))
    p = tmp_path / ckpt.CHECKPOINT
    p.write_bytes(p.read_bytes()[:700])  # torn: cut in the middle
    assert ckpt.load(tmp_path).t == 0.25
    (tmp_path / ckpt.PREVIOUS).write_bytes(b"not hdf5")
    with pytest.raises(ckpt.CheckpointError, match="unreadable.*no usable checkpoint left"):
        ckpt.load(tmp_path)


def test_no_checkpoint_and_foreign_format(tmp_path):
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint"):
        ckpt.load(tmp_path)
    with h5py.File(tmp_path / ckpt.CHECKPOINT, "w") as f:
        f.attrs["sphcli_checkpoint"] = 99
    with pytest.raises(ckpt.CheckpointError, match="not a sphcli checkpoint of format 1"):
        ckpt.load(tmp_path)


def test_a_write_that_dies_keeps_the_current_checkpoint(tmp_path, monkeypatch):
    ckpt.write(tmp_path, META, _arrays(0))

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ckpt.os, "fsync", boom)
    with pytest.raises(OSError):
        ckpt.write(tmp_path, {**META, "t": 9.0}, _arrays(1))
    monkeypatch.undo()
    assert ckpt.load(tmp_path).t == 0.25  # the temporary file is never read


def test_case_identity_ignores_only_time_end():
    case = load_case(CASE_2D)
    longer = dataclasses.replace(case, time=dataclasses.replace(case.time, end=9.0))
    assert ckpt.case_identity(case) == ckpt.case_identity(longer)
    other = dataclasses.replace(case, fluid=dataclasses.replace(case.fluid, rho0=999.0))
    assert ckpt.case_identity(case) != ckpt.case_identity(other)


def test_next_index_is_the_next_grid_time():
    assert ckpt.next_index(0.0, 0.05) == 1
    assert ckpt.next_index(3 * 0.05, 0.05) == 4
    assert ckpt.next_index(0.17, 0.05) == 4
    assert ckpt.next_index(0.2, 0.05) == 5  # 4 * 0.05 == 0.2 exactly


BASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]
[particles]
dx = 0.1
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0]
upper = [0.5, 0.5]
"""


def test_case_keys_defaults_and_validation():
    c = load_case_text(BASE)
    assert c.output.checkpoint_every is None and c.output.checkpoint_wall == 10.0
    c = load_case_text(BASE, overrides=("output.checkpoint_every=0.02",
                                        "output.checkpoint_wall=0"))
    assert c.output.checkpoint_every == 0.02 and c.output.checkpoint_wall == 0.0
    for bad, what in (("output.checkpoint_every=0", "checkpoint_every"),
                      ("output.checkpoint_wall=-1", "checkpoint_wall"),
                      ("output.checkpoint_wall=nan", "checkpoint_wall")):
        with pytest.raises(CaseError, match=what):
            load_case_text(BASE, overrides=(bad,))


# --- the writers' cut ----------------------------------------------------------------------

def _frame(k, n=7):
    pts = np.full((n, 2), float(k))
    return pts, {"density": np.arange(n) + 10.0 * k, "id": np.arange(n, dtype=np.int64)}


def test_vtkhdf_resume_cuts_frames_and_appends_the_same_datasets(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    w = VTKHDFWriter(a, 2, {"case": "x"})
    for k in range(5):
        w.write(0.1 * k, k, *_frame(k, n=7 + k))
    w = VTKHDFWriter(b, 2, {"case": "x"})
    for k in range(4):  # the "killed" run wrote 4 frames, the checkpoint knows of 2
        w.write(0.1 * k, k, *_frame(k, n=7 + k))
    with h5py.File(b / "particles.vtkhdf", "a") as f:  # and a torn fifth frame
        f["VTKHDF/Points"].resize(f["VTKHDF/Points"].shape[0] + 3, axis=0)
    w = VTKHDFWriter.resume(b, 2, {"case": "x"}, frames=2)
    for k in range(2, 5):
        w.write(0.1 * k, k, *_frame(k, n=7 + k))
    from runcompare import h5_datasets

    da, db = h5_datasets(a / "particles.vtkhdf"), h5_datasets(b / "particles.vtkhdf")
    assert da.keys() == db.keys()
    for key in da:
        assert da[key].tobytes() == db[key].tobytes(), key
    with pytest.raises(ValueError, match="holds 5 frames, the checkpoint 6"):
        VTKHDFWriter.resume(b, 2, {}, frames=6)


def test_vtu_resume_removes_later_frames_and_rewrites_the_index(tmp_path):
    w = VTUWriter(tmp_path, 2, {})
    for k in range(4):
        w.write(0.1 * k, k, *_frame(k))
    (tmp_path / "vtu" / "particles_000004.vtu.tmp").write_bytes(b"torn")
    (tmp_path / "vtu" / "notes.txt").write_text("a user's file")
    w = VTUWriter.resume(tmp_path, 2, {}, frame_times=[0.0, 0.1])
    names = sorted(p.name for p in (tmp_path / "vtu").iterdir())
    assert names == ["notes.txt", "particles_000000.vtu", "particles_000001.vtu"]
    assert (tmp_path / "particles.pvd").read_text().count("<DataSet") == 2
    w.write(0.2, 2, *_frame(2))
    assert (tmp_path / "particles.pvd").read_text().count("<DataSet") == 3
    (tmp_path / "vtu" / "particles_000001.vtu").unlink()
    with pytest.raises(ValueError, match="particles_000001.vtu: missing"):
        VTUWriter.resume(tmp_path, 2, {}, frame_times=[0.0, 0.1])


def test_csv_cut_drops_later_and_unfinished_rows(tmp_path):
    p = tmp_path / "diagnostics.csv"
    d = DiagnosticsCSV(p, ["time", "step"])
    for k in range(4):
        d.write({"time": 0.1 * k, "step": k})
    d.close()
    with open(p, "a") as fh:
        fh.write("0.4,")  # a row a killed run left unfinished
    d = DiagnosticsCSV(p, ["time", "step"], keep=2)
    d.write({"time": 0.2, "step": 2})
    d.close()
    assert p.read_text() == "time,step\n0.0,0\n0.1,1\n0.2,2\n"
    with pytest.raises(ValueError, match="holds 4 complete lines, the checkpoint needs 9"):
        cut_lines(p, 9)
    with pytest.raises(ValueError, match="header"):
        DiagnosticsCSV(p, ["time", "dt"], keep=1)


def test_case_identity_covers_the_motion_schedule(tmp_path):
    (tmp_path / "rock.csv").write_text("time,angle\n0,0\n1,0.1\n")
    text = BASE + """
[[bodies]]
name = "paddle"
role = "obstacle"
shape = "box"
lower = [0.7, 0.1]
upper = [0.8, 0.4]
[bodies.motion]
kind = "schedule"
file = "rock.csv"
"""
    (tmp_path / "case.toml").write_text(text)
    before = ckpt.case_identity(load_case(tmp_path / "case.toml"))
    (tmp_path / "rock.csv").write_text("time,angle\n0,0\n1,0.2\n")
    assert ckpt.case_identity(load_case(tmp_path / "case.toml")) != before
