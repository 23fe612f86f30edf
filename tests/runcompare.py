"""Compare two run directories dataset by dataset, bit for bit (the checkpoint and resume
tests): every HDF5 dataset of particles.vtkhdf and bodies.h5, every VTU file and .pvd
index, every CSV value except the wall-clock column of diagnostics.csv."""
from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np

# Columns that measure the machine, not the simulation.
WALL_COLUMNS = {"wall_time"}


def h5_datasets(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(path, "r", locking=False) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
        out["@NSteps"] = (np.array(f["VTKHDF/Steps"].attrs["NSteps"])
                          if "VTKHDF" in f else np.array(0))
    return out


def csv_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    keep = [i for i, c in enumerate(header) if c not in WALL_COLUMNS]
    return [header[i] for i in keep], [[r[i] for i in keep] for r in body]


def differences(a: Path, b: Path, skip: tuple[str, ...] = ()) -> list[str]:
    """What differs between run directories a and b (empty: bit-identical outputs), the
    files named in skip aside."""
    out = []
    for name in ("particles.vtkhdf", "bodies.h5"):
        if name in skip:
            continue
        pa, pb = a / name, b / name
        if pa.exists() != pb.exists():
            out.append(f"{name}: only in one")
            continue
        if not pa.exists():
            continue
        da, db = h5_datasets(pa), h5_datasets(pb)
        if da.keys() != db.keys():
            out.append(f"{name}: datasets {sorted(da.keys() ^ db.keys())} in one only")
        for k in sorted(da.keys() & db.keys()):
            x, y = da[k], db[k]
            if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
                out.append(f"{name}:{k}: differs ({x.shape} vs {y.shape})")
    for name in ("diagnostics.csv", "probes.csv", "bodies.csv"):
        if name in skip:
            continue
        pa, pb = a / name, b / name
        if pa.exists() != pb.exists():
            out.append(f"{name}: only in one")
        elif pa.exists() and csv_rows(pa) != csv_rows(pb):
            ha, ra = csv_rows(pa)
            hb, rb = csv_rows(pb)
            first = next((i for i, (x, y) in enumerate(zip(ra, rb)) if x != y), None)
            out.append(f"{name}: differs ({len(ra)} vs {len(rb)} rows, first at {first})")
    for pattern in ("particles.pvd", "vtu/*.vtu", "bodies/*.vtu", "bodies/*.pvd"):
        fa = sorted(p.relative_to(a) for p in a.glob(pattern))
        fb = sorted(p.relative_to(b) for p in b.glob(pattern))
        if fa != fb:
            out.append(f"{pattern}: files {sorted(set(map(str, fa)) ^ set(map(str, fb)))}")
        for rel in set(fa) & set(fb):
            if _without_provenance((a / rel).read_bytes()) != _without_provenance(
                    (b / rel).read_bytes()):
                out.append(f"{rel}: differs")
    return out


def _without_provenance(data: bytes) -> bytes:
    """A .pvd's provenance comment (threads, versions) aside."""
    lines = data.split(b"\n")
    return b"\n".join(x for x in lines if not x.startswith(b"<!-- sphcli run:"))
