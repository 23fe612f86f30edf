"""Particle output as one VTU file per frame plus a ParaView .pvd time-series index.

The VTU XML is written here with raw appended, uncompressed binary: meshio's default zlib
writer is 10-50x slower, and VTK (pip package "vtk") is only an optional dependency. Both
vtkXMLUnstructuredGridReader and meshio read this form. Every file is written under a temporary
name and moved into place, so readers never see a half-written frame or index.
"""

from __future__ import annotations

import os
import pathlib
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import output_error, remove_quietly
from .vtkhdf import check_writer_args, prepare_frame

PVD_NAME = "particles.pvd"
VTU_DIR = "vtu"
VTK_VERTEX = 1

_VTK_TYPES = {
    "f4": "Float32", "f8": "Float64",
    "i1": "Int8", "i2": "Int16", "i4": "Int32", "i8": "Int64",
    "u1": "UInt8", "u2": "UInt16", "u4": "UInt32", "u8": "UInt64",
}


def _vtk_type(a: np.ndarray) -> str:
    return _VTK_TYPES[f"{a.dtype.kind}{a.dtype.itemsize}"]


def _replace_write(path: pathlib.Path, chunks) -> None:
    """Write under path.tmp, then rename; on failure (a full disk) remove path.tmp, leave
    path as it was and raise an OutputWriteError naming path."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            for c in chunks:
                f.write(c)
        os.replace(tmp, path)
    except OSError as e:
        remove_quietly(tmp)
        raise output_error(e, path, "not written; the files before it are complete") from e


def write_vtu(path: pathlib.Path, points: np.ndarray, fields: dict[str, np.ndarray],
              field_data: dict[str, np.ndarray],
              cells: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    """Write an UnstructuredGrid VTU with raw appended data; arrays must be little-endian."""
    n = points.shape[0]
    blocks: list[np.ndarray] = []
    offset = 0

    def array_tag(a: np.ndarray, name: str | None, extra: str = "") -> str:
        nonlocal offset
        blocks.append(a)
        tag = f'<DataArray type="{_vtk_type(a)}"'
        if name is not None:
            tag += f" Name={quoteattr(name)}"
        tag += f'{extra} format="appended" offset="{offset}"/>'
        offset += 8 + a.nbytes  # UInt64 byte-count header before each array
        return tag

    def comps(a: np.ndarray) -> str:
        # Omitted for scalars: meshio would read them back as (N, 1).
        return f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""

    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        "<UnstructuredGrid>",
        "<FieldData>",
    ]
    for name, a in field_data.items():
        lines.append(array_tag(a, name, f' NumberOfTuples="{a.shape[0]}"'))
    lines += ["</FieldData>",
              f'<Piece NumberOfPoints="{n}" NumberOfCells="{cells[2].shape[0]}">', "<PointData>"]
    for name, a in fields.items():
        lines.append(array_tag(a, name, comps(a)))
    lines += ["</PointData>", "<Points>", array_tag(points, None, ' NumberOfComponents="3"'),
              "</Points>", "<Cells>"]
    for name, a in zip(("connectivity", "offsets", "types"), cells):
        lines.append(array_tag(a, name))
    lines += ["</Cells>", "</Piece>", "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"]
    header = "\n".join(lines).encode()

    def chunks():
        yield header
        for a in blocks:
            yield np.uint64(a.nbytes).tobytes()
            yield memoryview(a).cast("B")
        # meshio expects a newline between the data and the closing tag
        yield b"\n</AppendedData>\n</VTKFile>\n"

    _replace_write(path, chunks())


class VTUWriter:
    """Write run_dir/vtu/particles_NNNNNN.vtu per frame and keep run_dir/particles.pvd listing
    exactly the finished frames. Same interface as VTKHDFWriter."""

    def __init__(self, run_dir: pathlib.Path, dimension: int, attrs: dict[str, str],
                 compression: int = 0):
        # compression is accepted for interface parity; VTU output is always uncompressed.
        check_writer_args(dimension, compression)
        self.dimension = dimension
        self.run_dir = pathlib.Path(run_dir)
        (self.run_dir / VTU_DIR).mkdir(parents=True, exist_ok=True)
        self.pvd_path = self.run_dir / PVD_NAME
        self.attrs = {str(k): str(v) for k, v in attrs.items()}
        self._entries: list[tuple[float, str]] = []
        self._cells: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._write_pvd()

    @classmethod
    def resume(cls, run_dir: pathlib.Path, dimension: int, attrs: dict[str, str],
               frame_times: list[float], compression: int = 0) -> VTUWriter:
        """Reopen to append after the frames at frame_times (the first len(frame_times)
        files): later frame files are removed and particles.pvd lists exactly these.
        ValueError if one of them is missing."""
        self = cls.__new__(cls)
        check_writer_args(dimension, compression)
        self.dimension = dimension
        self.run_dir = pathlib.Path(run_dir)
        self.pvd_path = self.run_dir / PVD_NAME
        self.attrs = {str(k): str(v) for k, v in attrs.items()}
        self._cells = None
        self._entries = [(float(t), f"{VTU_DIR}/particles_{k:06d}.vtu")
                         for k, t in enumerate(frame_times)]
        cut_numbered(self.run_dir / VTU_DIR, "particles", len(frame_times))
        self._write_pvd()
        return self

    @property
    def n_frames(self) -> int:
        return len(self._entries)

    def _vertex_cells(self, n: int):
        if self._cells is None or self._cells[2].shape[0] != n:
            ids = np.arange(n + 1, dtype="<i8")
            self._cells = (ids[:n], ids[1:], np.full(n, VTK_VERTEX, dtype=np.uint8))
        return self._cells

    def write(self, time: float, step: int, points: np.ndarray,
              fields: dict[str, np.ndarray]) -> None:
        points, fields = prepare_frame(self.dimension, points, fields)
        rel = f"{VTU_DIR}/particles_{len(self._entries):06d}.vtu"
        # TimeValue is the FieldData name ParaView uses for a dataset's time.
        field_data = {
            "TimeValue": np.array([time], dtype="<f8"),
            "Step": np.array([step], dtype="<i8"),
        }
        write_vtu(self.run_dir / rel, points, fields, field_data,
                  self._vertex_cells(points.shape[0]))
        self._entries.append((float(time), rel))
        self._write_pvd()

    def _write_pvd(self) -> None:
        write_pvd(self.pvd_path, self._entries, self.attrs)

    def close(self) -> None:
        """Nothing to do: every file is complete once write() returns."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_pvd(path: pathlib.Path, entries: list[tuple[float, str]], attrs: dict[str, str]) -> None:
    """A ParaView .pvd time-series index of (time, relative file) entries."""
    # Provenance goes into a comment: ParaView's PVD reader ignores comments.
    prov = "; ".join(f"{k}={v}" for k, v in attrs.items())
    while "--" in prov:  # not allowed inside an XML comment
        prov = prov.replace("--", "- -")
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- sphcli run: {prov} -->",
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "<Collection>",
    ]
    for t, rel in entries:
        lines.append(f'<DataSet timestep="{t!r}" group="" part="0" file={quoteattr(rel)}/>')
    lines += ["</Collection>", "</VTKFile>", ""]
    _replace_write(path, ["\n".join(lines).encode()])


def cut_numbered(folder: pathlib.Path, stem: str, keep: int) -> None:
    """Keep folder/STEM_000000.vtu .. STEM_{keep-1}.vtu (ValueError if one is missing);
    remove the later ones and any temporary file of a write that did not finish."""
    for k in range(keep):
        p = folder / f"{stem}_{k:06d}.vtu"
        if not p.is_file():
            raise ValueError(f"{p}: missing (a frame before the checkpoint)")
    for p in folder.glob(f"{stem}_*.vtu*"):
        num = p.name[len(stem) + 1:].split(".", 1)[0]
        if not num.isdigit():
            continue
        if p.name.endswith(".tmp") or int(num) >= keep:
            p.unlink()
